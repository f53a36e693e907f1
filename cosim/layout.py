"""The names of every folder and file of the output folder (``out/``), in one place.

The command line writes there, the report reads there, and ``scripts/main.sh``
reaches it through the command line only. The tree, as the main job leaves it::

    out/                              DEFAULT_OUT
      report.md                       REPORT
      SCENARIO/                       one per scenario (cosim.paper.scenarios)
        metrics.json                  METRICS
        CASE.csv, fig*.png
      studies/                        STUDIES (cosim sweep)
        NAME/summary.json, summary.md, runs.csv, results.sqlite
      lottery/                        LOTTERY (cosim lottery)
        SCENARIO/lottery.json, lottery.csv, lottery.png
      nonlinear/                      NONLINEAR (cosim run all --plant nonlinear)
        SCENARIO/..., report.md
        large_signals/                LARGE_SIGNALS (scripts/compare_plants.py)
          departure.json, large_signals.png
      settling/                       SETTLING (cosim run all --set settle=true)
        SCENARIO/..., report.md
      settling_fig13.png              SETTLING_FIGURE

and, outside ``out/``, beside the README the main job refreshes
(``cosim run all --readme README.md``): :data:`README_FIGURE`, Fig. 13's
impulse response.

Nothing here is imported but names (no package, no I/O), so the command line
can read it at start.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["DEFAULT_OUT", "REPORT", "METRICS", "STUDIES", "SUMMARY", "SUMMARY_MD", "RUNS",
           "STORE", "LOTTERY", "LOTTERY_JSON", "LOTTERY_CSV", "LOTTERY_FIGURE", "NONLINEAR",
           "LARGE_SIGNALS", "DEPARTURE", "LARGE_SIGNALS_FIGURE", "SETTLING", "SETTLING_FIGURE",
           "README_FIGURE", "studies_folder", "study_folder", "lottery_folder",
           "large_signals_folder"]

#: Output folder of runs with the default settings (the main job's), relative to the
#: working folder.
DEFAULT_OUT = "out"
#: The report of an output folder (``cosim run`` writes it after every run).
REPORT = "report.md"
#: A scenario's numbers and provenance, in ``out/SCENARIO/``.
METRICS = "metrics.json"

#: Sub-folder with the studies of ``cosim sweep``, one folder per study.
STUDIES = "studies"
#: A study's summary (the report reads it), its Markdown, its runs and its results store.
SUMMARY, SUMMARY_MD, RUNS, STORE = "summary.json", "summary.md", "runs.csv", "results.sqlite"

#: Sub-folder with ``cosim lottery``'s results, one folder per scenario.
LOTTERY = "lottery"
#: A lottery's summary, its runs and its figure.
LOTTERY_JSON, LOTTERY_CSV, LOTTERY_FIGURE = "lottery.json", "lottery.csv", "lottery.png"

#: Sub-folder with the nonlinear plant's scenarios (``cosim run all --plant nonlinear``:
#: the variant folder of that plant model).
NONLINEAR = "nonlinear"
#: Sub-folder of :data:`NONLINEAR` with the large-signal comparison of the two plants
#: (``scripts/compare_plants.py``): its numbers and its figure.
LARGE_SIGNALS = "large_signals"
DEPARTURE, LARGE_SIGNALS_FIGURE = "departure.json", "large_signals.png"

#: Sub-folder with the scenarios run with the controller's settling mode
#: (``cosim run all --set settle=true``).
SETTLING = "settling"
#: The report's figure of Fig. 13's window without and with the mode, in ``out/``.
SETTLING_FIGURE = "settling_fig13.png"

#: Fig. 13's impulse response (both laws), relative to the README's folder: a tracked
#: image, redrawn by ``cosim run all --readme README.md``.
README_FIGURE = "docs/figures/fig13_impulse.png"


def studies_folder(out=DEFAULT_OUT):
    """``out/studies``: the folder of every study."""
    return Path(out) / STUDIES


def study_folder(name, out=DEFAULT_OUT):
    """``out/studies/NAME``: one study's folder."""
    return studies_folder(out) / name


def lottery_folder(scenario, out=DEFAULT_OUT):
    """``out/lottery/SCENARIO``: one scenario's lottery."""
    return Path(out) / LOTTERY / scenario


def large_signals_folder(out=DEFAULT_OUT):
    """``out/nonlinear/large_signals``: the large-signal comparison of the two plants."""
    return Path(out) / NONLINEAR / LARGE_SIGNALS
