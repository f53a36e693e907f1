"""The exceptions of the report and the studies, defined apart from the code that raises them.

The command line catches them around every command (one line on stderr and
a status); here they cost nothing to import, where their own modules bring
numpy, scipy, matplotlib or fmpy. Each is re-exported from its own module
(:mod:`cosim.report`, :mod:`cosim.studies.study_file`,
:mod:`cosim.studies.sweep`), the place to import it from. The FMU's errors
are :mod:`cosim.host.errors`'s.
"""

from __future__ import annotations

__all__ = ["ReportError", "StudyError", "SweepError"]


class ReportError(ValueError):
    """The results in a folder cannot make the requested report (the text says why)."""


class StudyError(ValueError):
    """A mistake in a study definition; its text is one line naming what is wrong."""


class SweepError(RuntimeError):
    """A sweep that cannot start or finish (no scheduler, failed tasks); one line."""
