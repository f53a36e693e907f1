"""Kalman filter in the closed loop (the paper's Fig. 16) and its handling of bad measurements."""

import numpy as np
import pytest

from controller_fmu.controller import ControllerSettings, MultirateController
from cosim.inprocess import run_inprocess
from cosim.schedule import Schedule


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
