"""Kalman filter in the closed loop (the paper's Fig. 16), its handling of bad measurements, and its
timing (which delayed commands it predicts with) against a hand-stepped filter, core and FMU."""

import numpy as np
import pytest

from controller_fmu.controller import ControllerSettings, MultirateController
from cosim.host.fmi import ExtractedFmu, FmuInstance
from cosim.host.inprocess import run_inprocess
from cosim.host.schedule import Schedule


@pytest.fixture(scope="module")
def noisy_run():
    return run_inprocess(Schedule(stop_time=5.0), {"sensor_noise": True, "seed": 1},
                         {"method": 2, "kalman": True})


def errors(run, name):
    at_measurements = np.arange(len(run["time"])) % 4 == 0      # the controller's instants
    truth = run[name][at_measurements]
    return (run[f"{name}_hat"][at_measurements] - truth,
            run[f"{name}_meas"][at_measurements] - truth)


@pytest.mark.parametrize("name", ["p_a", "p_b"])
def test_filter_removes_most_of_the_pressure_noise(noisy_run, name):
    est, meas = errors(noisy_run, name)
    assert np.var(est) / np.var(meas) < 0.2


def test_filter_is_accurate_at_rest_and_lags_after_the_impulse(noisy_run):
    t = noisy_run["time"][np.arange(len(noisy_run["time"])) % 4 == 0]
    est, meas = errors(noisy_run, "dz")
    rest = (t > 0.1) & (t < 1.0)
    assert np.sqrt(np.mean(est[rest] ** 2)) < 0.2 * np.sqrt(np.mean(meas[rest] ** 2))
    # The impulse is not in the filter's model: a short lag, gone within half a second.
    assert np.abs(est[(t >= 1.0) & (t < 1.5)]).max() > np.abs(est[rest]).max()
    assert np.sqrt(np.mean(est[t > 1.5] ** 2)) < 0.2 * np.sqrt(np.mean(meas[t > 1.5] ** 2))


def test_nan_measurement_closes_the_valves_and_only_predicts():
    c = MultirateController(ControllerSettings(kalman=True))
    good = np.array([1e-4, 0.0, 50.0, 20.0])
    for _ in range(5):
        c.decide(good)
    acting = list(c.commands)[:c.n]
    expected = c.filter.predict(acting)          # what a pure prediction gives
    d = c.decide(np.array([np.nan, 0.0, 50.0, 20.0]))
    assert not c.measurement_ok and not d.branch
    assert np.all(d.U == 0)
    assert np.array_equal(c.estimate, expected)
    assert np.all(np.isfinite(c.estimate))
    d = c.decide(good)                           # and it carries on
    assert c.measurement_ok and np.all(np.isfinite(c.estimate))


def test_without_kalman_the_measurement_is_the_state():
    c = MultirateController(ControllerSettings())
    y = np.array([1e-4, 2e-3, 50.0, 20.0])
    c.decide(y)
    assert np.array_equal(c.estimate, y)
    c.decide(np.array([np.inf, 0, 0, 0]))
    assert np.array_equal(c.estimate, y)          # a bad sample never becomes the state


# --- the filter's timing: a hand-stepped filter on a known input sequence -------------------

TIMING_CASES = {
    "n=4, d=4": dict(method=2, T_y=0.02, T_u=0.005),
    "n=2, d=4": dict(method=3, T_y=0.01, T_u=0.005),
    "n=4, d=5 (extra delay)": dict(method=2, T_y=0.02, T_u=0.005, extra_delay=0.005),
    "conventional n=1, d=1": dict(method=1, T_y=0.02, T_u=0.02),
}


def measurement_sequence(count, seed=21):
    """Measurements large enough to make the controller act, with some NaN samples."""
    rng = np.random.default_rng(seed)
    ys = rng.normal(0, [4e-4, 2e-2, 400, 150], (count, 4))
    ys[[7, 13]] = [np.nan, 0.0, 0.0, 0.0]                  # predict-only periods
    return ys


def hand_filter(A, B, K, n, d, commands, ys, x0=np.zeros(4)):
    """The filter of Eq. 22 written out: between measurements i-1 and i the model takes the n
    T_u steps k = n(i-1) .. ni-1, in each of which the command u[k - d] acts (0 before the
    start); then one correction with y_i (none for a non-finite y_i)."""
    u = lambda k: commands[k - d] if k - d >= 0 else 0.0
    x, out = np.array(x0, dtype=float), []
    for i, y in enumerate(ys):
        for k in range(n * (i - 1), n * i):
            x = A @ x + B[:, 0] * u(k)
        if np.all(np.isfinite(y)):
            x = x + K @ (y - x)
        out.append(x.copy())
    return np.array(out)


def assert_close_per_state(actual, expected):
    scale = np.abs(expected).max(axis=0)
    assert np.all(np.abs(actual - expected) <= 1e-12 * scale), np.abs(actual - expected) / scale


@pytest.mark.parametrize("case", TIMING_CASES)
def test_filter_predicts_with_the_delayed_commands_core(case):
    c = MultirateController(ControllerSettings(kalman=True, **TIMING_CASES[case]))
    ys = measurement_sequence(40)
    commands, estimates = [], []
    for y in ys:
        d = c.decide(y)
        commands += list(d.U)                       # the known input sequence, on the T_u grid
        estimates.append(c.estimate.copy())
    assert np.count_nonzero(commands) > 10          # the prediction really sees inputs
    D = c.design
    expected = hand_filter(D.A, D.B, c.kalman_gain, c.n, D.d, commands, ys)
    assert_close_per_state(np.array(estimates), expected)


@pytest.mark.parametrize("case", ["n=4, d=4", "n=2, d=4", "conventional n=1, d=1"])
def test_filter_predicts_with_the_delayed_commands_fmu(controller_fmu_path, case):
    params = {"kalman": True, **TIMING_CASES[case]}
    c = MultirateController(ControllerSettings(**params))     # for the model and the gain only
    n, T_y = c.n, params["T_y"]
    ys = measurement_sequence(40, seed=22)
    fmu = ExtractedFmu(controller_fmu_path)
    inst = FmuInstance(fmu, "kf")
    try:
        inst.instantiate(parameters=params)
        commands, estimates = [], []
        for k, y in enumerate(ys):
            inst.set(dict(zip(("z_meas", "dz_meas", "p_a_meas", "p_b_meas"), y)))
            inst.do_step(k * T_y, T_y)
            U = inst.get([f"U[{j}]" for j in range(1, 5)])
            commands += U[::4 // n]                        # U[1..4] repeat each command 4/n times
            estimates.append(inst.get(["z_hat", "dz_hat", "p_a_hat", "p_b_hat"]))
    finally:
        inst.free()
        fmu.cleanup()
    assert np.count_nonzero(commands) > 10
    D = c.design
    expected = hand_filter(D.A, D.B, c.kalman_gain, n, D.d, commands, ys)
    assert_close_per_state(np.array(estimates), expected)
