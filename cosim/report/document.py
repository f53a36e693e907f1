"""The report as a whole: its sections in order, written to ``out/report.md``.

The order is :data:`SECTIONS`; each is a function ``section(out, metrics=None)
-> str or None``: ``out`` the report's folder (path-like), ``metrics``
``{scenario: metrics.json}`` of ``out`` (read from ``out`` if omitted; the
sections of studies do not read it), None when the section's inputs are absent
and it is left out. Sections are separated by one empty line.
"""

from __future__ import annotations

import os
from pathlib import Path

from cosim.layout import REPORT

from . import (claims, disturbance, interpretations, lottery, nonlinear, robustness, scenarios,
               settling, title)
from .results import load

__all__ = ["SECTIONS", "render", "write_report"]

#: The report's sections, in order: ``section(out, metrics) -> str or None``.
SECTIONS = (title.section, claims.section, interpretations.section, disturbance.section,
            robustness.section, lottery.section, nonlinear.section, settling.section,
            scenarios.section)


def render(out, sections=SECTIONS):
    """The report's text of the folder ``out``: every section present, in order.

    Parameters
    ----------
    out : path-like
        The report's folder.
    sections : sequence of callable
        ``section(out, metrics) -> str or None``, in the report's order.

    Returns
    -------
    str
        Markdown, each section followed by an empty line.
    """
    out = Path(out)
    metrics = load(out)
    texts = [s for s in (section(out, metrics) for section in sections) if s is not None]
    return "\n".join(f"{text}\n" for text in texts)


def write_report(out):
    """Write ``out/report.md`` from the results present (:func:`render`); return its path."""
    path = Path(out) / REPORT
    part = path.with_name(REPORT + ".part")
    part.write_text(render(out), encoding="utf-8")
    os.replace(part, path)
    return path
