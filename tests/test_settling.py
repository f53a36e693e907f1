"""The settling mode (beyond the paper): its rest prediction against a simulation, its
planner against a brute force, its refusals, and the closed loop it gives in both builds."""

import itertools

import numpy as np
import pytest

from controller_fmu.controller import ControllerSettings, MultirateController
from controller_fmu.parameters import settings_from_parameters
from controller_fmu.design import lift
from controller_fmu.settling import (GAIN_TOLERANCE, Z_CONFIDENCE, RestEstimator, Settler,
                                     Shield, outcome_surprises, plan_cost, plan_pulses,
                                     pulse_sequence, rest_gain, settling_design)
from cosim.host.fmus import FmuPair, run_cosim
from cosim.host.inprocess import run_inprocess
from cosim.paper.metrics import rmse, switches_after
from cosim.paper.scenarios import CONVENTIONAL_5_SETTINGS, SCENARIOS
from table_model.model import DEFAULT_COEFFICIENTS, continuous_matrices
from table_model.discretization import augment_delay, c2d_zoh
from helpers import CONTROLLER, PLANT


def case_of(scenario, key):
    return next(c for c in SCENARIOS[scenario].cases if c.key == key)


@pytest.mark.parametrize("T_u, d", [(0.005, 4), (0.02, 1), (0.005, 7)])
def test_the_rest_prediction_is_where_the_simulated_table_comes_to_rest(T_u, d):
    # Exact ZOH model with the delay line, the valves closed from now on, simulated for
    # 200 s (by squaring the transition matrix): every mode but the air content decays.
    A_c, B_c, _ = continuous_matrices(DEFAULT_COEFFICIENTS)
    At, Bt = augment_delay(*c2d_zoh(A_c, B_c, T_u), d)
    far = np.linalg.matrix_power(At, int(round(200.0 / T_u)))
    g = rest_gain(DEFAULT_COEFFICIENTS, T_u, d)
    rng = np.random.default_rng(7)
    scale = np.array([1e-4, 1e-3, 30.0, 30.0] + [2.7e-4] * d)
    for _ in range(20):
        x = rng.standard_normal(4 + d) * scale
        simulated = (far @ x)[0]
        assert abs(simulated) > 1e-7                  # a rest that is not zero
        assert g @ x == pytest.approx(simulated, rel=1e-9, abs=0)
        assert np.abs((far @ x)[1]) < 1e-12           # at rest indeed


R_E = (3.86e-11, 1.91e-05, 54300.0, 50900.0)   # Eq. 25's variances


def augmented(T_u, d):
    A_c, B_c, _ = continuous_matrices(DEFAULT_COEFFICIENTS)
    return augment_delay(*c2d_zoh(A_c, B_c, T_u), d)


def design_for(T_u=0.005, T_y=0.02, d=4, wait=0.2, price=0.1, pulses=4, slots=4):
    """A settling design on the default model, its period matrix built here."""
    At, Bt = augmented(T_u, d)
    Am, _ = lift(At, Bt, int(round(T_y / T_u)))
    return settling_design(DEFAULT_COEFFICIENTS, T_u, T_y, d, Am, R_E, 2.7e-4, -2.57e-4, wait,
                           price, pulses, slots)


def test_one_pulse_moves_the_rest_by_its_air_as_the_design_says():
    D = design_for()
    # A G+ pulse of 5 ms entering the delay line: the rest moves by shift_plus.
    x = np.zeros(8)
    x[-1] = 2.7e-4
    assert D.gain @ x == pytest.approx(D.shift_plus, rel=1e-12)
    assert 30e-6 < D.shift_plus < 33e-6 and -31e-6 < D.shift_minus < -29e-6
    # The conventional law at 20 ms still fires 5 ms pulses (T_y / slots).
    C = design_for(T_u=0.02, d=1)
    assert C.shift_plus == pytest.approx(D.shift_plus, rel=1e-12)


def brute_force(r, sigma, plus, minus, price, max_pulses):
    """Every sequence in {G-, 0, G+}^max_pulses: the lowest cost and the (n+, n-) giving it."""
    best = (r * r, 0, 0)
    for seq in itertools.product((-1, 0, 1), repeat=max_pulses):
        i, j = seq.count(1), seq.count(-1)
        c = plan_cost(r, sigma, i * plus + j * minus, i + j, price)
        if c < best[0]:
            best = (c, i, j)
    return best


def test_the_planner_finds_the_brute_force_optimum_on_random_offsets():
    rng = np.random.default_rng(11)
    plus, minus = 31.6e-6, -30.1e-6
    for trial in range(300):
        M = int(rng.integers(1, 7))
        r = float(rng.uniform(-150e-6, 150e-6))
        sigma = float(rng.choice([0.0, rng.uniform(0, 10e-6)]))
        price = float(rng.uniform(0.001, 0.9)) * minus ** 2
        i, j = plan_pulses(r, sigma, plus, minus, price, M)
        cost, bi, bj = brute_force(r, sigma, plus, minus, price, M)
        assert i + j <= M
        got = plan_cost(r, sigma, i * plus + j * minus, i + j, price) if i + j else r * r
        assert got == pytest.approx(cost, rel=1e-12, abs=1e-24), (trial, r, sigma, M)


def every_pair(r, sigma, plus, minus, price, max_pulses, max_net=None):
    """All (n+, n-) with n+ + n- <= max_pulses (and |n+ - n-| <= max_net), by total then
    n+: the first lowest cost."""
    best = (r * r, 0, 0)
    for total in range(1, max_pulses + 1):
        for i in range(total + 1):
            if max_net is not None and abs(2 * i - total) > max_net:
                continue
            c = plan_cost(r, sigma, i * plus + (total - i) * minus, total, price)
            if c < best[0]:
                best = (c, i, total - i)
    return best[1:]


def test_the_planner_s_choice_is_every_pair_s_up_to_the_largest_plans():
    # Long plans (up to settle_pulses = 64), fine lattices and wide intervals: the planner
    # looks at two candidates per total, this at all of them.
    rng = np.random.default_rng(12)
    for trial in range(400):
        plus = float(rng.uniform(20e-6, 40e-6))
        minus = -plus * float(rng.uniform(0.9, 1.1))
        M = int(rng.integers(1, 65))
        r = float(rng.uniform(-400e-6, 400e-6))
        sigma = float(rng.choice([0.0, rng.uniform(0, 20e-6)]))
        price = float(rng.uniform(0.0005, 0.5)) * min(plus, -minus) ** 2
        net = None if trial % 2 else int(rng.integers(1, 9))
        assert plan_pulses(r, sigma, plus, minus, price, M, max_net=net) == every_pair(
            r, sigma, plus, minus, price, M, net), trial
    assert plan_pulses(50e-6, float("inf"), plus, minus, price, 8) == (0, 0)


def test_a_single_pulse_is_fired_from_half_a_step_plus_half_the_price():
    plus, minus, price = 31.6e-6, -30.1e-6, 0.1
    p = price * 30.1e-6 ** 2
    edge = (1 + price) / 2 * 30.1e-6          # for G-: (r - 30.1)^2 + p < r^2
    assert plan_pulses(edge * 1.001, 0.0, plus, minus, p, 1) == (0, 1)
    assert plan_pulses(edge * 0.999, 0.0, plus, minus, p, 1) == (0, 0)
    # The same offset with an uncertain estimate: the plan must pay for z sigma too.
    assert plan_pulses(edge * 1.001, 1e-6, plus, minus, p, 1) == (0, 0)
    assert Z_CONFIDENCE == 2.0


def free_response(D, x0, periods):
    """Noise-free measurements of the design model left alone: x~ <- Am x~ every period."""
    x, ys = np.array(x0, dtype=float), []
    for _ in range(periods):
        ys.append(x[:4].copy())
        x = D.period @ x
    return ys


def test_the_window_estimate_is_the_rest_of_the_free_response_and_its_error_its_sigma():
    D = design_for()
    rng = np.random.default_rng(5)
    scale = np.array([1e-4, 1e-3, 30.0, 30.0] + [2.7e-4] * 4)
    noise = np.sqrt(R_E)
    # Noise-free, a moving table and air still in the delay line: the rest exactly.
    for _ in range(10):
        x0 = rng.standard_normal(8) * scale
        w = RestEstimator(D)
        for y in free_response(D, x0, 6):
            w.add(y, x0[4:])
        rest, sigma = w.estimate()
        assert rest == pytest.approx(D.gain @ x0, rel=1e-9, abs=1e-15)
        assert sigma < 1e-11                   # rounding only: 1e-6 of a pulse step
    # With the measurement noise of R_e: the errors over many windows have the spread the
    # estimator states (a chi-square check of sigma, 400 windows: within 15 %).
    z_scores = []
    for _ in range(400):
        x0 = rng.standard_normal(8) * scale
        w = RestEstimator(D)
        for y in free_response(D, x0, 10):
            w.add(y + noise * rng.standard_normal(4), x0[4:])
        rest, sigma = w.estimate()
        z_scores.append((rest - D.gain @ x0) / sigma)
    assert abs(np.mean(z_scores)) < 0.2
    assert 0.85 < np.std(z_scores) < 1.15
    # ... and the window beats one measurement's prediction by far (50 um alone).
    one = np.sqrt(np.sum(D.gain[:4] ** 2 * np.array(R_E)))
    assert sigma < one / 3


def simulate_pulses(signs, seconds=1.0):
    """z [m] of the design model at rest, given 5 ms pulses (+1 G+, -1 G-), then closed valves."""
    At, Bt = augmented(0.005, 4)
    x, z = np.zeros(8), []
    for k in range(int(round(seconds / 0.005))):
        s = signs[k] if k < len(signs) else 0
        x = At @ x + Bt.ravel() * (2.7e-4 if s > 0 else -2.57e-4 if s < 0 else 0.0)
        z.append(x[0])
    return np.array(z)


def test_the_pulse_order_keeps_the_pairs_from_ringing_the_table():
    for i, j in ((3, 1), (0, 5), (7, 7), (10, 11), (12, 4)):
        seq = pulse_sequence(i, j)
        assert seq.count(1) == i and seq.count(-1) == j
        odd = abs(i - j)
        assert len(set(seq[:odd])) <= 1                # the unpaired pulses first
    # Ten pairs: fired +- +- ..., the doublets add up and ring the table (a 30 um swing
    # for a 15 um step); ordered +- -+ ..., the table moves to its new rest with a third
    # of the deviation (the model simulated).
    naive, ordered = [1, -1] * 10, pulse_sequence(10, 10)
    za, zb = simulate_pulses(naive, 3.0), simulate_pulses(ordered, 3.0)
    assert zb[-1] == pytest.approx(za[-1], rel=1e-3)   # 3 s: nearly at the same rest
    dev = [np.sqrt(np.mean((z[:200] - z[-1]) ** 2)) for z in (za, zb)]
    assert dev[1] < dev[0] / 3


def test_a_plan_goes_out_and_the_law_takes_over():
    D = design_for(wait=0.04, pulses=8)
    s = Settler(D)
    law_quiet = [0.0] * 4
    x0 = np.zeros(8)
    x0[0] = 200e-6 / D.gain[0]                 # the air of a rest at 200 um, the ball at z
    ys = free_response(D, x0, 2)
    assert D.gain @ x0 == pytest.approx(200e-6)
    assert s.decide(law_quiet, ys[0], x0[4:], 2.7e-4, -2.57e-4) is None   # waiting (1 < 2)
    out = s.decide(law_quiet, ys[1], x0[4:], 2.7e-4, -2.57e-4)   # sigma 0: plan at once
    # 200 um: seven G- pulses (-211 um) would be the best of up to 8, but a plan moves the
    # rest by at most one period of pulses (4 unpaired), then the next window checks.
    assert plan_pulses(200e-6, 0.0, D.shift_plus, D.shift_minus, D.price, 8) == (0, 7)
    assert plan_pulses(200e-6, 0.0, D.shift_plus, D.shift_minus, D.price, 8,
                       max_net=4) == (0, 4)
    assert out == [-2.57e-4] * 4 and s.acting and s.pending == []
    # A longer plan (pairs after the unpaired pulses), and the law acting: the rest of the
    # plan is dropped.
    s.pending = pulse_sequence(1, 3)[4:] + [1, -1]
    assert s.decide([2.7e-4, 0, 0, 0], ys[1], x0[4:], 2.7e-4, -2.57e-4) is None
    assert s.pending == [] and not s.acting


@pytest.mark.parametrize("key", ["proposed", "conventional", "exact"])
def test_noise_free_the_table_settles_within_the_lattice_and_the_valve_goes_quiet(key):
    case = case_of("impulse", key)
    without = run_inprocess(case.schedule, case.plant, case.controller)
    params = {**case.controller, "settle": True, "settle_pulses": 1, "settle_price": 0.1}
    with_mode = run_inprocess(case.schedule, case.plant, params)
    t = with_mode["time"]
    # Quiet after 3 s, and at rest within (1 + price) / 2 of a 5 ms pulse's step.
    assert switches_after(t, with_mode["u"], 3.0) == 0
    D = MultirateController(settings_from_parameters(params, 4)).settling_design
    step = max(D.shift_plus, -D.shift_minus)
    assert abs(with_mode["z"][-1]) <= (1 + 0.1) / 2 * step
    before, after = rmse(t, without["z"]), rmse(t, with_mode["z"])
    assert after <= before
    if abs(without["z"][-1]) > (1 + 0.1) / 2 * step:   # the mode had something to do
        assert after < 0.5 * before


@pytest.mark.parametrize("key", ["proposed", "exact", "conventional"])
def test_noise_free_fig13_the_plan_runs_unanswered_and_the_feedforward_holds_its_shift(
        key, monkeypatch):
    # Record every decision: the law must not answer the mode's pulses (the law regulates the
    # deviation from their response), and that response carries exactly the plan's rest shift.
    log = []
    decide = MultirateController.decide

    def recording(self, y):
        out = decide(self, y)
        if self.settler is not None:
            log.append((self.settler.acting, self.output[:], self.feedforward.copy(),
                        self.settling_design))
        return out

    monkeypatch.setattr(MultirateController, "decide", recording)
    case = case_of("impulse", key)
    run = run_inprocess(case.schedule, case.plant, {**case.controller, "settle": True})
    acting = [k for k, entry in enumerate(log) if entry[0]]
    assert acting, "the mode had an offset to remove"
    first, last = acting[0], acting[-1]
    assert acting == list(range(first, last + 1))            # one plan, never cancelled
    D = log[0][3]
    fired = [u for entry in log[first:last + 1] for u in entry[1] if u != 0.0]
    shift = sum(D.shift_plus if u > 0 else D.shift_minus for u in fired)
    g = D.gain
    assert g @ log[last][2] == pytest.approx(shift, rel=1e-9)
    assert g @ log[-1][2] == pytest.approx(shift, rel=1e-9)   # ... for the rest of the run
    # The goal of the noise-free impulse: the MPCs within 5 um RMSE (2-4 s), from 14.3 um.
    without = run_inprocess(case.schedule, case.plant, case.controller)
    t = run["time"]
    assert rmse(t, run["z"]) < 0.35 * rmse(t, without["z"])
    if key != "conventional":
        assert rmse(t, run["z"]) <= 5e-6


def test_the_conventional_law_with_the_mode_settles_in_every_noisy_run():
    case = case_of("experiment", "conventional")
    for seed in (1, 2, 3):
        plant = {**case.plant, "seed": seed}
        base = run_inprocess(case.schedule, plant, case.controller)
        mode = run_inprocess(case.schedule, plant, {**case.controller, "settle": True})
        assert rmse(mode["time"], mode["z"]) < 0.5 * rmse(base["time"], base["z"])
        assert switches_after(mode["time"], mode["u"], 3.5) == 0


@pytest.mark.parametrize("params, words", [
    ({"settle_wait": -0.1}, "settle_wait = -0.1 s must be in (0, 10]"),
    ({"settle_wait": 0.0}, "settle_wait = 0.0 s must be in (0, 10]"),
    ({"settle_price": 1.0}, "settle_price = 1.0 must be in (0, 1)"),
    ({"settle_price": 0.0}, "settle_price = 0.0 must be in (0, 1)"),
    ({"settle_pulses": 0}, "settle_pulses = 0 must be in 1 ... 64"),
    ({"settle_pulses": 65}, "settle_pulses = 65 must be in 1 ... 64"),
    ({"settle": True, "continuous_actuator": True}, "settle = true has no meaning with "
                                                    "continuous_actuator = true"),
    ({"settle_pulse": 0.0}, "settle_pulse = 0.0 s must be in (0, 1]"),
    # A pulse longer than the period, and one that is not a whole part of an input period.
    ({"settle_pulse": 0.01, **CONVENTIONAL_5_SETTINGS},
     "settle_pulse = 0.01 s must cut T_y = 0.005 s into a whole multiple of T_y / T_u = 1 "
     "pulse slots that divides N = 4 (the outputs U[1..4])"),
    ({"settle_pulse": 0.0075}, "settle_pulse = 0.0075 s must cut T_y = 0.02 s into a whole"),
    ({"settle_pulse": 0.01}, "settle_pulse = 0.01 s must cut T_y = 0.02 s into a whole multiple "
                             "of T_y / T_u = 4 pulse slots"),
])
def test_bad_settling_parameters_are_named(params, words):
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")
                       .replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")):
        MultirateController(settings_from_parameters({"settle": True, **params}, 4))


def test_off_by_default_the_paper_s_method_is_unchanged():
    assert ControllerSettings().settle is False
    case = case_of("impulse", "proposed")
    a = run_inprocess(case.schedule, case.plant, case.controller)
    b = run_inprocess(case.schedule, case.plant, {**case.controller, "settle": False,
                                                  "settle_price": 0.5, "settle_wait": 1.0})
    assert np.array_equal(a["z"], b["z"]) and np.array_equal(a["U[1]"], b["U[1]"])


def test_switches_after_counts_the_changes_after_a_time():
    t = np.arange(0, 1.0001, 0.1)
    u = np.array([0, 1, 0, 0, 0, 0, 0, 2, 0, 0, np.nan])
    assert switches_after(t, u, 0.0) == 4
    assert switches_after(t, u, 0.65) == 2           # 0 -> 2 at 0.7, 2 -> 0 at 0.8
    assert switches_after(t, u, 0.85) == 0


# -- a valve whose gain is off the design's (the robustness grid's b_u x 0.7 ... 1.3) ------------

B_U = DEFAULT_COEFFICIENTS.b_u
J_BALL, T_BALL = 0.7574431282064682, 1.0      # the experiment's impulse [N s] and time [s]


def test_the_conventional_law_s_own_loop_is_unstable_on_a_valve_30_percent_stronger():
    # scripts/settling_gain.py's linear loop (docs/settling.md's first panel) against the
    # closed loop in process with the law's continuous input and its branch always taken
    # (dV_threshold huge: u = -F x~ every period), noise-free, 20 s: z's envelope over the
    # last 5 s against the one before decays as the dominant real eigenvalue says on the
    # design's valve, and grows on the stronger one.
    import dataclasses
    import importlib.util
    from pathlib import Path
    spec = importlib.util.spec_from_file_location(
        "settling_gain", Path(__file__).resolve().parents[1] / "scripts" / "settling_gain.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    case = case_of("experiment", "conventional")
    schedule = dataclasses.replace(case.schedule, stop_time=20.0)
    growth, radius = {}, {}
    for gain in (1.0, 1.3):
        run = run_inprocess(schedule, {**case.plant, "sensor_noise": False, "b_u": B_U * gain},
                            {**case.controller, "continuous_actuator": True,
                             "dV_threshold": 1e300})
        t, z = run["time"], np.abs(run["z"])
        growth[gain] = z[(t >= 15) & (t < 20)].max() / z[(t >= 10) & (t < 15)].max()
        radius[gain] = max(abs(np.linalg.eigvals(script.conventional_loop(gain))))
    assert radius[1.0] == pytest.approx(0.9838, abs=1e-4) and radius[1.3] > 1.02
    assert growth[1.0] == pytest.approx(radius[1.0] ** 250, rel=1e-6)   # 250 periods of 20 ms
    assert growth[1.3] > 100                                             # 1.023^250 = 314
    # Without the filter the loop stays stable on the stronger valve.
    assert max(abs(np.linalg.eigvals(script.conventional_loop(1.3, kalman=False)))) < 0.9


def test_an_outcome_off_by_more_than_the_gain_tolerance_stands_the_mode_down():
    # The plan moved the rest from 100 um by -126.5 um (4 G- pulses) on the design model;
    # both estimates have a 2 um standard error: the noise allows 2 * 2.828 = 5.66 um, the
    # gain tolerance 0.3 * 126.5 = 37.95 um, together 43.60 um.
    before, shift, sd = 100e-6, -126.5e-6, 2e-6
    allowed = Z_CONFIDENCE * np.hypot(sd, sd) + GAIN_TOLERANCE * abs(shift)
    assert allowed == pytest.approx(43.607e-6, abs=1e-9)
    for gain, surprised in ((1.0, False), (1.3, False), (0.7, False), (1.34, False),
                            (1.35, True), (0.65, True), (2.0, True), (-0.2, True)):
        after = before + gain * shift              # a 30 % stronger valve: 1.3 times the step
        assert outcome_surprises(before, sd, shift, after, sd) is surprised, gain
    # A pair's 1.5 um step: the noise decides (0.45 um of tolerance).
    assert not outcome_surprises(0.0, sd, 1.5e-6, 7.6e-6, sd)      # 6.1 um off: allowed 6.11
    assert outcome_surprises(0.0, sd, 1.5e-6, 7.7e-6, sd)
    # An estimate that was uncertain before allows more.
    assert not outcome_surprises(before, 20e-6, shift, before + 1.6 * shift, sd)


def test_the_shield_holds_a_decision_a_gain_error_within_the_tolerance_explains():
    D = design_for()
    h = Shield(D)
    law = np.zeros(8)
    law[0] = 1.0                                # the law acts when |x[0]| >= 1
    quiet = lambda x: abs(law @ x) < 1.0        # noqa: E731
    x = np.zeros(8)
    x[0] = 1.2
    assert not h.explains(quiet, x)             # inactive: nothing of the mode's to explain
    h.active = True
    h.offset = np.array([0.1, 0.0, 0.0, 0.0])
    h.per_gain = np.array([1.0, 0.0, 0.0, 0.0])
    assert np.allclose(h.deviation(0.3), [0.4, 0, 0, 0])
    # 1.2 - (0.1 + 0.3 * 1.0) = 0.8 at e = +0.3: quiet, so the mode's pulses explain it.
    assert h.explains(quiet, x)
    x[0] = 1.5                                  # 1.1 at best: a disturbance
    assert not h.explains(quiet, x)
    assert h.explains(quiet, x, tolerance=0.5)  # ... unless the tolerance were 0.5 (1.5-0.6)
    x[0] = -1.05                                # -1.05 + 0.3 - 0.1 = -0.85 at e = -0.3
    assert h.explains(quiet, x)
    h.reset()
    assert not h.active and not h.offset.any() and not h.per_gain.any()


def test_a_surprised_mode_stands_down_until_the_law_acts():
    D = design_for(wait=0.04, pulses=8)
    s = Settler(D)
    quiet, G = [0.0] * 4, (2.7e-4, -2.57e-4)
    x0 = np.zeros(8)
    x0[0] = 200e-6 / D.gain[0]                  # the air of a rest at 200 um
    ys = free_response(D, x0, 2)
    s.decide(quiet, ys[0], x0[4:], *G)
    assert s.decide(quiet, ys[1], x0[4:], *G) == [G[1]] * 4     # 4 G-: -120.4 um
    before, _, shift = s.check
    assert before == pytest.approx(200e-6) and shift == pytest.approx(4 * D.shift_minus)
    # The next window finds the table where a valve 60 % stronger would have put it.
    x1 = np.zeros(8)
    x1[0] = (200e-6 + 1.6 * shift) / D.gain[0]
    for y in free_response(D, x1, 2):
        assert s.decide(quiet, y, x1[4:], *G) is None
    assert s.down and s.check is None
    for y in free_response(D, x1, 3):            # -- and stays down, whatever the offset
        assert s.decide(quiet, y, x1[4:], *G) is None
    # The law acting (a new disturbance) lifts it; the next windows plan again.
    assert s.decide([G[0], 0, 0, 0], ys[1], x1[4:], *G) is None and not s.down
    s.decide(quiet, ys[0], x0[4:], *G)
    assert s.decide(quiet, ys[1], x0[4:], *G) == [G[1]] * 4
    # Where the valve does what the model says, the check passes and the mode goes on.
    x2 = np.zeros(8)
    x2[0] = (200e-6 + shift) / D.gain[0]
    y2 = free_response(D, x2, 2)
    assert s.decide(quiet, y2[0], x2[4:], *G) is None
    assert s.decide(quiet, y2[1], x2[4:], *G) == [G[1]] * 3 + [0.0]   # 79.6 um: 3 more
    assert not s.down


def test_a_mode_that_stands_down_hands_the_law_the_whole_state(monkeypatch):
    # A valve 60 % stronger than the model, beyond the mode's tolerance: the first plan's
    # outcome stands the mode down, and from then on the law regulates the whole state,
    # unheld (no feedforward, no banked rest, the hold's model reset), until it acts.
    log = []
    decide = MultirateController.decide

    def recording(self, y):
        out = decide(self, y)
        log.append((self.settler.down, self.shield.active, self.feedforward.any(),
                    self.banked))
        return out

    monkeypatch.setattr(MultirateController, "decide", recording)
    case = case_of("experiment", "proposed")
    J, t = drawn(1)
    run_inprocess(case.schedule, {**case.plant, "seed": 1, "b_u": B_U * 1.6, "impulse": J,
                                  "impulse_time": t}, {**case.controller, "settle": True})
    down = [k for k, entry in enumerate(log) if entry[0]]
    assert down, "the outcome of a plan on a valve 60 % off stands the mode down"
    assert any(entry[1] for entry in log[:down[0]])          # the hold was on before
    assert all(not active and not ff and banked == 0.0 for _, active, ff, banked in
               (log[k] for k in down))


def scripted_run(key, gain, plan, kalman=True, periods=30, start=10):
    """Noise-free run at rest, the mode's pulses scripted from decision ``start``, the law's
    decisions recorded but not applied: per decision the law's state minus the rest the
    plans reached, and the shield's deviation at -0.3, 0, +0.3."""
    import dataclasses
    from controller_fmu.laws import Decision
    case = case_of("experiment", key)
    plan, log = list(plan), []

    def scripted(self, U_law, y, delay, G_plus, G_minus):
        self.acting = len(log) >= start and bool(plan)
        if not self.acting:
            return None
        out, plan[:] = plan[:self.design.slots], plan[self.design.slots:]
        return ([G_plus if p > 0 else G_minus if p < 0 else 0.0 for p in out]
                + [0.0] * (self.design.slots - len(out)))

    law = MultirateController._law

    def recording(self, x):
        d = law(self, x)
        log.append((x - self.banked * self.settling_design.equilibrium,
                    [self.shield.deviation(e) for e in (-0.3, 0.0, 0.3)]))
        return Decision(U=np.zeros(self.n), U_opt=d.U_opt, J=d.J, V=d.V, dV=d.dV, branch=False)

    mp = pytest.MonkeyPatch()
    mp.setattr(Settler, "decide", scripted)
    mp.setattr(MultirateController, "_law", recording)
    try:
        schedule = dataclasses.replace(case.schedule, stop_time=(start + periods) * 0.02)
        run_inprocess(schedule, {**case.plant, "sensor_noise": False, "impulse": 0.0,
                                 "b_u": B_U * gain},
                      {**case.controller, "settle": True, "kalman": kalman})
    finally:
        mp.undo()
    return log


@pytest.mark.parametrize("key, kalman", [("conventional", True), ("proposed", True),
                                         ("conventional", False)])
def test_the_shield_is_what_the_law_sees_of_the_pulses_on_a_valve_off_the_model(key, kalman):
    # The law's state on the plant simulator (the real plant, its 20 ms transport delay, the
    # controller's own filter) with its valve 0.7, 1.0 and 1.3 times the design's, against
    # the shield's linear prediction from the design model alone. The plant rests at zero
    # and the law is not applied: what the law sees is the pulses' doing alone.
    plan = [1, 1, 1, 1] + pulse_sequence(3, 3) + [-1, 0, 0, 1]
    seen, predicted = {}, {}
    for i, gain in enumerate((0.7, 1.0, 1.3)):
        log = scripted_run(key, gain, plan, kalman)
        assert np.abs(np.array([x[4:] for x, _ in log])).max() == 0.0   # the delay line: exact
        seen[gain] = np.array([x[:4] for x, _ in log])
        predicted[gain] = np.array([dev[i] for _, dev in log])
    scale = np.abs(seen[1.3]).max(axis=0)        # [m, m/s, Pa, Pa]
    assert scale[0] > 1e-6                        # the law does see something (z, > 1 um)
    for gain in seen:
        assert np.all(np.abs(seen[gain] - predicted[gain]) <= 1e-9 * scale), (key, gain)
    # At the design's gain, a law whose model resolves the pulses (5 ms) sees nothing of
    # them; the conventional law's 20 ms model sees a 5 ms pulse as its mean flow.
    nominal = np.abs(seen[1.0]).max(axis=0)[0]
    if key == "proposed":
        assert nominal < 1e-9 * scale[0]
    else:
        assert nominal > 0.05 * scale[0]


def drawn(seed):
    """The study's impulse of a seed (J within +-20 %, its time within one period)."""
    from cosim.paper.disturbance import UNIFORM
    return UNIFORM.draw(seed, J_BALL, T_BALL, 0.02)


@pytest.mark.native
@pytest.mark.parametrize("gain", [1.3, 0.7])
def test_a_valve_30_percent_off_is_never_worse_with_the_mode(native_fmus, gain):
    # The robustness grid's cells 15 and 9 of the b_u axis: the experiment with the drawn
    # impulse, each seed without and with the mode (the same noise and impulse). Seeds 2, 3,
    # 4, 10 and 20 were 2.9 ... 4.4 mm worse with the mode at x 1.3 before the shield: the
    # law answered the mode's pulses and its loop, unstable there, ran away.
    pair = FmuPair(native_fmus[PLANT], native_fmus[CONTROLLER])
    worse, gains = [], []
    try:
        for key in ("conventional", "proposed"):
            case = case_of("experiment", key)
            for seed in (1, 2, 3, 4, 10, 16, 20):
                J, t = drawn(seed)
                plant = {**case.plant, "seed": seed, "b_u": B_U * gain, "impulse": J,
                         "impulse_time": t}
                got = [run_cosim(case.schedule, pair.plant, pair.controller, plant,
                                 {**case.controller, "settle": settle})
                       for settle in (False, True)]
                off, on = (rmse(r["time"], r["z"]) for r in got)
                gains.append((key, seed, off, on))
                if on > off + 20e-6:
                    worse.append((key, seed, off, on))
    finally:
        pair.close()
    assert not worse, worse
    # Not a vacuous pass: the mode does its job on most of these runs.
    assert sum(on < off - 5e-6 for *_, off, on in gains) >= 10
    if gain == 1.3:
        off, on = next((off, on) for key, seed, off, on in gains
                       if (key, seed) == ("conventional", 2))
        assert off > 0.7e-3 and on < 0.25e-3     # 0.72 mm without, 5.07 mm before the shield


# -- the FMUs ------------------------------------------------------------------------------------

@pytest.mark.native
@pytest.mark.parametrize("scenario, key", [("experiment", "proposed"),
                                           ("experiment", "conventional"),
                                           ("impulse", "exact"),
                                           ("single-rate", "conventional_5ms_discrete")])
def test_both_builds_give_the_core_s_closed_loop(fmus, native_fmus, scenario, key):
    case = case_of(scenario, key)
    plant = {**case.plant, "seed": 3}
    ctl = {**case.controller, "settle": True}
    core = run_inprocess(case.schedule, plant, ctl)
    assert switches_after(core["time"], core["u"], 1.2) > 0
    for fmu_set in (fmus, native_fmus):
        pair = FmuPair(fmu_set[PLANT], fmu_set[CONTROLLER])
        try:
            got = run_cosim(case.schedule, pair.plant, pair.controller, plant, ctl)
        finally:
            pair.close()
        for name in ("z", "u", "U[1]", "U[4]"):
            scale = np.nanmax(np.abs(core[name]))
            assert np.nanmax(np.abs(got[name] - core[name])) <= 1e-9 * scale, name


@pytest.mark.native
def test_both_builds_hold_the_law_as_the_core_does_on_a_stronger_valve(fmus, native_fmus,
                                                                         monkeypatch):
    # The conventional law on a valve 30 % stronger than its model (seed 2's drawn impulse):
    # the shield holds the law's answers to the mode's pulses; both builds as the core.
    held = []
    explains = Shield.explains

    def counting(self, quiet, x, tolerance=GAIN_TOLERANCE):
        held.append(explains(self, quiet, x, tolerance))
        return held[-1]

    case = case_of("experiment", "conventional")
    J, t = drawn(2)
    plant = {**case.plant, "seed": 2, "b_u": B_U * 1.3, "impulse": J, "impulse_time": t}
    ctl = {**case.controller, "settle": True}
    monkeypatch.setattr(Shield, "explains", counting)
    core = run_inprocess(case.schedule, plant, ctl)
    monkeypatch.undo()
    assert sum(held) >= 10 and not all(held)     # holds, and answers no error explains
    for fmu_set in (fmus, native_fmus):
        pair = FmuPair(fmu_set[PLANT], fmu_set[CONTROLLER])
        try:
            got = run_cosim(case.schedule, pair.plant, pair.controller, plant, ctl)
        finally:
            pair.close()
        for name in ("z", "u", "U[1]", "U[4]", "z_hat"):
            scale = np.nanmax(np.abs(core[name]))
            assert np.nanmax(np.abs(got[name] - core[name])) <= 1e-9 * scale, name


@pytest.mark.native
@pytest.mark.parametrize("build", ["python", "native"])
def test_the_fmus_refuse_the_mode_with_a_continuous_actuator(fmus, native_fmus, build):
    from cosim.host.fmi import ExtractedFmu, FmuCallError, FmuInstance
    path = (fmus if build == "python" else native_fmus)[CONTROLLER]
    with ExtractedFmu(path) as f:
        inst = FmuInstance(f, "c")
        try:
            with pytest.raises(FmuCallError, match="settle = true has no meaning with "
                                                   "continuous_actuator = true"):
                inst.instantiate(parameters={"settle": True, "continuous_actuator": True})
        finally:
            inst.free()
        inst = FmuInstance(f, "c")
        try:
            with pytest.raises(FmuCallError, match=r"settle_price = 1.0 must be in \(0, 1\)"):
                inst.instantiate(parameters={"settle_price": 1.0})
        finally:
            inst.free()


@pytest.mark.native
@pytest.mark.parametrize("build", ["python", "native"])
def test_a_state_saved_mid_window_replays_the_mode_exactly(fmus, native_fmus, build):
    from test_fmu_state import CONTROLLER_PARAMS, Loop
    loop = Loop(fmus if build == "python" else native_fmus,
                controller_params={**CONTROLLER_PARAMS, "settle": True})
    try:
        loop.run(312)                                  # 1.56 s: six quiet decisions into a window
        saved = (loop.plant.get_state(), loop.controller.get_state(), loop.k, loop.U)
        first = loop.run(300)
        assert np.abs(np.diff(first[:, -15 + 4])).max() > 0   # u switches in what follows
        loop.plant.set_state(saved[0])
        loop.controller.set_state(saved[1])
        loop.k, loop.U = saved[2], saved[3]
        np.testing.assert_array_equal(loop.run(300), first)
        if build == "python":
            # A window whose normal equations are not positive definite is refused by name.
            import json
            from cosim.host.fmi import FmuCallError
            state = json.loads(loop.controller.serialize_state(saved[1]))
            window = state["core"]["settler"]["window"]
            assert window["count"] > 0
            window["info"] = [-1.0] + window["info"][1:]
            with pytest.raises(FmuCallError) as err:
                loop.controller.set_state(
                    loop.controller.deserialize_state(json.dumps(state).encode()))
            assert "core.settler.info is not positive definite" in err.value.log[-1]
    finally:
        loop.close()


@pytest.mark.native
@pytest.mark.parametrize("build", ["python", "native"])
def test_a_state_saved_while_the_shield_holds_replays_exactly(fmus, native_fmus, build):
    # The conventional law on a valve 30 % stronger (seed 2's drawn impulse): saved at 1.56 s,
    # inside the mode's first plan, whose outcome check is pending; the law's answers to it
    # are held from 1.6 s on (the shield's state, the banked shift, the check: all restored).
    from test_fmu_state import PLANT_PARAMS, Loop
    case = case_of("experiment", "conventional")
    J, t = drawn(2)
    plant = {**PLANT_PARAMS, **case.plant, "seed": 2, "b_u": B_U * 1.3, "impulse": J,
             "impulse_time": t}
    loop = Loop(fmus if build == "python" else native_fmus, plant_params=plant,
                controller_params={**case.controller, "settle": True})
    try:
        loop.run(312)
        saved = (loop.plant.get_state(), loop.controller.get_state(), loop.k, loop.U)
        first = loop.run(300)
        loop.plant.set_state(saved[0])
        loop.controller.set_state(saved[1])
        loop.k, loop.U = saved[2], saved[3]
        np.testing.assert_array_equal(loop.run(300), first)
        if build == "python":
            import json
            from cosim.host.fmi import FmuCallError
            state = json.loads(loop.controller.serialize_state(saved[1]))
            core = state["core"]
            assert core["shield"]["active"] and core["settler"]["check"] is not None
            for path, value, words in (
                    (("shield", "offset"), [0.0, 1.0, float("nan"), 0.0],
                     "core.shield.offset"),
                    (("shield", "line"), [0.0, 0.0, 0.0, 1.0], "core.shield.line holds a flow"),
                    (("settler", "check"), [0.0, -1e-6, 0.0], "negative standard error"),
                    (("banked",), None, "core.banked")):
                bad = json.loads(json.dumps(state))
                where = bad["core"]
                for key in path[:-1]:
                    where = where[key]
                where[path[-1]] = value
                with pytest.raises(FmuCallError) as err:
                    loop.controller.set_state(
                        loop.controller.deserialize_state(json.dumps(bad).encode()))
                assert words in err.value.log[-1], (path, err.value.log[-1])
    finally:
        loop.close()
