"""The study statistics against independent computations (scipy.stats, by-hand formulas)."""

import math

import numpy as np
import pytest
from scipy import stats

from cosim.studies.cell_stats import adjust, conclusions, summarize, summarize_cell
from cosim.studies.stats import (StudyStatsError, holm, mean_interval, paired_difference,
                                 paired_share_interval, share_interval, sign_test, verdict,
                                 wilcoxon_test, wilson_interval)


def row(cell, method, seed, rmse=1e-5, convergence_time=0.5, switches=10, peak=1e-3,
        status="ok", message="", params=None):
    """One result row as the store gives it; a failed run has None for every metric."""
    failed = status == "failed"
    return {"run_id": f"{cell}-{method}-{seed}", "study": "t", "cell": cell,
            "params": params or {"plant.b_u": 1.0}, "method": method, "seed": seed,
            "engine": "inprocess", "build": None, "status": status, "message": message,
            "rmse": None if failed else rmse,
            "convergence_time": None if failed else convergence_time,
            "settles": None if failed else convergence_time is not None,
            "switches": None if failed else switches, "peak": None if failed else peak,
            "wall_s": 0.1, "worker": "w"}


def scipy_t(values, confidence=0.95):
    x = np.asarray(values, dtype=float)
    return stats.t.interval(confidence, len(x) - 1, loc=x.mean(), scale=stats.sem(x))


def wilson_by_hand(k, n, confidence=0.95):
    z = stats.norm.ppf(1 - (1 - confidence) / 2)
    p = k / n
    denom = 1 + z ** 2 / n
    centre = (p + z ** 2 / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z ** 2 / (4 * n ** 2)) / denom
    return centre - half, centre + half


@pytest.mark.parametrize("confidence", [0.95, 0.9, 0.99])
def test_mean_interval_is_scipys_t_interval(confidence):
    x = np.random.default_rng(3).normal(4e-5, 1e-5, size=37)
    s = mean_interval(x, confidence)
    low, high = scipy_t(x, confidence)
    assert s["n"] == 37 and s["interval"] == "student t"
    assert s["mean"] == pytest.approx(float(np.mean(x)), rel=1e-14)
    assert s["sd"] == pytest.approx(float(np.std(x, ddof=1)), rel=1e-12)
    assert (s["ci_low"], s["ci_high"]) == pytest.approx((low, high), rel=1e-12)


@pytest.mark.parametrize("k, n", [(0, 10), (3, 10), (10, 10), (57, 100), (1, 1)])
def test_wilson_interval_is_the_score_interval(k, n):
    low, high = wilson_interval(k, n)
    assert (low, high) == pytest.approx(wilson_by_hand(k, n), abs=1e-12)
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert (low, high) == pytest.approx((ci.low, ci.high), abs=1e-12)
    assert 0.0 <= low <= k / n <= high <= 1.0


def test_constructed_rows_give_their_known_means_and_scipys_intervals():
    # proposed: rmse 10, 11, ..., 29 um (mean 19.5 um); conventional: 40 + 2 * seed um
    # (mean 59 um); every fourth proposed run and every second conventional run never settles.
    rows = []
    for seed in range(20):
        rows.append(row(0, "proposed", seed, rmse=(10 + seed) * 1e-6,
                        convergence_time=None if seed % 4 == 0 else 0.3 + 0.01 * seed,
                        switches=seed, peak=1e-3))
        rows.append(row(0, "conventional", seed, rmse=(40 + 2 * seed) * 1e-6,
                        convergence_time=None if seed % 2 == 0 else 0.6,
                        switches=2 * seed, peak=2e-3 + seed * 1e-5))
    (cell,) = summarize(rows, ["proposed", "conventional"])
    p, c = cell["methods"]["proposed"]["metrics"], cell["methods"]["conventional"]["metrics"]
    assert p["rmse"]["mean"] == pytest.approx(19.5e-6, rel=1e-12)
    assert c["rmse"]["mean"] == pytest.approx(59e-6, rel=1e-12)
    assert p["switches"]["mean"] == pytest.approx(9.5) and c["switches"]["mean"] == 19.0
    raw = [r["rmse"] for r in rows if r["method"] == "proposed"]
    assert (p["rmse"]["ci_low"], p["rmse"]["ci_high"]) == pytest.approx(scipy_t(raw), rel=1e-12)
    # Convergence time: over the 15 of 20 runs that settle only.
    settled = [0.3 + 0.01 * s for s in range(20) if s % 4]
    ct = p["convergence_time"]
    assert ct["n"] == 15 and ct["of"] == 20 and "15 of 20 runs that settle" in ct["note"]
    assert ct["mean"] == pytest.approx(np.mean(settled), rel=1e-12)
    assert (ct["ci_low"], ct["ci_high"]) == pytest.approx(scipy_t(settled), rel=1e-12)
    # The conventional runs that settle all take 0.6 s: a zero-width interval, said so.
    assert c["convergence_time"]["mean"] == 0.6
    assert c["convergence_time"]["ci_low"] == c["convergence_time"]["ci_high"] == 0.6
    assert "all values equal" in c["convergence_time"]["note"]
    # Settle shares with Wilson intervals.
    assert (p["settles"]["count"], p["settles"]["n"]) == (15, 20)
    assert p["settles"]["mean"] == 0.75
    assert (p["settles"]["ci_low"], p["settles"]["ci_high"]) == pytest.approx(
        wilson_by_hand(15, 20), abs=1e-12)
    assert c["settles"]["mean"] == 0.5
    # Paired RMSE difference: (10 + s) - (40 + 2 s) = -30 - s um, mean -39.5 um.
    d = cell["difference"]["rmse"]
    assert d["n"] == 20 and d["mean"] == pytest.approx(-39.5e-6, rel=1e-12)
    assert (d["ci_low"], d["ci_high"]) == pytest.approx(
        scipy_t([(-30 - s) * 1e-6 for s in range(20)]), rel=1e-10)
    assert cell["verdict"] == "better"
    # Paired convergence time: only the seeds where both settle (odd seeds not divisible by 4).
    both = [s for s in range(20) if s % 2 == 1]
    dc = cell["difference"]["convergence_time"]
    assert dc["n"] == len(both)
    assert dc["mean"] == pytest.approx(np.mean([0.3 + 0.01 * s - 0.6 for s in both]))


def test_paired_interval_excludes_zero_where_the_unpaired_one_does_not():
    # A large seed-to-seed spread shared by both methods (same noise), a small consistent gain.
    rng = np.random.default_rng(7)
    seeds = range(30)
    base = rng.normal(50e-6, 15e-6, size=30)
    gain = rng.normal(2e-6, 0.5e-6, size=30)
    conv = {s: float(base[s]) for s in seeds}
    prop = {s: float(base[s] - gain[s]) for s in seeds}
    rows = [row(0, "conventional", s, rmse=conv[s]) for s in seeds] + \
        [row(0, "proposed", s, rmse=prop[s]) for s in seeds]
    (cell,) = summarize(rows, ["proposed", "conventional"])
    d = cell["difference"]["rmse"]
    a, b = np.array([prop[s] for s in seeds]), np.array([conv[s] for s in seeds])
    paired = stats.ttest_rel(a, b)
    ci = paired.confidence_interval(0.95)
    assert (d["ci_low"], d["ci_high"]) == pytest.approx((ci.low, ci.high), rel=1e-9)
    assert d["p_value"] == pytest.approx(paired.pvalue, rel=1e-9)
    assert d["ci_high"] < 0 and cell["verdict"] == "better"
    welch = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    assert welch.low < 0 < welch.high              # unpaired, the gain is lost in the spread


def test_pairing_is_by_seed_not_by_position():
    # The same values in another row order: the seeds pair them, so the result is the same.
    rows = [row(0, "proposed", s, rmse=(20 + s) * 1e-6) for s in range(6)] + \
        [row(0, "conventional", s, rmse=(21 + s) * 1e-6) for s in reversed(range(6))]
    (cell,) = summarize(rows, ["proposed", "conventional"])
    d = cell["difference"]["rmse"]
    assert d["mean"] == pytest.approx(-1e-6, rel=1e-9) and d["sd"] < 1e-18


@pytest.mark.parametrize("diffs, expected", [
    ([-3.0, -2.0, -2.5, -3.5], "better"),
    ([3.0, 2.0, 2.5, 3.5], "worse"),
    ([-3.0, 2.0, -2.5, 3.5], "neither"),
    ([-1.0, -1.0, -1.0], "deterministic"),      # the same on every seed: no interval
    ([0.0, 0.0, 0.0], "neither"),               # the same zero on every seed
])
def test_verdict_from_the_paired_interval(diffs, expected):
    d = paired_difference(dict(enumerate(diffs)), dict.fromkeys(range(len(diffs)), 0.0))
    low, high = (d["ci_low"], d["ci_high"])
    # The rule, on an interval computed independently where it has a width.
    if np.std(diffs) > 0:
        assert (low, high) == pytest.approx(scipy_t(diffs), rel=1e-12)
    assert verdict(d)[0] == expected
    if np.std(diffs) > 0:
        assert (high < 0) == (expected == "better") and (low > 0) == (expected == "worse")
    else:
        assert d["deterministic"] and low is None and high is None and d["mean"] == diffs[0]


def test_verdict_without_an_interval():
    one = paired_difference({1: -5.0}, {1: 0.0})
    assert one["n"] == 1 and one["mean"] == -5.0 and one["ci_low"] is None
    assert verdict(one) == ("neither", "n = 1: no interval, no verdict")
    none = paired_difference({1: -5.0}, {2: 0.0})
    assert none["n"] == 0 and none["unpaired"] == 2
    assert verdict(none)[0] == "neither" and verdict(None)[0] == "neither"


def test_failed_rows_are_counted_and_left_out():
    rows = []
    for s in range(10):
        rows.append(row(0, "proposed", s, rmse=(10 + s) * 1e-6))
        if s in (2, 5, 7):
            rows.append(row(0, "conventional", s, status="failed",
                            message="b_u = -1 is out of range" if s != 7 else "diverged"))
        else:
            rows.append(row(0, "conventional", s, rmse=(30 + s) * 1e-6))
    (cell,) = summarize(rows, ["proposed", "conventional"])
    conv = cell["methods"]["conventional"]
    assert (conv["runs"], conv["ok"], conv["failed"]) == (10, 7, 3)
    assert conv["failure_messages"] == {"b_u = -1 is out of range": 2, "diverged": 1}
    assert cell["methods"]["proposed"]["failed"] == 0 and cell["failed"] == 3
    ok = [(30 + s) * 1e-6 for s in range(10) if s not in (2, 5, 7)]
    assert conv["metrics"]["rmse"]["n"] == 7
    assert conv["metrics"]["rmse"]["mean"] == pytest.approx(np.mean(ok), rel=1e-12)
    assert conv["metrics"]["settles"]["n"] == 7
    d = cell["difference"]["rmse"]
    assert d["n"] == 7 and d["unpaired"] == 3               # failed seeds are not paired
    assert d["mean"] == pytest.approx(-20e-6, rel=1e-9)


def test_a_cell_with_one_seed_has_means_but_no_interval():
    rows = [row(0, "proposed", 1, rmse=2e-5), row(0, "conventional", 1, rmse=3e-5,
                                                   convergence_time=None)]
    (cell,) = summarize(rows, ["proposed", "conventional"])
    p = cell["methods"]["proposed"]["metrics"]
    assert p["rmse"]["n"] == 1 and p["rmse"]["mean"] == 2e-5
    assert p["rmse"]["ci_low"] is None and p["rmse"]["ci_high"] is None
    assert "n = 1: no interval" in p["rmse"]["note"]
    conv_ct = cell["methods"]["conventional"]["metrics"]["convergence_time"]
    assert conv_ct["n"] == 0 and conv_ct["mean"] is None and conv_ct["of"] == 1
    # Wilson still gives an interval for one run.
    s = cell["methods"]["conventional"]["metrics"]["settles"]
    assert s["mean"] == 0.0 and (s["ci_low"], s["ci_high"]) == pytest.approx(
        wilson_by_hand(0, 1))
    assert cell["verdict"] == "neither" and "no interval" in cell["verdict_note"]
    # The paired settle shares (1 vs 0 on the one seed) have a score interval, holding 0.
    d = cell["difference"]["settles"]
    assert (d["ci_low"], d["ci_high"]) == pytest.approx(newcombe_by_hand(0, 1, 0, 0))
    assert conclusions(cell) == {"rmse": "no interval", "settles": "not resolved"}


def newcombe_by_hand(e, f, g, h, confidence=0.95):
    """Newcombe's method 10 for paired shares, from the Wilson intervals by hand."""
    n = e + f + g + h
    p1, p2 = (e + f) / n, (e + g) / n
    l1, u1 = wilson_by_hand(e + f, n, confidence)
    l2, u2 = wilson_by_hand(e + g, n, confidence)
    den = (e + f) * (g + h) * (e + g) * (f + h)
    cross = e * h - f * g
    cross = cross - n / 2 if cross > n / 2 else 0 if cross >= 0 else cross
    phi = cross / math.sqrt(den) if den else 0.0
    delta = math.sqrt((p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2)
    eps = math.sqrt((u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2)
    return p1 - p2 - delta, p1 - p2 + eps


def test_paired_share_interval_matches_a_published_example():
    # Fagerland, Lydersen & Laake, Statistical Analysis of Contingency Tables (2017),
    # Ch. 8: complete response before and after consolidation therapy (Cavo et al.,
    # 2012), 59 / 6 / 16 / 80 pairs: estimate -0.0621, Newcombe 95 % CI -0.1186 to -0.0046.
    low, high = paired_share_interval(59, 6, 16, 80)
    assert (round(low, 4), round(high, 4)) == (-0.1186, -0.0046)
    assert (low, high) == pytest.approx(newcombe_by_hand(59, 6, 16, 80), abs=1e-12)


def test_settle_difference_newcombe_and_mcnemar():
    # Seeds 0-9: proposed settles in 0-8, conventional in 0, 1 and 9.
    rows = [row(0, "proposed", s, convergence_time=None if s == 9 else 0.4) for s in range(10)]
    rows += [row(0, "conventional", s, convergence_time=0.6 if s in (0, 1, 9) else None)
             for s in range(10)]
    (cell,) = summarize(rows, ["proposed", "conventional"])
    d = cell["difference"]["settles"]
    assert d["n"] == 10 and d["mean"] == pytest.approx(0.9 - 0.3)
    assert d["interval"] == "paired newcombe score"
    # both settle: seeds 0, 1; only proposed: 2-8; only conventional: 9; neither: none.
    assert (d["ci_low"], d["ci_high"]) == pytest.approx(newcombe_by_hand(2, 7, 1, 0), abs=1e-12)
    assert d["discordant"] == [7, 1]
    assert d["p_value"] == pytest.approx(stats.binomtest(7, 8, 0.5).pvalue)
    assert 0 < d["ci_low"] < 0.6 < d["ci_high"] <= 1
    assert conclusions(cell)["settles"] == "holds"
    # The other way round the conclusion flips, with the mirrored interval.
    swapped = [dict(r, method={"proposed": "conventional", "conventional": "proposed"}[
        r["method"]]) for r in rows]
    (cell2,) = summarize(swapped, ["proposed", "conventional"])
    d2 = cell2["difference"]["settles"]
    assert (d2["ci_low"], d2["ci_high"]) == pytest.approx((-d["ci_high"], -d["ci_low"]))
    assert conclusions(cell2)["settles"] == "flips"
    # Both always settle: the same on every seed, not "not resolved", and no interval.
    same = [row(0, m, s) for m in ("proposed", "conventional") for s in range(5)]
    (cell3,) = summarize(same)
    assert conclusions(cell3)["settles"] == "no difference"
    d3 = cell3["difference"]["settles"]
    assert d3["deterministic"] and d3["ci_low"] is None and d3["p_value"] is None


def test_settle_difference_interval_stays_in_range_where_a_t_interval_does_not():
    # 5 of 6 seeds: only the proposed run settles; 1: both. The t interval on the 0/1
    # differences passes 1, the score interval cannot.
    a = dict.fromkeys(range(6), 1.0)
    b = {0: 1.0, **dict.fromkeys(range(1, 6), 0.0)}
    d = paired_difference(a, b, binary=True)
    assert scipy_t([a[s] - b[s] for s in range(6)])[1] > 1
    assert (d["ci_low"], d["ci_high"]) == pytest.approx(newcombe_by_hand(1, 5, 0, 0), abs=1e-12)
    assert -1 <= d["ci_low"] < d["mean"] < d["ci_high"] <= 1


@pytest.mark.slow
def test_settle_difference_interval_covers_the_true_difference():
    # Monte Carlo: correlated pairs with P(a) = 0.8, P(b) = 0.5; 95 % intervals from 40 pairs
    # should hold the true 0.3 in about 95 % of 3000 studies (binomial sd 0.4 %).
    # A study's interval depends only on its four counts: each distinct one computed once,
    # counted as often as it was drawn.
    from collections import Counter
    rng = np.random.default_rng(5)
    probs = np.array([0.45, 0.35, 0.05, 0.15])       # both, only a, only b, neither
    studies = Counter(tuple(int(k) for k in counts)
                      for counts in rng.multinomial(40, probs, size=3000))
    hits = 0
    for (e, f, g, h), n in studies.items():
        a = {s: float(s < e + f) for s in range(40)}
        b = {s: float(s < e or e + f <= s < e + f + g) for s in range(40)}
        d = paired_difference(a, b, binary=True)
        hits += n * (d["ci_low"] <= 0.3 <= d["ci_high"])
    assert sum(studies.values()) == 3000
    assert 0.935 <= hits / 3000 <= 0.965


def test_every_cell_of_the_grid_even_without_rows():
    cells = [{"plant.b_u": 0.8}, {"plant.b_u": 1.0}]
    rows = [row(1, m, s, params=cells[1]) for m in ("proposed", "conventional")
            for s in range(3)]
    out = summarize(rows, ["proposed", "conventional"], cells=cells)
    assert [c["cell"] for c in out] == [0, 1] and out[0]["params"] == {"plant.b_u": 0.8}
    assert out[0]["methods"]["proposed"]["metrics"]["rmse"]["n"] == 0
    assert out[0]["methods"]["proposed"]["metrics"]["rmse"]["mean"] is None
    assert out[0]["verdict"] == "neither"
    with pytest.raises(StudyStatsError, match=r"cell\(s\) \[1\].*1 cells"):
        summarize(rows, cells=cells[:1])


def test_methods_without_the_pair_give_no_verdict():
    cell = summarize_cell([row(0, "exact", 0), row(0, "exact", 1)], ["exact"])
    assert cell["difference"] is None and cell["verdict"] is None
    assert "'proposed'" in cell["verdict_note"]


def test_bad_input_is_named():
    good = row(0, "proposed", 1)
    with pytest.raises(StudyStatsError, match="0-proposed-1.*seed 1 appears twice"):
        summarize([good, dict(good)])
    with pytest.raises(StudyStatsError, match="status = 'done'"):
        summarize([dict(good, status="done")])
    with pytest.raises(StudyStatsError, match="status 'ok' but rmse = None"):
        summarize([dict(good, rmse=None)])
    with pytest.raises(StudyStatsError, match="peak = nan"):
        summarize([dict(good, peak=float("nan"))])
    with pytest.raises(StudyStatsError, match="missing seed"):
        summarize([{k: v for k, v in good.items() if k != "seed"}])
    with pytest.raises(StudyStatsError, match="confidence = 1.5"):
        summarize([good], confidence=1.5)
    with pytest.raises(StudyStatsError, match="unknown metric.*'energy'"):
        summarize([good], metrics=("rmse", "energy"))
    with pytest.raises(StudyStatsError, match="successes = 4, n = 3"):
        wilson_interval(4, 3)
    assert share_interval([])["n"] == 0 and share_interval([])["mean"] is None


def test_cells_of_a_plant_axis_are_summarised_by_their_own_rows():
    """A categorical parameter (the plant model) groups like any other: by cell index."""
    cells = [{"plant": "linear"}, {"plant": "nonlinear"}]
    shift = {0: -2e-6, 1: +3e-6}                   # proposed - conventional per cell
    rows = [row(c, m, s, rmse=(20 + s + (shift[c] * 1e6 + 0.1 * s * s if m == "proposed"
                                         else 0)) * 1e-6, params=cells[c])
            for c in (0, 1) for m in ("proposed", "conventional") for s in range(6)]
    out = summarize(rows, ["proposed", "conventional"], ["rmse"], cells=cells)
    assert [c["params"] for c in out] == cells
    for c in (0, 1):
        prop = [r["rmse"] for r in rows if r["cell"] == c and r["method"] == "proposed"]
        base = [r["rmse"] for r in rows if r["cell"] == c and r["method"] == "conventional"]
        d = out[c]["difference"]["rmse"]
        low, high = scipy_t(np.subtract(prop, base))
        assert (d["ci_low"], d["ci_high"]) == pytest.approx((low, high), rel=1e-9)
    assert [c["verdict"] for c in out] == ["better", "worse"]


# --- Tests that fit bimodal outcomes, deterministic cells, Holm's adjustment -------------------

def sign_flip_p(d):
    """Exact two-sided signed-rank p by brute force over the 2^n sign flips (untied |d|)."""
    import itertools
    d = np.asarray([x for x in d if x != 0], dtype=float)
    ranks = stats.rankdata(np.abs(d))
    observed = ranks[d > 0].sum()
    centre = ranks.sum() / 2
    sums = [sum(r for r, s in zip(ranks, signs) if s)
            for signs in itertools.product((0, 1), repeat=len(d))]
    return np.mean([abs(x - centre) >= abs(observed - centre) - 1e-12 for x in sums])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_wilcoxon_is_the_exact_sign_flip_distribution(seed):
    d = np.random.default_rng(seed).normal(-0.4, 1.0, 10)
    r = wilcoxon_test(d)
    assert r["p_value"] == pytest.approx(sign_flip_p(d), rel=1e-12)
    ranks = stats.rankdata(np.abs(d))
    assert r["rank_sum_below"] + r["rank_sum_above"] == ranks.sum() == 55


def test_sign_test_by_hand():
    d = [-1.0] * 7 + [2.0] + [0.0] * 2
    r = sign_test(d)
    assert (r["below"], r["above"], r["ties"]) == (7, 1, 2)
    # Two-sided binomial p of 7 of 8: P(X <= 1) + P(X >= 7) at p = 1/2.
    assert r["p_value"] == pytest.approx((1 + 8 + 8 + 1) / 2 ** 8, rel=1e-12)
    assert sign_test([0.0, 0.0])["p_value"] is None


def test_a_bimodal_win_the_t_interval_misses_is_seen_by_the_rank_tests():
    # 20 seeds, the proposed method better on every one: by 1 um on 18 (it settles), by
    # 100 um on 2 (the conventional law stays a pulse off). The t interval holds 0.
    d = [-1e-6] * 18 + [-100e-6] * 2
    diff = paired_difference(dict(enumerate(d)), dict.fromkeys(range(20), 0.0))
    assert diff["ci_low"] < 0 < diff["ci_high"] and verdict(diff)[0] == "neither"
    assert diff["sign_p"] == pytest.approx(2 * 0.5 ** 20, rel=1e-12)   # 1.9e-6
    assert diff["wilcoxon_p"] < 1e-3 and diff["rank_sum_above"] == 0
    rows = [row(0, "proposed", s, rmse=50e-6 + d[s]) for s in range(20)]
    rows += [row(0, "conventional", s, rmse=50e-6) for s in range(20)]
    (cell,) = summarize(rows, ["proposed", "conventional"])
    assert cell["verdict"] == "neither" and cell["adjusted"]["verdict"] == "better"
    assert cell["adjusted"]["family"] == 1


def test_a_cell_whose_seeds_all_agree_is_deterministic_not_significant():
    rows = [row(0, "proposed", s, rmse=40e-6) for s in range(20)]
    rows += [row(0, "conventional", s, rmse=127e-6) for s in range(20)]
    (cell,) = summarize(rows, ["proposed", "conventional"])
    d = cell["difference"]["rmse"]
    assert d["deterministic"] and d["mean"] == pytest.approx(-87e-6, abs=1e-18)
    assert d["ci_low"] is None and d["ci_high"] is None and "deterministic" in d["note"]
    assert cell["verdict"] == "deterministic" and conclusions(cell)["rmse"] == "deterministic"
    assert cell["adjusted"]["verdict"] == "deterministic"
    assert cell["adjusted"]["p_adjusted"] is None and cell["adjusted"]["family"] == 0


def holm_by_loop(p, alpha):
    """Holm's procedure as the textbook states it: reject while p_(i) <= alpha / (m - i)."""
    order = sorted(range(len(p)), key=lambda i: p[i])
    reject = [False] * len(p)
    for i, k in enumerate(order):
        if p[k] > alpha / (len(p) - i):
            break
        reject[k] = True
    return reject


def test_holm_adjusted_p_values_by_hand():
    # sorted: 0.005 * 4 = 0.02, 0.01 * 3 = 0.03, 0.03 * 2 = 0.06, 0.04 * 1 -> max(0.06, 0.04)
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    rng = np.random.default_rng(4)
    for _ in range(200):
        p = list(rng.uniform(0, 0.1, rng.integers(1, 12)))
        for alpha in (0.05, 0.01):
            assert [q <= alpha for q in holm(p)] == holm_by_loop(p, alpha)
    with pytest.raises(StudyStatsError, match="in \\[0, 1\\]"):
        holm([0.2, 1.5])


def test_adjusted_verdicts_are_holms_procedure_over_the_cells():
    rng = np.random.default_rng(9)
    effects = [-3.0, -1.2, -0.7, 0.0, 0.6, 2.5]      # um, proposed - conventional, per cell
    rows = []
    for c, effect in enumerate(effects):
        for s in range(12):
            base = 40 + 10 * rng.normal()
            rows.append(row(c, "conventional", s, rmse=base * 1e-6))
            rows.append(row(c, "proposed", s, rmse=(base + effect + rng.normal()) * 1e-6))
    # Cell 6: deterministic, outside the family.
    rows += [row(6, m, s, rmse=(40 if m == "proposed" else 45) * 1e-6)
             for m in ("proposed", "conventional") for s in range(12)]
    cells = summarize(rows, ["proposed", "conventional"])
    p = []
    for c in range(6):
        d = [r["rmse"] for r in rows if r["cell"] == c and r["method"] == "proposed"]
        e = [r["rmse"] for r in rows if r["cell"] == c and r["method"] == "conventional"]
        p.append(stats.wilcoxon(np.subtract(d, e)).pvalue)
    reject = holm_by_loop(p, 0.05)
    for c in range(6):
        a = cells[c]["adjusted"]
        assert a["family"] == 6 and a["p_value"] == pytest.approx(p[c], rel=1e-12)
        direction = "better" if effects[c] < 0 else "worse"
        assert a["verdict"] == (direction if reject[c] else "neither"), (c, p, a)
    assert cells[6]["adjusted"]["verdict"] == "deterministic"
    # The adjustment can only take verdicts away from a cell's own Wilcoxon test.
    assert sum(reject) < sum(q < 0.05 for q in p)
    # adjust() is idempotent on summarised cells.
    assert [c["adjusted"] for c in adjust(cells)] == [c["adjusted"] for c in cells]


def test_simultaneous_level_covers_the_family_by_bonferroni():
    from cosim.studies.stats import simultaneous_level
    # m intervals each missing with probability alpha / m miss together at most alpha
    assert simultaneous_level(0.95, 1) == pytest.approx(0.95)
    assert 1 - 10 * (1 - simultaneous_level(0.95, 10)) == pytest.approx(0.95)
    for bad in (0, -1, 2.5, True):
        with pytest.raises(StudyStatsError, match="family"):
            simultaneous_level(0.95, bad)
