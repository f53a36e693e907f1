"""Two studies of the same design compared seed for seed: a law without and with a change.

The settling mode (``controller.settle``) is a change on top of every law; its
question is not "proposed or conventional" but "the same law, without or with
the mode". Two studies that differ only in that setting (``robustness_reduced``
and ``settling_reduced``; ``disturbance`` and ``disturbance_settling``) run the
same cells, methods and seeds, so every run of one has its twin in the other:
the same sensor noise and the same drawn impulse. Per (cell, method) this
module takes the paired difference of the RMSE (2-4 s) over the seeds, *with
minus without* (negative: the change lowers it), with the statistics of
:mod:`cosim.studies.stats`:

- the mean and the Student t interval of the per-seed differences
  (:func:`cosim.studies.stats.paired_difference`) at the study's confidence;
- the same interval adjusted for the family of all (cell, method) pairs:
  Bonferroni's simultaneous intervals, each at ``1 - (1 - confidence) / m``
  for ``m`` pairs (:func:`cosim.studies.stats.simultaneous_level`). The
  change is **better** in a pair where that interval lies below 0, **worse**
  where it lies above 0, and **undecided** where it holds 0, where every seed
  gives the same difference (one outcome, not an interval) or where there are
  fewer than 2 pairs of seeds. Holm's step-down procedure has no intervals;
  Bonferroni's have the family-wise coverage that Holm's tests control;
- beside it, the test that assumes no distribution, as the studies judge
  their cells: Holm's adjustment of the pairs' Wilcoxon signed-rank p values
  (:func:`cosim.studies.stats.holm_verdicts`);
- the valve switchings after 3 s (``tail_switches``) of both, per pair and
  over all runs: whether the valve stays quiet once the table has settled.

Two studies whose cells, methods or seeds do not match cannot be paired:
:func:`check_pairing` refuses them, naming what differs.
"""

from __future__ import annotations

import json

from .cell_stats import check_rows
from .stats import (StudyStatsError, holm_verdicts, mean_interval, paired_difference,
                    share_interval, simultaneous_level, verdict)

__all__ = ["CompareError", "OUTCOMES", "check_pairing", "check_studies", "compare_runs"]

#: The outcome of a (cell, method) pair, in report order.
OUTCOMES = ("better", "worse", "undecided")


class CompareError(ValueError):
    """Two studies that cannot be compared seed for seed (the text names what differs)."""


def _ranges(values):
    """``[1, 2, 3, 7]`` -> ``"1-3, 7"``: a list of integers in few characters."""
    values = sorted(values)
    parts, start = [], None
    for i, v in enumerate(values):
        if start is None:
            start = v
        if i + 1 == len(values) or values[i + 1] != v + 1:
            parts.append(f"{start}" if start == v else f"{start}-{v}")
            start = None
    return ", ".join(parts) or "none"


def _differ(what, a, b, names, show=str):
    only_a, only_b = sorted(set(a) - set(b)), sorted(set(b) - set(a))
    parts = [f"only {name}: {show(only)}" for name, only in zip(names, (only_a, only_b)) if only]
    return f"{what} differ ({'; '.join(parts)})"


def check_pairing(without, with_, names=("without", "with")):
    """Refuse two sets of rows that do not run the same cells, methods and seeds.

    Parameters
    ----------
    without, with_ : iterable of dict
        Result rows of the two studies (``cell``, ``method``, ``seed``,
        ``status``, the metrics), failed runs included: a run that failed is
        still a run of the design.
    names : (str, str)
        How the two are named in the message (e.g. the studies' names).

    Returns
    -------
    (list of dict, list of dict)
        Both sets of rows, checked (:func:`cosim.studies.cell_stats.check_rows`).

    Raises
    ------
    CompareError
        The cells, the methods, or the seeds of a (cell, method) differ; the
        message names the first difference found, in that order.
    """
    try:
        a, b = check_rows(without), check_rows(with_)
    except StudyStatsError as exc:
        raise CompareError(str(exc)) from None
    if not a or not b:
        empty = [n for n, rows in zip(names, (a, b)) if not rows]
        raise CompareError(f"no runs {' and '.join(empty)}: nothing to pair")
    cells = [{r["cell"] for r in rows} for rows in (a, b)]
    if cells[0] != cells[1]:
        raise CompareError(_differ("the cells", *cells, names, show=_ranges))
    methods = [list(dict.fromkeys(r["method"] for r in rows)) for rows in (a, b)]
    if set(methods[0]) != set(methods[1]):
        raise CompareError(_differ("the methods", *methods, names,
                                   show=lambda m: ", ".join(map(repr, m))))
    seeds = [{}, {}]
    for side, rows in zip(seeds, (a, b)):
        for r in rows:
            side.setdefault((r["cell"], r["method"]), set()).add(r["seed"])
    for key in sorted(seeds[0], key=lambda k: (k[0], methods[0].index(k[1]))):
        if seeds[0][key] != seeds[1].get(key, set()):
            raise CompareError(_differ(f"cell {key[0]} ({key[1]}): the seeds",
                                       seeds[0][key], seeds[1].get(key, set()), names,
                                       show=_ranges))
    return a, b


def _key(value):
    return json.dumps(value, sort_keys=True, default=str)


def check_studies(without, with_, names=("without", "with")):
    """Refuse two studies (their ``summary.json``) whose runs are not twins.

    The rows alone cannot say whether cell 3 of one study is cell 3 of the
    other, nor whether a seed drew the same impulse in both; the studies'
    records can.

    Parameters
    ----------
    without, with_ : dict
        The two ``summary.json`` contents (``study`` and ``cells`` are read).
    names : (str, str)
        How the two are named in the message.

    Raises
    ------
    CompareError
        The base scenario, the methods, the plant model, the disturbance
        (how each seed draws its impulse), the seeds, the number of cells, or
        a cell's parameters differ.
    """
    sa, sb = without["study"], with_["study"]
    for key, what in (("scenario", "the base scenario"), ("methods", "the methods"),
                      ("plant", "the plant model"),
                      ("disturbance", "the disturbance (each seed's impulse)"),
                      ("seeds", "the seeds")):
        if _key(sa.get(key)) != _key(sb.get(key)):
            raise CompareError(f"{what} differ: {_key(sa.get(key))} {names[0]}, "
                               f"{_key(sb.get(key))} {names[1]}")
    ca, cb = without["cells"], with_["cells"]
    if len(ca) != len(cb):
        raise CompareError(f"the cells differ: {len(ca)} {names[0]}, {len(cb)} {names[1]}")
    for x, y in zip(ca, cb):
        if _key(x["params"]) != _key(y["params"]):
            moved = sorted(k for k in x["params"].keys() | y["params"].keys()
                           if _key(x["params"].get(k)) != _key(y["params"].get(k)))
            raise CompareError(f"cell {x['cell']}: the parameters differ ("
                               + ", ".join(f"{k} = {x['params'].get(k)!r} {names[0]}, "
                                           f"{y['params'].get(k)!r} {names[1]}" for k in moved)
                               + ")")


def _by_seed(rows, metric):
    return {r["seed"]: r.get(metric) for r in rows if r["status"] == "ok"}


def _outcome(adjusted):
    """better / worse / undecided (and why) from the family-adjusted interval."""
    word, note = verdict(adjusted, compared="with - without")
    if word in ("better", "worse"):
        side = "below" if word == "better" else "above"
        return word, f"the family-adjusted interval lies {side} 0"
    return "undecided", note


def compare_runs(without, with_, confidence=0.95, params=None, names=("without", "with"),
                 metric="rmse", methods=None):
    """Per (cell, method): the paired difference *with - without* of a metric, seed for seed.

    Parameters
    ----------
    without, with_ : iterable of dict
        Result rows of the two studies (:func:`check_pairing` must accept them).
    confidence : float
        Coverage of the plain intervals and of the family's simultaneous ones,
        in (0, 1).
    params : dict, optional
        ``{cell: {parameter: value}}``, copied into the pairs.
    names : (str, str)
        How the two are named in messages.
    metric : str
        The compared metric (default ``rmse`` [m], of z over 2-4 s).
    methods : sequence of str, optional
        The order of the methods within a cell (default: as the rows first
        name them); methods not listed come after.

    Returns
    -------
    dict
        ``confidence``; ``family`` (m, the (cell, method) pairs) and ``level``
        (each adjusted interval's coverage); ``pairs``: one per (cell,
        method), by cell then method, ``{"cell", "method", "params",
        "difference"`` (:func:`~cosim.studies.stats.paired_difference`, with -
        without, at ``confidence``, the metric's unit), ``"adjusted"`` (the
        same at ``level``), ``"outcome"`` (one of :data:`OUTCOMES`),
        ``"outcome_note"``, ``"holm"`` (:func:`~cosim.studies.stats.holm_verdicts`'
        entry: the Wilcoxon test, Holm-adjusted over the family),
        ``"without"``, ``"with"`` (each side's mean and interval of the metric),
        ``"tail_switches"`` (``{"without", "with"}``: mean and interval of the
        valve switchings after 3 s, over the runs that have them) and
        ``"settles"`` (``{"without", "with"}``: the settle share with its
        Wilson interval)}``; ``counts`` and ``shares`` (of the family) of each
        outcome; ``holm_counts`` (better / worse / neither by Holm's
        Wilcoxon verdicts); ``tail_switches`` and ``settles`` over every run of
        each side.

    Raises
    ------
    CompareError
        See :func:`check_pairing`.
    """
    a, b = check_pairing(without, with_, names)
    try:
        methods = list(dict.fromkeys([*(methods or ()), *(r["method"] for r in a)]))
        keys = sorted({(r["cell"], r["method"]) for r in a},
                      key=lambda k: (k[0], methods.index(k[1])))
        level = simultaneous_level(confidence, len(keys))
    except StudyStatsError as exc:
        raise CompareError(str(exc)) from None
    groups = [{}, {}]
    for side, rows in zip(groups, (a, b)):
        for r in rows:
            side.setdefault((r["cell"], r["method"]), []).append(r)
    pairs = []
    for key in keys:
        off, on = groups[0][key], groups[1][key]
        args = (_by_seed(on, metric), _by_seed(off, metric))
        adjusted = paired_difference(*args, level)
        outcome, note = _outcome(adjusted)
        pairs.append({
            "cell": key[0], "method": key[1], "params": dict((params or {}).get(key[0], {})),
            "difference": paired_difference(*args, confidence), "adjusted": adjusted,
            "outcome": outcome, "outcome_note": note,
            **{side: mean_interval([v for v in _by_seed(rows, metric).values()
                                    if v is not None], confidence)
               for side, rows in (("without", off), ("with", on))},
            "tail_switches": {side: _tail(rows, confidence)
                              for side, rows in (("without", off), ("with", on))},
            "settles": {side: _settles(rows, confidence)
                        for side, rows in (("without", off), ("with", on))}})
    for p, entry in zip(pairs, holm_verdicts([p["difference"] for p in pairs], confidence,
                                             compared="with - without",
                                             unit="(cell, method) pairs")):
        p["holm"] = entry
    m = len(pairs)
    counts = {o: sum(p["outcome"] == o for p in pairs) for o in OUTCOMES}
    holm_counts = {o: sum(p["holm"]["verdict"] == o for p in pairs)
                   for o in ("better", "worse")}
    holm_counts["neither"] = m - holm_counts["better"] - holm_counts["worse"]
    return {"metric": metric, "confidence": confidence, "family": m, "level": level,
            "pairs": pairs, "counts": counts, "shares": {o: counts[o] / m for o in OUTCOMES},
            "holm_counts": holm_counts,
            "tail_switches": {"without": _tail(a, confidence), "with": _tail(b, confidence)},
            "settles": {"without": _settles(a, confidence), "with": _settles(b, confidence)}}


def _tail(rows, confidence):
    return mean_interval([r["tail_switches"] for r in rows if r["status"] == "ok"
                          and r.get("tail_switches") is not None], confidence)


def _settles(rows, confidence):
    return share_interval([bool(r["settles"]) for r in rows if r["status"] == "ok"], confidence)
