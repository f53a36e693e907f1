"""Confidence intervals of a study's metrics, per grid cell and method, and paired differences.

A study runs every method of a base scenario at every grid cell with the same
noise seeds. This module turns its result rows (one per run, as the results
store gives them) into, per cell:

- per method and metric, the mean and a confidence interval:

  * ``rmse`` [m], ``peak`` [m], ``switches`` [-], ``tail_switches`` [-]
    (valve switchings after 3 s; over the rows that have it: a row stored
    before the metric existed lacks it): Student t interval on the
    per-seed values, ``mean +- t_{(1+c)/2, n-1} s / sqrt(n)`` (``s`` with
    ``n - 1`` degrees of freedom);
  * ``settles`` [-, a share]: the share of runs that settle with its Wilson
    score interval (good coverage near 0 and 1, where the Wald interval
    collapses);
  * ``convergence_time`` [s]: None for a run that never settles, so its mean
    and Student t interval are over the runs that settle only (``n`` counts
    them, ``of`` the runs it was taken from); read it with the settle share;

- the paired difference proposed - conventional of every metric over the
  seeds both methods have (same seed = same noise realisation): the Student t
  interval on the per-seed differences with the paired t test's two-sided p
  value, and beside it the two tests that assume no distribution of the
  differences (outcomes here are often bimodal: a run settles near zero or
  stays one air pulse off): Wilcoxon's signed-rank test and the sign test,
  both exact for the study's seed counts. A comparison whose per-seed
  differences all coincide (the noise does not move the outcome, e.g. every
  seed gives the same valve pulse sequence) is ``deterministic``: it carries
  its value and no interval, since a zero-width interval would read as
  certainty about what is one sample of the disturbance. For
  ``convergence_time`` only the seeds where both settle are paired. For ``settles`` the difference of the two settle shares gets
  Newcombe's hybrid score interval for paired shares (built from the two
  Wilson intervals and the correlation of the pairs) and McNemar's exact p
  value on the discordant seeds: a t interval on 0/1 differences can reach
  beyond [-1, 1] and has zero width when every seed agrees;
- a verdict for the proposed method from the paired RMSE interval:
  ``"better"`` (entirely below 0), ``"worse"`` (entirely above 0),
  ``"neither"`` (it holds 0, or there is no interval) or ``"deterministic"``
  (every seed gives the same nonzero difference);
- across the cells of a study (:func:`adjust`), the verdict again with Holm's
  step-down adjustment of the cells' Wilcoxon p values at ``1 - confidence``:
  a study of 48 cells tests 48 hypotheses, and a verdict is read as a claim
  about its cell, so the error to control is the chance of any false verdict
  (the family-wise error). Holm controls it under any dependence between the
  cells (they share their seeds); Benjamini-Hochberg's false discovery rate
  would allow a share of false verdicts and needs positive dependence;
- the failed runs per method (excluded from every statistic) with their
  messages.

With fewer than two values there is no t interval: ``ci_low`` and ``ci_high``
are None and ``note`` says why (the score intervals of shares exist from one
run on). Every statistic carries its ``n``.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
from scipy import stats

from .metrics import METRICS, OPTIONAL_METRICS

__all__ = ["PROPOSED_CASE", "CONVENTIONAL_CASE", "VERDICTS",
           "ADJUSTMENT", "mean_interval", "wilson_interval", "share_interval",
           "paired_share_interval", "paired_difference", "sign_test", "wilcoxon_test",
           "holm", "holm_verdicts", "simultaneous_level", "verdict", "adjust", "survival",
           "summarize_cell", "summarize", "conclusions",
           "check_rows", "StudyStatsError"]

#: The methods (case keys of the base scenario) the paired difference compares
#: (proposed - conventional).
PROPOSED_CASE, CONVENTIONAL_CASE = "proposed", "conventional"
VERDICTS = ("better", "worse", "neither", "deterministic")
#: How :func:`adjust` judges the cells of a study together, in words.
ADJUSTMENT = {"test": "wilcoxon signed-rank", "method": "holm",
              "words": "the cells' two-sided Wilcoxon signed-rank p values of the paired RMSE "
                       "difference, Holm's step-down adjustment at 1 - confidence over the "
                       "cells that have one (deterministic cells and cells with fewer than 2 "
                       "pairs are not tested); the direction is the signed-rank sum's"}
_STATUS = ("ok", "failed")
_ROW_KEYS = ("cell", "method", "seed", "status")


class StudyStatsError(ValueError):
    """Rows or arguments that the statistics cannot use (the text names what and why)."""


def _check_confidence(confidence):
    if not isinstance(confidence, (int, float)) or isinstance(confidence, bool) \
            or not 0.0 < float(confidence) < 1.0:
        raise StudyStatsError(f"confidence = {confidence!r}: expected a number strictly "
                              "between 0 and 1 (e.g. 0.95)")
    return float(confidence)


def _empty(n, note, interval):
    return {"n": n, "mean": None, "ci_low": None, "ci_high": None, "sd": None,
            "interval": interval, "note": note}


def mean_interval(values, confidence=0.95):
    """Mean and Student t confidence interval of per-seed values.

    Parameters
    ----------
    values : array_like of float
        One value per seed, in the metric's unit (m, s, or a count); must be finite.
    confidence : float
        Coverage of the interval, in (0, 1).

    Returns
    -------
    dict
        ``n``; ``mean``, ``ci_low``, ``ci_high`` and ``sd`` (sample standard
        deviation, ``n - 1`` degrees of freedom), in the values' unit;
        ``interval`` ``"student t"``; ``note`` ("" or why there is no interval).
        ``n = 0``: every number None; ``n = 1``: the mean only.
    """
    confidence = _check_confidence(confidence)
    x = np.asarray(values, dtype=float).ravel()
    if not np.all(np.isfinite(x)):
        raise StudyStatsError(f"values must be finite, got {x[~np.isfinite(x)][:3].tolist()}")
    n = int(x.size)
    if n == 0:
        return _empty(0, "no values: no mean, no interval", "student t")
    # Equal values (a metric the noise does not move) get their exact mean and no spread,
    # not a summation's rounding.
    equal = bool(np.all(x == x[0]))
    mean = float(x[0]) if equal else float(np.mean(x))
    if n == 1:
        out = _empty(1, "n = 1: no interval (a t interval needs at least 2 values)",
                     "student t")
        out["mean"] = mean
        return out
    sd = 0.0 if equal else float(np.std(x, ddof=1))
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1)) * sd / math.sqrt(n)
    note = "" if sd > 0 else "all values equal: zero-width interval"
    return {"n": n, "mean": mean, "ci_low": mean - half, "ci_high": mean + half, "sd": sd,
            "interval": "student t", "note": note}


def wilson_interval(successes, n, confidence=0.95):
    """Wilson score interval of a binomial share.

    Parameters
    ----------
    successes, n : int
        Number of successes and of trials, ``0 <= successes <= n``, ``n >= 1``.
    confidence : float
        Coverage, in (0, 1).

    Returns
    -------
    (float, float)
        Lower and upper bound of the share, within [0, 1].
    """
    confidence = _check_confidence(confidence)
    if not (isinstance(n, (int, np.integer)) and isinstance(successes, (int, np.integer))):
        raise StudyStatsError(f"successes = {successes!r}, n = {n!r}: expected integers")
    if n < 1 or not 0 <= successes <= n:
        raise StudyStatsError(f"successes = {successes}, n = {n}: expected 0 <= successes "
                              "<= n and n >= 1")
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    # With no success (no failure) the exact lower (upper) bound is 0 (1); elsewhere
    # clipping only removes rounding.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def share_interval(flags, confidence=0.95):
    """Share of True values with its Wilson score interval.

    Parameters
    ----------
    flags : array_like of bool
        One flag per run (e.g. "the run settles").
    confidence : float
        Coverage, in (0, 1).

    Returns
    -------
    dict
        ``n`` (runs), ``count`` (True flags), ``mean`` (the share, in [0, 1]),
        ``ci_low``, ``ci_high``, ``sd`` (None), ``interval`` ``"wilson"``, ``note``.
    """
    confidence = _check_confidence(confidence)
    f = np.asarray(flags, dtype=bool).ravel()
    n, k = int(f.size), int(np.count_nonzero(f))
    if n == 0:
        out = _empty(0, "no runs: no share, no interval", "wilson")
    else:
        low, high = wilson_interval(k, n, confidence)
        out = {"n": n, "mean": k / n, "ci_low": low, "ci_high": high, "sd": None,
               "interval": "wilson", "note": ""}
    out["count"] = k
    return out


def paired_share_interval(both, only_a, only_b, neither, confidence=0.95):
    """Newcombe's hybrid score interval of the difference of two paired shares.

    The shares are ``p_a = (both + only_a) / n`` and ``p_b = (both + only_b) /
    n`` of the same ``n`` pairs (seeds); the interval of ``p_a - p_b`` combines
    the Wilson intervals of both shares with the correlation of the pairs
    (Newcombe 1998, "Improved confidence intervals for the difference between
    binomial proportions based on paired data", method 10, with its continuity
    corrected correlation).

    Parameters
    ----------
    both, only_a, only_b, neither : int
        Pairs where both, only a, only b, neither have the property (e.g. settle).
    confidence : float
        Coverage, in (0, 1).

    Returns
    -------
    (float, float)
        Bounds of ``p_a - p_b``, within [-1, 1].
    """
    counts = (both, only_a, only_b, neither)
    if any(not isinstance(k, (int, np.integer)) or k < 0 for k in counts) or sum(counts) < 1:
        raise StudyStatsError(f"pair counts {counts}: expected integers >= 0, at least one pair")
    n = sum(counts)
    pa, pb = (both + only_a) / n, (both + only_b) / n
    la, ua = wilson_interval(both + only_a, n, confidence)
    lb, ub = wilson_interval(both + only_b, n, confidence)
    # Correlation of the two shares with Newcombe's continuity correction: a positive
    # cross product is reduced by n / 2 (not below 0), a negative one is kept.
    margins = (both + only_a) * (only_b + neither) * (both + only_b) * (only_a + neither)
    cross = both * neither - only_a * only_b
    cross = max(cross - n / 2, 0.0) if cross >= 0 else cross
    phi = cross / math.sqrt(margins) if margins else 0.0
    delta = math.sqrt(max(0.0, (pa - la) ** 2 - 2 * phi * (pa - la) * (ub - pb)
                          + (ub - pb) ** 2))
    eps = math.sqrt(max(0.0, (ua - pa) ** 2 - 2 * phi * (ua - pa) * (pb - lb)
                        + (pb - lb) ** 2))
    return max(-1.0, pa - pb - delta), min(1.0, pa - pb + eps)


def sign_test(differences):
    """Exact two-sided sign test of per-seed differences against 0.

    Parameters
    ----------
    differences : array_like of float
        One difference per seed; zeros (ties) are left out.

    Returns
    -------
    dict
        ``below``, ``above``, ``ties`` (counts of differences < 0, > 0, = 0) and
        ``p_value`` (binomial, p = 1/2, over the ``below + above`` untied seeds;
        None when every difference is 0).
    """
    d = np.asarray(differences, dtype=float).ravel()
    below, above = int(np.count_nonzero(d < 0)), int(np.count_nonzero(d > 0))
    p = float(stats.binomtest(below, below + above, 0.5).pvalue) if below + above else None
    return {"below": below, "above": above, "ties": int(d.size) - below - above,
            "p_value": p}


def wilcoxon_test(differences):
    """Two-sided Wilcoxon signed-rank test of per-seed differences against 0.

    Zero differences are dropped (Wilcoxon's own treatment); the p value is
    scipy's exact null distribution for up to 50 seeds with distinct ``|d|``,
    else its normal approximation with the tie correction.

    Parameters
    ----------
    differences : array_like of float
        One difference per seed.

    Returns
    -------
    dict
        ``p_value`` (None when every difference is 0), ``rank_sum_below`` and
        ``rank_sum_above`` (sums of the ranks of ``|d|`` of the negative and the
        positive differences: the larger says the direction).
    """
    d = np.asarray(differences, dtype=float).ravel()
    d = d[d != 0]
    if d.size == 0:
        return {"p_value": None, "rank_sum_below": 0.0, "rank_sum_above": 0.0}
    ranks = stats.rankdata(np.abs(d))
    # Named, not "auto": with tied ranks scipy's "auto" resamples (seconds per call).
    exact = d.size <= 50 and np.unique(np.abs(d)).size == d.size
    p = float(stats.wilcoxon(d, zero_method="wilcox", alternative="two-sided",
                             method="exact" if exact else "approx").pvalue)
    return {"p_value": p, "rank_sum_below": float(ranks[d < 0].sum()),
            "rank_sum_above": float(ranks[d > 0].sum())}


def holm(p_values):
    """Holm's step-down adjusted p values (family-wise error under any dependence).

    Parameters
    ----------
    p_values : sequence of float
        The family's p values, in [0, 1].

    Returns
    -------
    list of float
        Adjusted p values in the input order: sorted ascending, the ``i``-th
        (from 0) of ``m`` is ``max over j <= i of min(1, (m - j) p_(j))``.
        Rejecting where the adjusted p is below ``alpha`` is Holm's procedure
        at level ``alpha``.
    """
    p = [float(x) for x in p_values]
    if any(not 0.0 <= x <= 1.0 for x in p):
        raise StudyStatsError(f"p values must lie in [0, 1], got {p}")
    m, out, running = len(p), [0.0] * len(p), 0.0
    for rank, i in enumerate(sorted(range(m), key=p.__getitem__)):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out


def paired_difference(a, b, confidence=0.95, binary=False):
    """Paired difference ``a - b`` over the keys (seeds) both have.

    Parameters
    ----------
    a, b : mapping
        ``{seed: value}`` of the two methods, in the metric's unit; None values
        (e.g. a convergence time of a run that never settles) are left out, so
        only seeds with a value on both sides are paired.
    confidence : float
        Coverage, in (0, 1).
    binary : bool
        The values are 0/1 (True/False, e.g. "settles"): the interval is then
        :func:`paired_share_interval`'s and the p value McNemar's exact one.

    Returns
    -------
    dict
        ``n`` (pairs); ``mean``, ``ci_low``, ``ci_high``, ``sd`` of the per-seed
        differences (Student t interval, the metric's unit); ``p_value`` (paired
        t test, two-sided; None without spread); ``unpaired`` (seeds with a value
        on one side only, left out); ``interval`` ``"paired student t"``;
        ``note``; ``deterministic`` (at least 2 pairs, every difference the
        same: then ``ci_low`` and ``ci_high`` are None and ``mean`` is that
        difference); ``below``, ``above``, ``ties`` and ``sign_p`` (the sign
        test, :func:`sign_test`); ``wilcoxon_p`` and the signed-rank sums
        ``rank_sum_below``, ``rank_sum_above`` (:func:`wilcoxon_test`); with
        ``binary``: ``interval`` ``"paired newcombe score"``, ``p_value``
        McNemar's (exact, two-sided; None with no discordant seed) and
        ``discordant`` ``[a only, b only]``.
    """
    va = {s: v for s, v in a.items() if v is not None}
    vb = {s: v for s, v in b.items() if v is not None}
    seeds = sorted(va.keys() & vb.keys())
    d = np.array([float(va[s]) - float(vb[s]) for s in seeds])
    out = mean_interval(d, confidence)
    out["interval"] = "paired student t"
    out["unpaired"] = len(va.keys() ^ vb.keys())
    if out["n"] >= 2 and out["sd"] > 0:
        t_stat = out["mean"] / (out["sd"] / math.sqrt(out["n"]))
        out["p_value"] = float(2 * stats.t.sf(abs(t_stat), out["n"] - 1))
    else:
        out["p_value"] = None
    if binary:
        pairs = [(bool(va[s]), bool(vb[s])) for s in seeds]
        both, only_a = pairs.count((True, True)), pairs.count((True, False))
        only_b, neither = pairs.count((False, True)), pairs.count((False, False))
        out["discordant"] = [only_a, only_b]
        out["interval"] = "paired newcombe score"
        out["p_value"] = (float(stats.binomtest(only_a, only_a + only_b, 0.5).pvalue)
                          if only_a + only_b else None)
        if pairs:
            out["ci_low"], out["ci_high"] = paired_share_interval(both, only_a, only_b,
                                                                  neither, confidence)
            out["note"] = "" if only_a + only_b else "no discordant seed"
    sign = sign_test(d)
    out.update(below=sign["below"], above=sign["above"], ties=sign["ties"],
               sign_p=sign["p_value"])
    signed_rank = wilcoxon_test(d)
    out["wilcoxon_p"] = signed_rank["p_value"]
    out["rank_sum_below"] = signed_rank["rank_sum_below"]
    out["rank_sum_above"] = signed_rank["rank_sum_above"]
    out["deterministic"] = bool(out["n"] >= 2 and np.all(d == d[0]))
    if out["deterministic"]:
        # The same outcome on every seed: its value, no interval (a zero-width interval
        # would read as certainty about one sample of the disturbance).
        out["mean"] = float(d[0])
        out["ci_low"] = out["ci_high"] = None
        out["note"] = (f"deterministic: every one of the {out['n']} seeds gives the same "
                       "difference; one outcome, no interval")
    return out


def verdict(diff, compared="proposed - conventional"):
    """The proposed method's verdict from the interval of a paired difference (proposed - other).

    Parameters
    ----------
    diff : dict or None
        A :func:`paired_difference` result (of the RMSE [m]), or None.
    compared : str
        What the difference is, in words (the deterministic note names it).

    Returns
    -------
    (str, str)
        ``"better"`` (interval entirely below 0: a smaller RMSE), ``"worse"``
        (entirely above 0), ``"neither"`` (it holds 0, no interval, or the same
        zero difference on every seed) or ``"deterministic"`` (the same nonzero
        difference on every seed: no interval, the value is in the note); and
        the reason in words.
    """
    if diff is None or diff["n"] == 0:
        return "neither", "no seed with both methods: no comparison"
    if diff.get("deterministic"):
        if diff["mean"] == 0:
            return "neither", "the same on every seed: no difference"
        return "deterministic", (f"every seed gives {diff['mean']:+.4g} ({compared}): one "
                                 "outcome, not an interval")
    if diff["ci_low"] is None:
        return "neither", f"n = {diff['n']}: no interval, no verdict"
    if diff["ci_high"] < 0:
        return "better", "the interval of the paired difference lies below 0"
    if diff["ci_low"] > 0:
        return "worse", "the interval of the paired difference lies above 0"
    return "neither", "the interval of the paired difference holds 0"


def holm_verdicts(diffs, confidence=0.95, compared="proposed - conventional",
                  unit="comparisons"):
    """Holm-adjusted verdicts of a family of paired RMSE differences (see :data:`ADJUSTMENT`).

    Parameters
    ----------
    diffs : sequence of dict or None
        :func:`paired_difference` results (``a - b``; a smaller ``a`` is
        ``"better"``), None where there is no comparison.
    confidence : float
        ``1 - alpha``, the family-wise level, in (0, 1).
    compared : str
        What the differences are, in words (for :func:`verdict`'s note).
    unit : str
        What the family is made of, in words (the note's "over 48 cells").

    Returns
    -------
    list of dict or None
        Per difference, in order: ``{"verdict", "p_value" (its Wilcoxon p, or
        None), "p_adjusted" (or None), "family" (the number tested together),
        "note"}``, or None where ``diffs`` has None. ``"verdict"`` is
        ``"better"`` / ``"worse"`` where the adjusted p is below ``alpha`` (the
        direction from the signed-rank sums), ``"deterministic"`` /
        ``"neither"`` as :func:`verdict` for deterministic differences, else
        ``"neither"``. Deterministic differences and those with fewer than 2
        pairs are not tested.
    """
    alpha = 1.0 - _check_confidence(confidence)
    tested = [i for i, d in enumerate(diffs) if d is not None and not d.get("deterministic")
              and d.get("n", 0) >= 2 and d.get("wilcoxon_p") is not None]
    adjusted = dict(zip(tested, holm([diffs[i]["wilcoxon_p"] for i in tested])))
    out = []
    for i, d in enumerate(diffs):
        if d is None:
            out.append(None)
            continue
        entry = {"verdict": "neither", "p_value": d.get("wilcoxon_p"), "p_adjusted": None,
                 "family": len(tested)}
        if i in adjusted:
            entry["p_adjusted"] = p = adjusted[i]
            if p < alpha:
                entry["verdict"] = ("better" if d["rank_sum_below"] > d["rank_sum_above"]
                                    else "worse")
            entry["note"] = (f"Holm-adjusted Wilcoxon p = {p:.3g} over {len(tested)} {unit} "
                             f"({'below' if p < alpha else 'not below'} {alpha:.3g})")
        elif d.get("deterministic"):
            entry["verdict"], entry["note"] = verdict(d, compared)
        else:
            entry["note"] = "not tested: fewer than 2 pairs or no nonzero difference"
        out.append(entry)
    return out


def simultaneous_level(confidence, family):
    """Per-comparison coverage of Bonferroni's simultaneous intervals of a family.

    Holm's step-down procedure (:func:`holm`) has no confidence interval of its
    own; intervals of ``family`` comparisons, each at ``1 - (1 - confidence) /
    family``, cover all their parameters together with probability at least
    ``confidence`` under any dependence between them (Bonferroni's inequality):
    the family-wise error that Holm's tests control.

    Parameters
    ----------
    confidence : float
        Coverage of the whole family, in (0, 1).
    family : int
        Number of comparisons, >= 1.

    Returns
    -------
    float
        The level of each interval, in [confidence, 1).
    """
    confidence = _check_confidence(confidence)
    if not isinstance(family, (int, np.integer)) or isinstance(family, bool) or family < 1:
        raise StudyStatsError(f"family = {family!r}: expected an integer >= 1")
    return 1.0 - (1.0 - confidence) / int(family)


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
    confidence = _check_confidence(confidence)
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
