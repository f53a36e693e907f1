"""The generated report (``out/report.md``) and the README's copies of it.

Every paper claim with the paper's value, the measured one and a verdict,
assembled from what the output folder holds (its layout: :mod:`cosim.layout`),
so running one scenario or study refreshes its part. Each section is a module
with a ``section(out, metrics) -> str or None`` (None: its inputs are absent);
:mod:`.document` puts them in order (:data:`.document.SECTIONS`):

- :mod:`.title`: the title, and a warning when the scenarios were run with
  different settings (never combined silently);
- :mod:`.claims`: every claim, its verdict, and the settings of each row when
  they differ;
- :mod:`.interpretations`: the points the paper leaves open and the value the
  runs used;
- :mod:`.disturbance`: Tab. 1, 2 over the disturbance (``studies/disturbance``);
- :mod:`.robustness`: every study's cells (``studies/NAME/summary.json``);
- :mod:`.lottery`: both laws against the impulse's size (``lottery/``);
- :mod:`.nonlinear`: the claims on the nonlinear plant (``nonlinear/``);
- :mod:`.settling`: the settling mode against each law without it
  (``settling/`` and the settling studies);
- :mod:`.scenarios`: one section per scenario, its tables, figures and
  provenance (:mod:`.provenance`).

Shared by them: :mod:`.results` (reading the scenarios' ``metrics.json``
and comparing their settings) and :mod:`.text` (numbers, intervals, table rows).
:mod:`.readme` copies the claims table and Fig. 13 into the README.
"""

from cosim.errors import ReportError

from .claims import claims_table
from .document import write_report
from .readme import README_END, README_START, update_readme

__all__ = ["write_report", "update_readme", "claims_table", "ReportError", "README_START",
           "README_END"]
