"""The settling mode (beyond the paper): its rest prediction against a simulation, its
planner against a brute force, its refusals, and the closed loop it gives in both builds."""

import itertools

import numpy as np
import pytest

from controller_fmu.controller import ControllerSettings, MultirateController
from controller_fmu.parameters import settings_from_parameters
from controller_fmu.settling import (Z_CONFIDENCE, Settler, plan_cost, plan_pulses,
                                     pulse_sequence, rest_gain, settling_design)
from cosim.host.fmus import FmuPair, run_cosim
from cosim.host.inprocess import run_inprocess
from cosim.paper.metrics import rmse, switches_after
from cosim.paper.scenarios import SCENARIOS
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


def test_one_pulse_moves_the_rest_by_its_air_as_the_design_says():
    D = settling_design(DEFAULT_COEFFICIENTS, 0.005, 0.02, 4, 2.7e-4, -2.57e-4, 0.2, 0.1, 4, 4)
    # A G+ pulse of 5 ms entering the delay line: the rest moves by shift_plus.
    x = np.zeros(8)
    x[-1] = 2.7e-4
    assert D.gain @ x == pytest.approx(D.shift_plus, rel=1e-12)
    assert 30e-6 < D.shift_plus < 33e-6 and -31e-6 < D.shift_minus < -29e-6
    # The conventional law at 20 ms still fires 5 ms pulses (T_y / slots).
    C = settling_design(DEFAULT_COEFFICIENTS, 0.02, 0.02, 1, 2.7e-4, -2.57e-4, 0.2, 0.1, 4, 4)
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


def test_a_single_pulse_is_fired_from_half_a_step_plus_half_the_price():
    plus, minus, price = 31.6e-6, -30.1e-6, 0.1
    p = price * 30.1e-6 ** 2
    edge = (1 + price) / 2 * 30.1e-6          # for G-: (r - 30.1)^2 + p < r^2
    assert plan_pulses(edge * 1.001, 0.0, plus, minus, p, 1) == (0, 1)
    assert plan_pulses(edge * 0.999, 0.0, plus, minus, p, 1) == (0, 0)
    # The same offset with an uncertain estimate: the plan must pay for z sigma too.
    assert plan_pulses(edge * 1.001, 1e-6, plus, minus, p, 1) == (0, 0)
    assert Z_CONFIDENCE == 2.0


def test_a_plan_goes_out_alternating_and_the_law_takes_over():
    assert pulse_sequence(3, 1) == [1, -1, 1, 1]
    D = settling_design(DEFAULT_COEFFICIENTS, 0.005, 0.02, 4, 2.7e-4, -2.57e-4, 0.04, 0.1, 8, 4)
    s = Settler(D)
    law_quiet = [0.0] * 4
    assert s.decide(law_quiet, 200e-6, 2.7e-4, -2.57e-4) is None     # waiting (quiet 1 < 2)
    out = s.decide(law_quiet, 200e-6, 2.7e-4, -2.57e-4)   # sigma 0: plan at once
    # 200 um: seven G- pulses (-211 um) are the best of up to 8: four now, three pending.
    assert plan_pulses(200e-6, 0.0, D.shift_plus, D.shift_minus, D.price, 8) == (0, 7)
    assert out == [-2.57e-4] * 4 and s.acting and s.pending == [-1, -1, -1]
    # The law acts: the rest of the plan is dropped.
    assert s.decide([2.7e-4, 0, 0, 0], 0.0, 2.7e-4, -2.57e-4) is None
    assert s.pending == [] and not s.acting


@pytest.mark.parametrize("key", ["proposed", "conventional", "exact"])
def test_noise_free_the_table_settles_within_the_lattice_and_the_valve_goes_quiet(key):
    case = case_of("impulse", key)
    without = run_inprocess(case.schedule, case.plant, case.controller)
    params = {**case.controller, "settle": True, "settle_pulses": 1}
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
    ({"settle_pulses": 0}, "settle_pulses = 0 must be in 1 ... 32"),
    ({"settle_pulses": 33}, "settle_pulses = 33 must be in 1 ... 32"),
    ({"settle": True, "continuous_actuator": True}, "settle = true has no meaning with "
                                                    "continuous_actuator = true"),
])
def test_bad_settling_parameters_are_named(params, words):
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")
                       .replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")):
        MultirateController(settings_from_parameters({"settle": True, **params}))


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


# -- the FMUs ------------------------------------------------------------------------------------

@pytest.mark.native
@pytest.mark.parametrize("scenario, key", [("experiment", "proposed"),
                                           ("experiment", "conventional"),
                                           ("impulse", "exact")])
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
