"""The metrics of a study's run: their names, order, units and types, defined once.

A run's row (:mod:`cosim.studies.sweep` computes it from the trajectory),
the results store's columns (:mod:`cosim.studies.store`), ``runs.csv``
(:mod:`cosim.studies.runs`), the study definition's ``metrics`` key
(:mod:`cosim.studies.study_file`) and the statistics
(:mod:`cosim.studies.cell_stats`) read them here.
"""

from __future__ import annotations

__all__ = ["METRICS", "METRIC_UNITS", "METRIC_TYPES", "OPTIONAL_METRICS"]

#: Metrics a study row carries, in report order.
METRICS = ("rmse", "convergence_time", "settles", "switches", "tail_switches", "peak")
#: Unit of each metric ("1": a share or a count).
METRIC_UNITS = {"rmse": "m", "convergence_time": "s", "settles": "1", "switches": "1",
                "tail_switches": "1", "peak": "m"}
#: Python type of each metric's value in a row of a run that did not fail (None: a failed
#: run, and ``convergence_time`` of a run that never settles).
METRIC_TYPES = {"rmse": float, "convergence_time": float, "settles": bool, "switches": int,
                "tail_switches": int, "peak": float}
#: Metrics a row of an older store may lack (None although the run did not fail): the
#: statistics take them over the rows that have them (``n`` says how many).
OPTIONAL_METRICS = ("tail_switches",)
