"""Confidence intervals, paired tests and Holm's adjustment, on plain numbers.

The statistics of the studies, knowing nothing of a study's rows
(:mod:`cosim.studies.cell_stats` applies them to a study's cells):

- :func:`mean_interval`: the mean of per-seed values and the Student t
  interval ``mean +- t_{(1+c)/2, n-1} s / sqrt(n)`` (``s`` with ``n - 1``
  degrees of freedom);
- :func:`share_interval`, :func:`wilson_interval`: a share with its Wilson
  score interval (good coverage near 0 and 1, where the Wald interval
  collapses);
- :func:`paired_difference`: the paired difference ``a - b`` over the seeds
  both have (same seed = same noise realisation): the Student t interval on
  the per-seed differences with the paired t test's two-sided p value, and
  beside it the two tests that assume no distribution of the differences
  (outcomes here are often bimodal: a run settles near zero or stays one air
  pulse off): Wilcoxon's signed-rank test (:func:`wilcoxon_test`) and the sign
  test (:func:`sign_test`), both exact for the studies' seed counts. A
  comparison whose per-seed differences all coincide (the noise does not move
  the outcome, e.g. every seed gives the same valve pulse sequence) is
  ``deterministic``: it carries its value and no interval, since a zero-width
  interval would read as certainty about what is one sample of the
  disturbance. For 0/1 values (``binary``) the difference of the two shares
  gets Newcombe's hybrid score interval for paired shares
  (:func:`paired_share_interval`, built from the two Wilson intervals and the
  correlation of the pairs) and McNemar's exact p value on the discordant
  pairs: a t interval on 0/1 differences can reach beyond [-1, 1] and has zero
  width when every pair agrees;
- :func:`verdict`: ``"better"`` (the interval of a paired difference entirely
  below 0), ``"worse"`` (entirely above 0), ``"neither"`` (it holds 0, or
  there is no interval) or ``"deterministic"`` (every pair gives the same
  nonzero difference);
- :func:`holm`, :func:`holm_verdicts`: the verdicts of a family of
  differences again, with Holm's step-down adjustment of their Wilcoxon p
  values at ``1 - confidence``: it controls the chance of any false verdict
  (the family-wise error) under any dependence between the comparisons;
  :func:`simultaneous_level` gives the matching Bonferroni level of each
  interval.

With fewer than two values there is no t interval: ``ci_low`` and ``ci_high``
are None and ``note`` says why (the score intervals of shares exist from one
value on). Every statistic carries its ``n``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

__all__ = ["VERDICTS", "mean_interval", "wilson_interval", "share_interval",
           "paired_share_interval", "paired_difference", "sign_test", "wilcoxon_test",
           "holm", "holm_verdicts", "simultaneous_level", "verdict", "check_confidence",
           "StudyStatsError"]

#: The values of :func:`verdict`.
VERDICTS = ("better", "worse", "neither", "deterministic")


class StudyStatsError(ValueError):
    """Rows or arguments that the statistics cannot use (the text names what and why)."""


def check_confidence(confidence):
    """``confidence`` as a float, or StudyStatsError unless it is a number in (0, 1)."""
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
    confidence = check_confidence(confidence)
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
    confidence = check_confidence(confidence)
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
    confidence = check_confidence(confidence)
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
    """Holm-adjusted verdicts of a family of paired differences (their Wilcoxon p values).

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
    alpha = 1.0 - check_confidence(confidence)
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
    confidence = check_confidence(confidence)
    if not isinstance(family, (int, np.integer)) or isinstance(family, bool) or family < 1:
        raise StudyStatsError(f"family = {family!r}: expected an integer >= 1")
    return 1.0 - (1.0 - confidence) / int(family)
