"""A study's result rows summarised per grid cell and method, and across its cells.

A study runs every method of a base scenario at every grid cell with the same
noise seeds. This module turns its result rows (one per run, as the results
store gives them) into, per cell, with the statistics of
:mod:`cosim.studies.stats`:

- per method and metric, the mean and a confidence interval:

  * ``rmse`` [m], ``peak`` [m], ``switches`` [-], ``tail_switches`` [-]
    (valve switchings after 3 s; over the rows that have it: a row stored
    before the metric existed lacks it): the Student t interval on the
    per-seed values;
  * ``settles`` [-, a share]: the share of runs that settle with its Wilson
    score interval;
  * ``convergence_time`` [s]: None for a run that never settles, so its mean
    and Student t interval are over the runs that settle only (``n`` counts
    them, ``of`` the runs it was taken from); read it with the settle share;

- the paired difference proposed - conventional of every metric over the
  seeds both methods have, with its t interval and the paired t, Wilcoxon
  signed-rank and sign tests (:func:`~cosim.studies.stats.paired_difference`).
  For ``convergence_time`` only the seeds where both settle are paired. For
  ``settles`` the difference of the two settle shares gets Newcombe's hybrid
  score interval for paired shares and McNemar's exact p value on the
  discordant seeds;
- a verdict for the proposed method from the paired RMSE interval
  (:func:`~cosim.studies.stats.verdict`): ``"better"``, ``"worse"``,
  ``"neither"`` or ``"deterministic"``;
- across the cells of a study (:func:`adjust`), the verdict again with Holm's
  step-down adjustment of the cells' Wilcoxon p values at ``1 - confidence``:
  a study of 48 cells tests 48 hypotheses, and a verdict is read as a claim
  about its cell, so the error to control is the chance of any false verdict
  (the family-wise error). Holm controls it under any dependence between the
  cells (they share their seeds); Benjamini-Hochberg's false discovery rate
  would allow a share of false verdicts and needs positive dependence;
- the failed runs per method (excluded from every statistic) with their
  messages;
- whether the paper's conclusions of Tab. 1 and 2 hold (:func:`conclusions`).
"""

from __future__ import annotations

import math
from collections import Counter

from .metrics import METRICS, OPTIONAL_METRICS
from .stats import (StudyStatsError, check_confidence, holm_verdicts, mean_interval,
                    paired_difference, share_interval, verdict)

__all__ = ["PROPOSED_CASE", "CONVENTIONAL_CASE", "ADJUSTMENT", "adjust", "survival",
           "check_rows", "summarize_cell", "summarize", "conclusions"]

#: The methods (case keys of the base scenario) the paired difference compares
#: (proposed - conventional).
PROPOSED_CASE, CONVENTIONAL_CASE = "proposed", "conventional"
#: How :func:`adjust` judges the cells of a study together, in words.
ADJUSTMENT = {"test": "wilcoxon signed-rank", "method": "holm",
              "words": "the cells' two-sided Wilcoxon signed-rank p values of the paired RMSE "
                       "difference, Holm's step-down adjustment at 1 - confidence over the "
                       "cells that have one (deterministic cells and cells with fewer than 2 "
                       "pairs are not tested); the direction is the signed-rank sum's"}
_STATUS = ("ok", "failed")
_ROW_KEYS = ("cell", "method", "seed", "status")


def adjust(cells, confidence=0.95):
    """Holm-adjusted verdicts over the cells of a study (see :data:`ADJUSTMENT`).

    Parameters
    ----------
    cells : list of dict
        :func:`summarize_cell` results; each gets an ``"adjusted"`` entry.
    confidence : float
        ``1 - alpha``, the family-wise level, in (0, 1).

    Returns
    -------
    list of dict
        The same cells; ``cell["adjusted"]`` is :func:`holm_verdicts`' entry
        of the cell's paired RMSE difference proposed - conventional, or None
        for a cell without the pair of methods.
    """
    diffs = [None if c.get("difference") is None else c["difference"]["rmse"] for c in cells]
    for c, entry in zip(cells, holm_verdicts(diffs, confidence, unit="cells")):
        c["adjusted"] = entry
    return cells


def survival(cells):
    """Which RMSE verdicts of the t intervals survive :func:`adjust`'s Holm adjustment.

    Parameters
    ----------
    cells : sequence of dict
        :func:`adjust`-ed cells (as ``summary.json`` stores them).

    Returns
    -------
    dict or None
        ``family`` (cells tested together), ``judged`` (cells with a ``better``
        or ``worse`` t verdict), ``kept`` (those whose adjusted verdict is the
        same), ``lost`` and ``gained`` (cell indexes: a t verdict the
        adjustment takes away; an adjusted verdict the t interval missed),
        ``deterministic`` (their count); None when no cell was adjusted.
    """
    adjusted = [c for c in cells if c.get("adjusted")]
    if not adjusted:
        return None
    judged = [c for c in adjusted if c["verdict"] in ("better", "worse")]
    kept = [c for c in judged if c["adjusted"]["verdict"] == c["verdict"]]
    return {"family": adjusted[0]["adjusted"]["family"], "judged": len(judged),
            "kept": len(kept), "lost": [c["cell"] for c in judged if c not in kept],
            "gained": [c["cell"] for c in adjusted if c["verdict"] not in ("better", "worse")
                       and c["adjusted"]["verdict"] in ("better", "worse")],
            "deterministic": sum(c["verdict"] == "deterministic" for c in adjusted)}


def check_rows(rows):
    """Refuse rows the statistics cannot use; return them as a list.

    Parameters
    ----------
    rows : iterable of dict
        Result rows (``cell``, ``method``, ``seed``, ``status`` and the metrics).

    Returns
    -------
    list of dict

    Raises
    ------
    StudyStatsError
        A key is missing, a status is unknown, a cell/method/seed appears twice,
        or a run that did not fail lacks a metric or has a non-finite one.
    """
    rows = list(rows)
    seen = {}
    for i, row in enumerate(rows):
        name = row.get("run_id", f"row {i}")
        missing = [k for k in _ROW_KEYS if k not in row]
        if missing:
            raise StudyStatsError(f"{name}: missing {', '.join(missing)} (a result row needs "
                                  f"{', '.join(_ROW_KEYS)} and the metrics)")
        if row["status"] not in _STATUS:
            raise StudyStatsError(f"{name}: status = {row['status']!r}, expected 'ok' or "
                                  "'failed'")
        key = (row["cell"], row["method"], row["seed"])
        if key in seen:
            raise StudyStatsError(f"{name}: cell {key[0]}, method {key[1]!r}, seed {key[2]} "
                                  f"appears twice (also {seen[key]}); each run counts once")
        seen[key] = name
        if row["status"] != "ok":
            continue
        for metric in ("rmse", "settles", "switches", "peak"):
            value = row.get(metric)
            if value is None or (metric != "settles" and not math.isfinite(float(value))):
                raise StudyStatsError(f"{name}: status 'ok' but {metric} = {value!r}; only "
                                      "failed runs may lack a metric")
        for metric in OPTIONAL_METRICS:
            value = row.get(metric)
            if value is not None and not math.isfinite(float(value)):
                raise StudyStatsError(f"{name}: {metric} = {value!r}, expected a finite value "
                                      "or None (a row stored before the metric existed)")
        ct = row.get("convergence_time")
        if ct is not None and not math.isfinite(float(ct)):
            raise StudyStatsError(f"{name}: convergence_time = {ct!r}, expected a finite "
                                  "time [s] or None (never settles)")
    return rows


def _method_stats(rows, metrics, confidence):
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r for r in rows if r["status"] == "failed"]
    out = {"runs": len(rows), "ok": len(ok), "failed": len(failed),
           "failure_messages": dict(Counter(r.get("message") or "" for r in failed)),
           "metrics": {}}
    for metric in metrics:
        if metric == "settles":
            out["metrics"][metric] = share_interval([bool(r["settles"]) for r in ok],
                                                    confidence)
        elif metric == "convergence_time":
            times = [r["convergence_time"] for r in ok if r["convergence_time"] is not None]
            s = mean_interval(times, confidence)
            s["of"] = len(ok)
            s["note"] = (f"over the {len(times)} of {len(ok)} runs that settle"
                         + (f"; {s['note']}" if s["note"] else ""))
            out["metrics"][metric] = s
        elif metric in OPTIONAL_METRICS:
            values = [r[metric] for r in ok if r.get(metric) is not None]
            s = mean_interval(values, confidence)
            if len(values) < len(ok):
                s["note"] = (f"over the {len(values)} of {len(ok)} runs that have it (rows "
                             "stored before the metric lack it)"
                             + (f"; {s['note']}" if s["note"] else ""))
            out["metrics"][metric] = s
        else:
            out["metrics"][metric] = mean_interval([r[metric] for r in ok], confidence)
    return out


def _by_seed(rows, metric):
    return {r["seed"]: (None if r.get(metric) is None else
                        float(bool(r[metric])) if metric == "settles" else r[metric])
            for r in rows if r["status"] == "ok"}


def summarize_cell(rows, methods, metrics=METRICS, confidence=0.95, params=None, cell=None):
    """Statistics of one grid cell.

    Parameters
    ----------
    rows : list of dict
        The cell's result rows (every method and seed).
    methods : sequence of str
        Methods to summarise, in order (a method with no row gets ``n = 0``).
    metrics : sequence of str
        Metrics to summarise (of :data:`METRICS`); ``rmse`` and ``settles``
        are always added (the verdict and the settle share need them).
    confidence : float
        Coverage of every interval, in (0, 1).
    params, cell : dict, int, optional
        The cell's parameter values and index, copied into the result.

    Returns
    -------
    dict
        ``cell``, ``params``, ``methods`` (``{method: {"runs", "ok", "failed",
        "failure_messages", "metrics": {metric: statistic}}}``), ``failed``
        (failed runs of the cell), ``difference`` (``{metric: paired
        difference proposed - conventional}`` or None if either method is
        missing), ``verdict`` and ``verdict_note``. See the module docstring
        for the intervals.
    """
    metrics = _metrics(metrics)
    by_method = {m: [r for r in rows if r["method"] == m] for m in methods}
    out = {"cell": cell, "params": dict(params or {}),
           "methods": {m: _method_stats(rs, metrics, confidence) for m, rs in by_method.items()},
           "failed": sum(r["status"] == "failed" for r in rows)}
    if PROPOSED_CASE in by_method and CONVENTIONAL_CASE in by_method:
        out["difference"] = {
            metric: paired_difference(_by_seed(by_method[PROPOSED_CASE], metric),
                                      _by_seed(by_method[CONVENTIONAL_CASE], metric), confidence,
                                      binary=metric == "settles")
            for metric in metrics}
        out["verdict"], out["verdict_note"] = verdict(out["difference"]["rmse"])
    else:
        out["difference"] = None
        out["verdict"], out["verdict_note"] = None, (
            f"no verdict: the study lacks the {PROPOSED_CASE!r} or {CONVENTIONAL_CASE!r} method")
    return out


def _metrics(metrics):
    unknown = [m for m in metrics if m not in METRICS]
    if unknown:
        raise StudyStatsError(f"unknown metric(s) {', '.join(map(repr, unknown))}; known: "
                              f"{', '.join(METRICS)}")
    wanted = set(metrics) | {"rmse", "settles"}
    return tuple(m for m in METRICS if m in wanted)


def summarize(rows, methods=None, metrics=METRICS, confidence=0.95, cells=None):
    """Statistics of every grid cell of a study.

    Parameters
    ----------
    rows : iterable of dict
        Result rows (see :func:`check_rows`).
    methods : sequence of str, optional
        Methods in order; default: as they first appear in ``rows``.
    metrics : sequence of str
        Metrics to summarise (``rmse`` and ``settles`` are always added).
    confidence : float
        Coverage of every interval, in (0, 1).
    cells : sequence of dict, optional
        The grid points (index = cell); a cell without rows is summarised with
        ``n = 0``. Default: the cells the rows name, with the rows' ``params``.

    Returns
    -------
    list of dict
        One :func:`summarize_cell` result per cell, by cell index, each with
        its Holm-adjusted verdict over the study's cells (:func:`adjust`).
    """
    rows = check_rows(rows)
    confidence = check_confidence(confidence)
    if methods is None:
        methods = list(dict.fromkeys(r["method"] for r in rows))
    grouped = {}
    for r in rows:
        grouped.setdefault(r["cell"], []).append(r)
    if cells is None:
        params = {c: dict(rs[0].get("params") or {}) for c, rs in grouped.items()}
        indexes = sorted(grouped)
    else:
        params = dict(enumerate(cells))
        indexes = list(range(len(cells)))
        stray = sorted(set(grouped) - set(indexes))
        if stray:
            raise StudyStatsError(f"rows name cell(s) {stray[:5]} but the grid has "
                                  f"{len(cells)} cells (0 .. {len(cells) - 1})")
    return adjust([summarize_cell(grouped.get(c, []), methods, metrics, confidence, params[c], c)
                   for c in indexes], confidence)


def _direction(diff, larger_is_win):
    """holds / flips / not resolved / no interval, from a paired difference (proposed - other)."""
    if diff is None or diff["n"] == 0:
        return "no data"
    if diff.get("deterministic"):
        return "no difference" if diff["mean"] == 0 else "deterministic"
    if diff["ci_low"] is None:
        return "no interval"
    if diff["mean"] == 0 and diff["sd"] == 0:     # a summary written before "deterministic"
        return "no difference"
    low, high = (diff["ci_low"], diff["ci_high"]) if larger_is_win else \
        (-diff["ci_high"], -diff["ci_low"])
    if low > 0:
        return "holds"
    if high < 0:
        return "flips"
    return "not resolved"


def conclusions(cell):
    """Whether the paper's conclusions of Tab. 1 and 2 hold in one cell.

    Parameters
    ----------
    cell : dict
        A :func:`summarize_cell` result.

    Returns
    -------
    dict
        ``"rmse"``: the proposed method has the smaller RMSE (Tab. 1);
        ``"settles"``: fewer of its runs never settle (Tab. 2), i.e. its settle
        share is larger. Each is ``"holds"`` (the paired interval excludes 0 on
        the paper's side), ``"flips"`` (excludes 0 on the other side), ``"not
        resolved"`` (holds 0), ``"no difference"`` (the same value on every seed,
        e.g. both methods settle in every run), ``"deterministic"`` (the same
        nonzero difference on every seed: one outcome, not judged), ``"no
        interval"`` (n < 2) or ``"no data"``.
    """
    diff = cell.get("difference")
    if diff is None:
        return {"rmse": "no data", "settles": "no data"}
    return {"rmse": _direction(diff.get("rmse"), larger_is_win=False),
            "settles": _direction(diff.get("settles"), larger_is_win=True)}
