"""The controller's extra-delay parameter under a master that delays its output by T_y."""

import numpy as np
import pytest

from cosim.host.inprocess import run_inprocess
from cosim.host.schedule import Schedule


def rmse(run, start=1.0, stop=5.0):
    m = (run["time"] >= start) & (run["time"] <= stop)
    return float(np.sqrt(np.mean(run["z"][m] ** 2)))


def settle_time(run, impulse_time=1.0, band=1e-4):
    t, z = run["time"], run["z"]
    outside = np.nonzero((np.abs(z) >= band) & (t >= impulse_time))[0]
    return t[outside[-1] + 1] - impulse_time if outside[-1] + 1 < len(t) else np.inf


@pytest.fixture(scope="module")
def runs():
    delayed = Schedule(master_delay=0.020)            # like a Jacobi master: one T_y later
    return {
        "undelayed": run_inprocess(Schedule(), {}, {"method": 2}),
        "told": run_inprocess(delayed, {}, {"method": 2, "extra_delay": 0.020}),
        "not told": run_inprocess(delayed, {}, {"method": 2}),
    }


def test_the_master_delay_really_delays_the_plant_input(runs):
    r = runs["told"]
    k = np.arange(len(r["time"]) - 1)
    command = np.choose(k % 4, [r[f"U[{j}]"][:-1] for j in range(1, 5)])  # U[j] in sub-step j
    assert np.any(command)
    assert np.array_equal(r["u"][4:-1], command[:-4])   # four 5 ms ticks = 20 ms later
    assert np.all(r["u"][:4] == 0)


def test_told_controller_keeps_the_undelayed_response(runs):
    base, told = runs["undelayed"], runs["told"]
    assert rmse(told) == pytest.approx(rmse(base), rel=0.05)
    assert abs(settle_time(told) - settle_time(base)) < 0.05


def test_controller_not_told_does_measurably_worse(runs):
    told, blind = runs["told"], runs["not told"]
    assert rmse(blind) > 1.1 * rmse(told)
    assert rmse(blind, 2.0, 4.0) > 3 * rmse(told, 2.0, 4.0)
    assert settle_time(blind) > 2 * settle_time(told)
