"""Every verdict rule of cosim.paper.claims, on both sides of its threshold, with hand-made runs."""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import fisher_exact

from cosim.paper.claims import PAPER, SIGNIFICANCE, claim, evaluate, fewer_by_chance
from cosim.paper.metrics import CONVERGENCE_BAND
from cosim.paper.runner import RunRecord, ScenarioResult
from cosim.paper.scenarios import SCENARIOS
from table_model.model import DEFAULT_COEFFICIENTS, VALVE_FLOW_PLUS, steady_state_per_air_mass

DT = 0.005
TIME = np.arange(1001) * DT                     # 0 ... 5 s
K = {round(t, 3): k for k, t in enumerate(TIME)}


def result(name, data_by_case, runs=1):
    """A ScenarioResult of ``name`` with the given samples per case key (a list per run)."""
    scenario = SCENARIOS[name]
    records = []
    for case in scenario.cases:
        datas = data_by_case[case.key]
        datas = datas if isinstance(datas, list) else [datas]
        assert len(datas) == runs
        records += [RunRecord(case, k, k, d, Path(f"{case.key}_{k}.csv"))
                    for k, d in enumerate(datas, start=1)]
    return ScenarioResult(scenario, records, {}, [], Path("."))


def verdicts(metrics):
    return [c["holds"] for c in metrics["claims"]]


def settling(t_settle, offset, u_switch=None, high=3e-4):
    """z = ``high`` from the impulse (1 s) until 1 s + ``t_settle``, then ``offset``.

    Its convergence time is ``t_settle`` if ``|offset| < 1e-4 m`` (else none) and its
    RMSE over 2-4 s is ``|offset|`` for ``t_settle < 1 s``. ``u`` is one G1+ pulse of
    20 ms starting at ``u_switch`` (its last change is at ``u_switch + 0.02``).
    """
    z = np.zeros_like(TIME)
    z[(TIME >= 1.0 - 1e-9) & (TIME < 1.0 + t_settle - 1e-9)] = high
    z[TIME >= 1.0 + t_settle - 1e-9] = offset
    u = np.zeros_like(TIME)
    if u_switch is not None:
        u[K[round(u_switch, 3)]:K[round(u_switch + 0.02, 3)]] = VALVE_FLOW_PLUS
    u[-1] = np.nan                                       # the master leaves it unset
    return {"time": TIME, "z": z, "u": u}


# --- claim ---------------------------------------------------------------------------------

def test_claim_row_shape():
    row = claim("Fig. 1", "x", "1", "2", np.bool_(True))
    assert row == {"ref": "Fig. 1", "claim": "x", "paper": "1", "measured": "2", "holds": True}
    assert type(row["holds"]) is bool
    assert claim("a", "b", "c", "d", None)["holds"] is None


# --- Fig. 6, 7 -----------------------------------------------------------------------------

def pulse_data(pulse, peak_bump, final, lag=0.02):
    """z = ``final`` from the flow's start on, plus a bump of ``peak_bump`` at 0.3 s."""
    start = pulse.start + lag
    z = np.where(TIME >= start - 1e-9, final, 0.0)
    z = z + peak_bump * np.exp(-((TIME - 0.3) / 0.02) ** 2)          # 1 at t = 0.3 exactly
    u = np.where((TIME >= pulse.start - 1e-9) & (TIME < pulse.start + pulse.duration - 1e-9),
                 pulse.level, 0.0)
    u_act = np.where((TIME >= start - 1e-9) & (TIME < start + pulse.duration - 1e-9),
                     pulse.level, 0.0)
    return {"time": TIME, "z": z, "u": u, "u_act": u_act}


def pulse_result(peak_ratio=4.0, final_ratio=4.0, final_error=0.0, lag=0.02):
    """The 5 ms run: steady state the analytic one times ``1 + final_error``, peak 3 times
    that; the 20 ms run: ``final_ratio`` and ``peak_ratio`` times the 5 ms run's."""
    cases = {c.key: c for c in SCENARIOS["pulse"].cases}
    per_kg = steady_state_per_air_mass(DEFAULT_COEFFICIENTS)[0]
    p5, p20 = cases["pulse_5ms"].open_loop, cases["pulse_20ms"].open_loop
    final_5 = p5.level * p5.duration * per_kg * (1 + final_error)
    final_20 = final_ratio * final_5
    # peak = final + bump (the bump's top at 0.3 s, after the flow started)
    data = {"pulse_5ms": pulse_data(p5, 2 * final_5, final_5, lag),
            "pulse_20ms": pulse_data(p20, 3 * peak_ratio * final_5 - final_20, final_20, lag)}
    return result("pulse", data)


def test_pulse_all_hold_on_the_ideal_response():
    m = evaluate(pulse_result())
    assert verdicts(m) == [True, True, True, True]
    assert m["pulse_20ms"]["peak"] / m["pulse_5ms"]["peak"] == pytest.approx(4.0, rel=1e-9)
    assert m["pulse_5ms"]["delay"] == pytest.approx(0.02, abs=1e-12)


@pytest.mark.parametrize("ratio, holds", [(3.45, False), (3.55, True), (4.45, True),
                                          (4.55, False)])
def test_pulse_peak_ratio_band(ratio, holds):
    assert verdicts(evaluate(pulse_result(peak_ratio=ratio)))[0] is holds


@pytest.mark.parametrize("ratio, holds", [(3.45, False), (3.55, True), (4.45, True),
                                          (4.55, False)])
def test_pulse_final_ratio_band(ratio, holds):
    v = verdicts(evaluate(pulse_result(final_ratio=ratio)))
    assert v[1] is holds
    # The 20 ms steady state is off the analytic value unless the ratio is 4.
    assert v[2] is False


@pytest.mark.parametrize("error, holds", [(5e-7, True), (-5e-7, True), (2e-6, False),
                                          (-2e-6, False)])
def test_pulse_integrator_matches_the_analytic_steady_state(error, holds):
    assert verdicts(evaluate(pulse_result(final_error=error)))[2] is holds


@pytest.mark.parametrize("lag, holds", [(0.02, True), (0.015, False), (0.025, False)])
def test_pulse_delay_is_L(lag, holds):
    assert verdicts(evaluate(pulse_result(lag=lag)))[3] is holds


# --- Fig. 8, 9 -----------------------------------------------------------------------------

def single_rate(d5=(0.35, 2e-5), d20=(0.55, 4e-5), c5=0.2, c20=0.21):
    return result("single-rate", {
        "conventional_5ms_discrete": settling(*d5),
        "conventional_20ms_discrete": settling(*d20),
        "conventional_5ms_continuous": settling(c5, 0.0),
        "conventional_20ms_continuous": settling(c20, 0.0)})


def test_single_rate_all_hold():
    m = evaluate(single_rate())
    assert verdicts(m) == [True, True, True]
    d5 = m["conventional_5ms_discrete"]
    assert d5["convergence_time"] == pytest.approx(0.35, abs=1e-9)
    assert d5["rmse"] == pytest.approx(2e-5) and d5["offset"] == pytest.approx(2e-5)
    assert d5["ripple"] == pytest.approx(0.0, abs=1e-18)


@pytest.mark.parametrize("d20, holds", [((0.36, 4e-5), True), ((0.35, 4e-5), False),
                                        ((0.34, 4e-5), False), ((0.2, 2e-4), True)])
def test_single_rate_slower_convergence_at_20ms(d20, holds):
    # The last: the 20 ms run never settles (offset 2e-4 m): slower than any that does.
    assert verdicts(evaluate(single_rate(d20=d20)))[0] is holds


def test_single_rate_never_settling_5ms_is_not_faster():
    assert verdicts(evaluate(single_rate(d5=(0.35, 2e-4), d20=(0.35, 3e-4))))[0] is False


@pytest.mark.parametrize("offset20, holds", [(2.1e-5, True), (2e-5, False), (1.9e-5, False),
                                             (-3e-5, True)])
def test_single_rate_larger_residual_error_at_20ms(offset20, holds):
    assert verdicts(evaluate(single_rate(d20=(0.55, offset20))))[1] is holds


@pytest.mark.parametrize("c20, holds", [(0.235, True), (0.245, False), (0.165, True),
                                        (0.155, False)])
def test_single_rate_continuous_within_20_percent(c20, holds):
    # c5 = 0.2 s: the ratio c20 / c5 must lie in (0.8, 1.2).
    assert verdicts(evaluate(single_rate(c5=0.2, c20=c20)))[2] is holds


# --- Fig. 13 -------------------------------------------------------------------------------

def impulse(p=(0.36, 1.4e-5), c=(0.535, 4.3e-5), e=(0.36, 1.4e-5)):
    return result("impulse", {"proposed": settling(*p), "conventional": settling(*c),
                              "exact": settling(*e)})


def test_impulse_all_hold():
    assert verdicts(evaluate(impulse())) == [True, True, True]


@pytest.mark.parametrize("p_offset, holds", [(4.2e-5, True), (4.3e-5, False),
                                             (-4.4e-5, False)])
def test_impulse_smaller_rmse(p_offset, holds):
    assert verdicts(evaluate(impulse(p=(0.36, p_offset), e=(0.36, p_offset))))[0] is holds


@pytest.mark.parametrize("p_time, c, holds", [(0.53, (0.535, 4.3e-5), True),
                                              (0.535, (0.535, 4.3e-5), False),
                                              (0.54, (0.535, 4.3e-5), False),
                                              (0.9, (0.2, 2e-4), True)])
def test_impulse_faster_convergence(p_time, c, holds):
    assert verdicts(evaluate(impulse(p=(p_time, 1.4e-5), c=c)))[1] is holds


@pytest.mark.parametrize("e_offset, holds", [(1.4e-5 / 1.09, True), (1.4e-5 / 1.11, False),
                                             (1.4e-5 / 0.91, True), (1.4e-5 / 0.89, False)])
def test_impulse_gradient_like_exact_within_10_percent(e_offset, holds):
    assert verdicts(evaluate(impulse(e=(0.36, e_offset))))[2] is holds


# --- Fig. 16 -------------------------------------------------------------------------------

def kalman_result(p_gain=0.3, lag_samples=(1, 0, 0), z_follow=0.03):
    """Truths are pulses after the impulse; estimates are lagged truths plus scaled noise.

    ``hat - truth`` for p_a and p_b is ``p_gain`` times the measurement noise outside the
    lag window, so their variance ratio is about ``p_gain ** 2``; each estimate lags its
    truth by the given samples of 5 ms (dz, p_a, p_b); z_hat - z_meas = ``z_follow * z``.
    """
    rng = np.random.default_rng(7)
    bump = np.exp(-((TIME - 1.2) / 0.04) ** 2)
    d = {"time": TIME, "u": np.zeros_like(TIME)}
    for name, amp, sigma, lag in (("dz", 0.07, 0.004, lag_samples[0]),
                                  ("p_a", 3000.0, 230.0, lag_samples[1]),
                                  ("p_b", 2500.0, 230.0, lag_samples[2])):
        truth = amp * bump
        noise = rng.normal(0, sigma, TIME.size)
        d[name], d[f"{name}_meas"] = truth, truth + noise
        d[f"{name}_hat"] = np.concatenate([np.zeros(lag), truth[:TIME.size - lag]]) + \
            p_gain * noise * ((TIME < 0.99) | (TIME > 1.51))      # none in the lag window
    z = 2.7e-3 * bump
    d["z"], d["z_meas"] = z, z + rng.normal(0, 6e-6, TIME.size)
    d["z_hat"] = d["z_meas"] + z_follow * z
    return result("kalman", {"proposed_kalman": d})


def test_kalman_all_rules_on_a_good_filter():
    m = evaluate(kalman_result())
    assert verdicts(m) == [True, True, True]
    assert [m["lag"][n] for n in ("dz", "p_a", "p_b")] == pytest.approx([0.005, 0.0, 0.0])
    assert m["z_estimate_vs_measurement"]["rms_relative"] == pytest.approx(0.03, rel=1e-9)


@pytest.mark.parametrize("gain, holds", [(0.35, True), (0.6, False)])
def test_kalman_noise_removed_below_0_2(gain, holds):
    m = evaluate(kalman_result(p_gain=gain))
    # The noise is left out over 0.99-1.51 s, a tenth of the run: the ratio is just below.
    assert 0.8 * gain ** 2 < m["variance_ratio"]["p_a"] < 1.05 * gain ** 2
    assert verdicts(m)[0] is holds


@pytest.mark.parametrize("lags, holds", [((8, 0, 0), True), ((0, 8, 0), True),
                                         ((0, 0, 9), False), ((10, 0, 0), False)])
def test_kalman_small_lag_at_most_40ms(lags, holds):
    m = evaluate(kalman_result(lag_samples=lags))
    assert max(m["lag"]["dz"], m["lag"]["p_a"], m["lag"]["p_b"]) == \
        pytest.approx(max(lags) * DT, abs=1e-12)
    assert verdicts(m)[1] is holds


@pytest.mark.parametrize("follow, holds", [(0.049, True), (0.051, False)])
def test_kalman_z_estimate_follows_the_measurement_within_5_percent(follow, holds):
    assert verdicts(evaluate(kalman_result(z_follow=follow)))[2] is holds


# --- Tab. 1, 2, Fig. 17-19 -----------------------------------------------------------------

def experiment(proposed, conventional):
    """Runs from (t_settle, offset, u_switch) triples; 10 of each."""
    return result("experiment", {"proposed": [settling(*r) for r in proposed],
                                 "conventional": [settling(*r) for r in conventional]},
                  runs=len(proposed))


GOOD_P = [(0.5, 4e-5, 2.0)] * 9 + [(0.4, 3e-5, 2.2)]
GOOD_C = [(0.3, 1.6e-4, 1.3)] * 8 + [(0.6, 5e-5, 1.4), (0.7, 6e-5, 1.36)]


def claims_of(proposed=GOOD_P, conventional=GOOD_C):
    return evaluate(experiment(proposed, conventional))


def pick(m, ref, start):
    rows = [c for c in m["claims"] if c["ref"] == ref and c["claim"].startswith(start)]
    assert len(rows) == 1, (ref, start)
    return rows[0]


def test_experiment_metrics_on_constructed_runs():
    m = claims_of()
    p, c = m["proposed"], m["conventional"]
    assert p["rmse_mean"] == pytest.approx((9 * 4e-5 + 3e-5) / 10)
    assert p["none"] == 0 and c["none"] == 8
    assert p["convergence_mean"] == pytest.approx((9 * 0.5 + 0.4) / 10)
    assert c["convergence_mean"] == pytest.approx(0.65)
    assert p["best_run"] == 10 and c["best_run"] == 9
    assert c["last_switch"][:8] == [pytest.approx(1.32)] * 8
    assert [c["holds"] for c in m["claims"]] == [True, True, True, None, True, True]


@pytest.mark.parametrize("offset_p, holds", [(1.38e-4, True), (1.4e-4, False)])
def test_experiment_average_rmse(offset_p, holds):
    # Conventional mean RMSE: (8 * 1.6e-4 + 5e-5 + 6e-5) / 10 = 1.39e-4 m.
    m = claims_of(proposed=[(0.5, offset_p, 2.0)] * 10)
    assert pick(m, "Tab. 1", "average RMSE")["holds"] is holds


@pytest.mark.parametrize("t_p, holds", [(0.64, True), (0.66, False)])
def test_experiment_average_convergence_of_the_settled_runs(t_p, holds):
    m = claims_of(proposed=[(t_p, 4e-5, 2.0)] * 10)          # conventional: 0.65 s
    row = pick(m, "Tab. 2", "average convergence")
    assert row["holds"] is holds
    assert "10 and 2 of 10 runs that settle" in row["measured"]


def test_experiment_average_convergence_is_only_reported_if_no_conventional_run_settles():
    m = claims_of(conventional=[(0.3, 1.6e-4, 1.3)] * 10)
    assert pick(m, "Tab. 2", "average convergence")["holds"] is None


def test_fewer_by_chance_is_fishers_one_sided_test():
    for a, b in [(0, 8), (2, 5), (3, 3), (5, 2), (0, 0), (10, 10), (1, 4)]:
        ref = fisher_exact([[a, 10 - a], [b, 10 - b]], alternative="less").pvalue
        assert fewer_by_chance(a, b, 10) == pytest.approx(ref, rel=1e-12)
    # Hand count for 0 vs 8: the 8 events all on the other 10 runs, C(12, 10) / C(20, 10).
    assert fewer_by_chance(0, 8, 10) == pytest.approx(66 / 184756, rel=1e-12)
    with pytest.raises(ValueError, match="k_a = 11"):
        fewer_by_chance(11, 0, 10)


def never(n):
    return [(0.3, 2e-4, 2.0)] * n


@pytest.mark.parametrize("none_p, none_c, holds", [
    (0, 8, True),      # p = 0.00036
    (2, 5, False),     # the paper's own counts: p = 0.17, not beyond chance
    (0, 4, True),      # p = 0.043
    (0, 3, False),     # p = 0.11
    (1, 5, False),     # p = 0.070
    (5, 5, False), (6, 2, False)])
def test_experiment_fewer_runs_never_settle(none_p, none_c, holds):
    proposed = never(none_p) + [(0.5, 4e-5, 2.0)] * (10 - none_p)
    conventional = never(none_c) + [(0.6, 5e-5, 1.3)] * (10 - none_c)
    m = claims_of(proposed, conventional)
    row = pick(m, "Tab. 2", "runs that never settle")
    chance = fisher_exact([[none_p, 10 - none_p], [none_c, 10 - none_c]],
                          alternative="less").pvalue
    assert bool(none_p < none_c and chance < SIGNIFICANCE) is holds    # the table is the rule
    assert row["holds"] is holds
    assert f"{none_p} vs {none_c}" in row["measured"]
    counts = pick(m, "Tab. 2", "... and the counts")
    assert counts["holds"] is None
    same = (none_p, none_c) == (PAPER["none_proposed"], PAPER["none_conventional"])
    assert ("not the same" in counts["measured"]) is not same


@pytest.mark.parametrize("best_p, best_c, holds, why", [
    ((0.4, 3e-5), (0.6, 5e-5), True, None),
    ((0.4, 5.5e-5), (0.6, 5e-5), False, "the conventional one has the smaller RMSE"),
    ((0.6, 3e-5), (0.6, 5e-5), False, "does not settle sooner"),
    ((0.7, 3e-5), (0.6, 5e-5), False, "does not settle sooner")])
def test_experiment_fig19_best_runs(best_p, best_c, holds, why):
    proposed = [(0.5, 6e-5, 2.0)] * 9 + [(*best_p, 2.2)]
    conventional = [(0.3, 1.6e-4, 1.3)] * 8 + [(*best_c, 1.4), (0.7, 8e-5, 1.36)]
    m = claims_of(proposed, conventional)
    row = pick(m, "Fig. 19", "the best run")
    assert row["holds"] is holds
    assert "runs 10 and 9" in row["measured"]
    if why:
        assert why in row["measured"]


def test_experiment_fig19_a_best_conventional_run_that_never_settles_loses():
    conventional = [(0.3, 1.6e-4, 1.3)] * 9 + [(0.3, 1.2e-4, 1.3)]
    m = claims_of(conventional=conventional)
    assert pick(m, "Fig. 19", "the best run")["holds"] is True


@pytest.mark.parametrize("last_c, last_p, holds", [
    (1.46, 2.0, True),            # conventional's last change at 1.48 s <= 1.5 s
    (1.5, 2.0, False),            # ... at 1.52 s
    (1.3, 1.46, False),           # the proposed never switches after 1.5 s
    (1.3, 1.5, True)])            # ... its last change at 1.52 s
def test_experiment_fig17_18_input_stops(last_c, last_p, holds):
    proposed = [(0.5, 4e-5, 1.2)] * 9 + [(0.5, 4e-5, last_p)]
    conventional = [(0.3, 1.6e-4, 1.3)] * 9 + [(0.6, 5e-5, last_c)]
    m = claims_of(proposed, conventional)
    assert pick(m, "Fig. 17, 18", "the conventional")["holds"] is holds


def test_experiment_needs_as_many_runs_of_each_method():
    res = experiment(GOOD_P, GOOD_C)
    res.runs = [r for r in res.runs if not (r.case.key == "conventional" and r.run == 10)]
    with pytest.raises(ValueError, match="10 and 9 runs"):
        evaluate(res)


def test_settling_helper_has_the_advertised_metrics():
    d = settling(0.35, 2e-5)
    from cosim.paper.metrics import convergence_time, rmse
    assert convergence_time(d["time"], d["z"], 1.0) == pytest.approx(0.35, abs=1e-9)
    assert rmse(d["time"], d["z"]) == pytest.approx(2e-5)
    assert math.isnan(convergence_time(d["time"], settling(0.3, CONVERGENCE_BAND)["z"], 1.0))
