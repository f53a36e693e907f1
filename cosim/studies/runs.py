"""The per-run table of a study, ``runs.csv``, next to its summary: what comparisons pair.

``summary.json`` holds a study's statistics, not its runs; comparing two
studies seed for seed (the settling mode against the law without it,
:mod:`cosim.studies.compare`) needs the per-run values. The store holds them
too, but also the rows of older definitions and of other FMUs, which only the
sweep can tell apart; so the summary writes the rows it was made from here,
and a reader takes exactly those.

One line per run, columns :data:`COLUMNS`: ``run_id``, ``cell``, ``method``,
``seed``, ``status`` ("ok" or "failed") and the metrics ``rmse`` [m],
``convergence_time`` [s], ``settles`` (1/0), ``switches``, ``tail_switches``
(valve switchings after 3 s), ``peak`` [m]; an empty field is None (a failed
run's metrics, a run that never settles, a metric a row stored before it
existed lacks). Floats are written with 17 significant digits, so a value
read back is the one written.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

from cosim.layout import RUNS

from .metrics import METRIC_TYPES, METRICS

__all__ = ["COLUMNS", "write_runs", "read_runs"]

#: The file's name in a study's folder.
#: Its columns, in order.
COLUMNS = ("run_id", "cell", "method", "seed", "status", *METRICS)
_INTEGERS = ("cell", "seed", *(m for m, t in METRIC_TYPES.items() if t is int))
_FLOATS = tuple(m for m, t in METRIC_TYPES.items() if t is float)


def _text(name, value):
    if value is None:
        return ""
    if name == "settles":
        return "1" if value else "0"
    if name in _FLOATS:
        return repr(float(value))         # shortest text that reads back exactly
    return str(value)


def write_runs(folder, rows):
    """Write ``folder/runs.csv`` (atomically) from a study's result rows.

    Parameters
    ----------
    folder : path-like
        The study's folder (it exists).
    rows : iterable of dict
        Result rows with at least the keys of :data:`COLUMNS` (a missing
        metric is written as empty).

    Returns
    -------
    pathlib.Path
    """
    path = Path(folder) / RUNS
    part = path.with_name(path.name + ".part")
    with open(part, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(COLUMNS)
        for row in rows:
            writer.writerow([_text(c, row.get(c)) for c in COLUMNS])
    os.replace(part, path)
    return path


def _value(name, text):
    if text == "":
        return None
    if name in _INTEGERS:
        return int(text)
    if name in _FLOATS:
        return float(text)
    if name == "settles":
        return text == "1"
    return text


def read_runs(folder):
    """The rows of ``folder/runs.csv`` as dicts (keys :data:`COLUMNS`, typed as the store's).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Its header is not :data:`COLUMNS`.
    """
    path = Path(folder) / RUNS
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = tuple(next(reader, ()))
        if header != COLUMNS:
            raise ValueError(f"{path}: columns {', '.join(header) or 'none'}; expected "
                             f"{', '.join(COLUMNS)} (written by another version: run the "
                             f"study again)")
        return [{c: _value(c, t) for c, t in zip(COLUMNS, line)} for line in reader]
