"""Two studies compared seed for seed (cosim.studies.compare), against scipy and brute force."""

import numpy as np
import pytest
from scipy import stats

from cosim.studies.compare import CompareError, check_pairing, check_studies, compare_runs

SEEDS = list(range(1, 13))
METHODS = ("proposed", "conventional")
#: Standardized per-seed noise: mean 0, sample deviation 1 exactly, so a pair's t statistic
#: is its effect times sqrt(n) (in units of this deviation).
_E = np.random.default_rng(5).normal(size=len(SEEDS))
UNIT = (_E - _E.mean()) / _E.std(ddof=1)
SD = 2e-6                                    # [m] the per-seed spread of the differences
#: The mode's effect per (cell, method) [in SD]: clearly better, borderline (t = 2.7: beyond
#: the plain 95 % interval, not beyond the family's), clearly worse, nothing.
EFFECT = {(0, "proposed"): -8.0, (0, "conventional"): -2.7 / np.sqrt(len(SEEDS)),
          (1, "proposed"): +5.0, (1, "conventional"): 0.3, (2, "proposed"): -12.0,
          (2, "conventional"): -6.0}


def rows_of(effect=None, cells=3, methods=METHODS, seeds=SEEDS, drop=()):
    """``without`` and ``with`` rows: a large spread shared by both, and the pair's effect."""
    base = np.random.default_rng(9).normal(50e-6, 15e-6, size=(cells, len(methods), len(seeds)))
    off, on = [], []
    for c in range(cells):
        for i, m in enumerate(methods):
            for k, s in enumerate(seeds):
                row = {"cell": c, "method": m, "seed": s, "status": "ok",
                       "rmse": float(base[c, i, k]), "settles": k % 3 != 0,
                       "switches": 20, "tail_switches": k % 4, "peak": 1e-3,
                       "convergence_time": 0.5}
                off.append(row)
                if (c, m, s) in drop:
                    continue
                e = (effect or EFFECT).get((c, m), 0.0)
                on.append({**row, "rmse": float(base[c, i, k] + (e + UNIT[k % len(UNIT)]) * SD),
                           "settles": True, "tail_switches": 0 if k % 5 else 1})
    return off, on


def scipy_interval(off, on, cell, method, level):
    a = np.array([r["rmse"] for r in on if (r["cell"], r["method"]) == (cell, method)])
    b = np.array([r["rmse"] for r in off if (r["cell"], r["method"]) == (cell, method)])
    return stats.ttest_rel(a, b).confidence_interval(level), float(np.mean(a - b))


def test_each_pair_has_scipy_paired_intervals_plain_and_bonferroni_adjusted():
    off, on = rows_of()
    result = compare_runs(off, on, confidence=0.95)
    m = len(EFFECT)
    assert result["family"] == m and result["level"] == pytest.approx(1 - 0.05 / m)
    assert [(p["cell"], p["method"]) for p in result["pairs"]] == \
        [(c, meth) for c in range(3) for meth in METHODS]
    for p in result["pairs"]:
        for key, level in (("difference", 0.95), ("adjusted", 1 - 0.05 / m)):
            ci, mean = scipy_interval(off, on, p["cell"], p["method"], level)
            d = p[key]
            assert d["n"] == len(SEEDS)
            assert d["mean"] == pytest.approx(mean, rel=1e-12)
            assert (d["ci_low"], d["ci_high"]) == pytest.approx((ci.low, ci.high), rel=1e-9)
        # each side's own mean, from the rows
        own = [r["rmse"] for r in off if (r["cell"], r["method"]) == (p["cell"], p["method"])]
        assert p["without"]["mean"] == pytest.approx(np.mean(own))


def test_outcomes_are_the_adjusted_intervals_counted_by_brute_force():
    off, on = rows_of()
    result = compare_runs(off, on, confidence=0.95)
    m = len(EFFECT)
    want = {}
    for (c, meth) in EFFECT:
        ci, _ = scipy_interval(off, on, c, meth, 1 - 0.05 / m)
        want[(c, meth)] = "better" if ci.high < 0 else "worse" if ci.low > 0 else "undecided"
    got = {(p["cell"], p["method"]): p["outcome"] for p in result["pairs"]}
    assert got == want
    assert result["counts"] == {o: list(want.values()).count(o)
                                for o in ("better", "worse", "undecided")}
    assert result["shares"]["better"] == pytest.approx(result["counts"]["better"] / m)
    # The borderline pair: beyond the plain interval, not beyond the family's.
    border = next(p for p in result["pairs"] if (p["cell"], p["method"]) == (0, "conventional"))
    assert border["difference"]["ci_high"] < 0 and border["outcome"] == "undecided"
    assert got[(1, "proposed")] == "worse" and got[(0, "proposed")] == "better"


def test_holm_verdicts_are_scipy_wilcoxon_with_holms_loop():
    off, on = rows_of()
    result = compare_runs(off, on, confidence=0.95)
    p = []
    for pair in result["pairs"]:
        a = [r["rmse"] for r in on if (r["cell"], r["method"]) == (pair["cell"], pair["method"])]
        b = [r["rmse"] for r in off if (r["cell"], r["method"]) == (pair["cell"], pair["method"])]
        d = np.subtract(a, b)
        p.append((stats.wilcoxon(d).pvalue, np.median(d)))
    order = sorted(range(len(p)), key=lambda i: p[i][0])
    rejected = set()
    for i, k in enumerate(order):
        if p[k][0] > 0.05 / (len(p) - i):
            break
        rejected.add(k)
    want = ["neither" if k not in rejected else "better" if p[k][1] < 0 else "worse"
            for k in range(len(p))]
    assert [pair["holm"]["verdict"] for pair in result["pairs"]] == want
    assert result["holm_counts"] == {"better": want.count("better"),
                                     "worse": want.count("worse"),
                                     "neither": want.count("neither")}


def test_tail_switches_and_settle_shares_of_both_sides():
    off, on = rows_of()
    result = compare_runs(off, on)
    assert result["tail_switches"]["without"]["mean"] == \
        pytest.approx(np.mean([r["tail_switches"] for r in off]))
    assert result["tail_switches"]["with"]["mean"] == \
        pytest.approx(np.mean([r["tail_switches"] for r in on]))
    assert result["settles"]["with"]["mean"] == 1.0
    assert result["settles"]["without"]["count"] == sum(r["settles"] for r in off)
    pair = result["pairs"][0]
    assert pair["tail_switches"]["with"]["n"] == len(SEEDS)


def test_a_failed_run_leaves_its_seed_unpaired_not_the_design_broken():
    off, on = rows_of()
    on[3] = {**on[3], "status": "failed", "rmse": None, "settles": None, "switches": None,
             "tail_switches": None, "peak": None, "convergence_time": None}
    result = compare_runs(off, on)
    first = result["pairs"][0]
    assert first["difference"]["n"] == len(SEEDS) - 1 and first["difference"]["unpaired"] == 1


@pytest.mark.parametrize("change, words", [
    (dict(cells=2), "the cells differ (only without: 2)"),
    (dict(methods=("proposed",)), "the methods differ (only without: 'conventional')"),
    (dict(drop={(1, "conventional", 4), (1, "conventional", 5)}),
     "cell 1 (conventional): the seeds differ (only without: 4-5)"),
])
def test_studies_of_other_cells_methods_or_seeds_are_refused_by_name(change, words):
    off, _ = rows_of()
    _, on = rows_of(**change)
    with pytest.raises(CompareError) as info:
        compare_runs(off, on)
    assert words in str(info.value)


def test_seeds_on_the_other_side_only_are_named_too():
    off, _ = rows_of()
    _, on = rows_of(seeds=SEEDS + [13])
    with pytest.raises(CompareError, match=r"cell 0 \(proposed\): the seeds differ \(only "
                                           r"with: 13\)"):
        check_pairing(off, on)


def summary(**study):
    base = {"scenario": "experiment", "methods": list(METHODS), "plant": "linear",
            "disturbance": {"distribution": "uniform", "impulse_spread": 0.2,
                            "impulse_window": None},
            "seeds": {"count": 12, "first": 1, "last": 12}}
    cells = study.pop("cells", [{"cell": 0, "params": {"plant.L": 0.02}}])
    return {"study": {**base, **study}, "cells": cells}


@pytest.mark.parametrize("other, words", [
    (summary(disturbance={"distribution": "fixed"}), "the disturbance (each seed's impulse) "
                                                     "differ"),
    (summary(scenario="impulse"), "the base scenario differ"),
    (summary(seeds={"count": 20, "first": 1, "last": 20}), "the seeds differ"),
    (summary(cells=[{"cell": 0, "params": {"plant.L": 0.03}}]),
     "cell 0: the parameters differ (plant.L = 0.02 without, 0.03 with)"),
    (summary(cells=[]), "the cells differ: 1 without, 0 with"),
])
def test_study_records_that_are_not_twins_are_refused_by_name(other, words):
    with pytest.raises(CompareError) as info:
        check_studies(summary(), other)
    assert words in str(info.value)
    check_studies(summary(), summary())               # twins pass


def test_the_methods_keep_the_order_given():
    off, on = rows_of()
    result = compare_runs(off, on, methods=("conventional", "proposed"))
    assert [p["method"] for p in result["pairs"][:2]] == ["conventional", "proposed"]
