"""The closed loop (cosim.host.loop.run_loop) driven with fake plant and controller objects.

The fakes record every call; the expectations are computed here by hand from
the loop's contract (the docstring of cosim.host.loop): the controller is
stepped at every ``t_i = start + i T_y`` with the plant's measurements at
``t_i``, the plant every ``T_plant``, the part of ``[t_i, t_i + T_y)`` that a
plant step starts in picks its ``U[j]``, a master delay holds each command back
by whole plant steps. Times are multiples of powers of two, so every
comparison is exact.
"""

from fractions import Fraction

import numpy as np
import pytest

from cosim.host import fmus as fmu_master
from cosim.host import inprocess
from cosim.host.engines import FmuEngine, InProcessEngine
from cosim.host.fmi import ExtractedFmu
from cosim.host.interface import CONTROLLER_DIAGNOSTICS, MEASUREMENTS, PLANT_OUTPUTS
from cosim.host.loop import run_loop
from cosim.host.schedule import Schedule
from helpers import CONTROLLER, PLANT

# Where the fake plant puts what it knows: the measured outputs carry the plant's
# step count, its time, its state and the last input, so a controller's input
# says exactly when it was read.
_OUT = {name: i for i, name in enumerate(PLANT_OUTPUTS)}


class FakePlant:
    """x[k+1] = x[k] / 2 + u[k] + 1; its outputs say when they were produced."""

    def __init__(self, log, schedule):
        self.log, self.schedule = log, schedule
        self.x, self.k, self.u = 3.0, 0, None

    def set_input(self, u):
        self.log.append(("plant.set_input", u))
        self.u = u

    def step(self, t):
        self.log.append(("plant.step", t))
        assert t == self.schedule.time(self.k), "stepped out of turn"
        self.x = self.x / 2 + self.u + 1
        self.k += 1

    def outputs(self):
        self.log.append(("plant.outputs",))
        return self.values(self.x, self.k, self.u)

    def values(self, x, k, u):
        t = self.schedule.time(k)
        out = [0.0] * len(PLANT_OUTPUTS)
        out[_OUT["z"]], out[_OUT["dz"]] = x, float(k)
        out[_OUT["p_a"]], out[_OUT["p_b"]] = t, -x
        out[_OUT["z_meas"]], out[_OUT["dz_meas"]] = x, float(k)
        out[_OUT["p_a_meas"]], out[_OUT["p_b_meas"]] = t, 7.0
        out[_OUT["u_act"]] = np.nan if u is None else u
        return out


class FakeController:
    """Decision i: U[j] = 100 (i + 1) + j + z_meas / 8 (j = 0 .. n-1)."""

    def __init__(self, log, n_outputs):
        self.log, self.n_outputs = log, n_outputs
        self.i, self.y = 0, None

    def set_measurements(self, y):
        self.log.append(("controller.set_measurements", list(y)))
        self.y = list(y)

    def step(self, t):
        self.log.append(("controller.step", t))
        self.U = [100.0 * (self.i + 1) + j + self.y[0] / 8 for j in range(self.n_outputs)]
        self.diag = [1000.0 * (self.i + 1) + m for m in range(len(CONTROLLER_DIAGNOSTICS))]
        self.i += 1

    def commands(self):
        self.log.append(("controller.commands",))
        return list(self.U)

    def diagnostics(self):
        self.log.append(("controller.diagnostics",))
        return list(self.diag)


def expected_run(schedule, n_outputs, open_loop_u=None):
    """The run by hand: per tick the command, the plant's outputs before it, U and diagnostics.

    Which ``U[j]`` a tick uses: the part ``[j, j + 1) T_y / n`` of the period that
    the tick's start falls into, computed in exact fractions of ``T_y``.
    """
    T_p, T_y = Fraction(schedule.T_plant), Fraction(schedule.T_y)
    per_period = int(T_y / T_p)
    n_ticks = int((Fraction(schedule.stop_time) - Fraction(schedule.start_time)) / T_p)
    delay = int(Fraction(schedule.master_delay) / T_p)
    plant = FakePlant([], schedule)
    x, u_last = 3.0, None
    commands, applied, ys, Us, diags, measured = [], [], [], [], [], []
    U, diag = [0.0] * n_outputs, [0.0] * len(CONTROLLER_DIAGNOSTICS)
    for k in range(n_ticks):
        y = plant.values(x, k, u_last)
        phase = k % per_period
        if open_loop_u is None:
            if phase == 0:
                i = k // per_period
                meas = [y[_OUT[name]] for name in MEASUREMENTS]
                measured.append((schedule.time(k), meas))
                U = [100.0 * (i + 1) + j + meas[0] / 8 for j in range(n_outputs)]
                diag = [1000.0 * (i + 1) + m for m in range(len(CONTROLLER_DIAGNOSTICS))]
            part = int(phase * T_p / (T_y / n_outputs))          # floor
            commands.append(U[part])
        else:
            commands.append(open_loop_u(schedule.time(k)))
        u = commands[k - delay] if k >= delay else 0.0
        applied.append(u)
        ys.append(y)
        Us.append(U)
        diags.append(diag)
        x, u_last = x / 2 + u + 1, u
    ys.append(plant.values(x, n_ticks, u_last))
    Us.append(U)
    diags.append(diag)
    return dict(applied=applied, ys=ys, Us=Us, diags=diags, measured=measured, n_ticks=n_ticks)


SCHEDULES = {
    # (T_plant, T_y, stop, start, master_delay), n_outputs
    "n = ratio": ((0.25, 1.0, 3.0, 0.0, 0.0), 4),
    "n > ratio": ((0.25, 1.0, 3.0, 0.0, 0.0), 6),
    "n < ratio": ((0.25, 1.0, 3.0, 0.0, 0.0), 2),
    "n = 3, ratio 4": ((0.25, 1.0, 2.0, 0.0, 0.0), 3),
    "n = 4, ratio 8": ((0.125, 1.0, 2.0, 0.0, 0.0), 4),
    "single rate": ((0.5, 0.5, 2.0, 0.0, 0.0), 1),
    "a later start": ((0.25, 0.5, 4.0, 1.5, 0.0), 2),
    "delay of 1 tick": ((0.25, 1.0, 3.0, 0.0, 0.25), 4),
    "delay of 3 ticks": ((0.25, 1.0, 3.0, 0.0, 0.75), 4),
    "delay over a period": ((0.25, 0.5, 3.0, 0.0, 1.25), 2),
}


@pytest.mark.parametrize("label", SCHEDULES)
def test_the_closed_loop_steps_and_feeds_as_computed_by_hand(label):
    args, n = SCHEDULES[label]
    schedule = Schedule(*args)
    log, checks = [], []
    data = run_loop(schedule, FakePlant(log, schedule), FakeController(log, n),
                    check=lambda: checks.append(len(log)))
    want = expected_run(schedule, n)
    n_ticks = want["n_ticks"]
    per_period = round(schedule.T_y / schedule.T_plant)

    # The plant: one set_input and one step per tick, at t_k, in order.
    plant_steps = [c[1] for c in log if c[0] == "plant.step"]
    assert plant_steps == [schedule.start_time + k * schedule.T_plant for k in range(n_ticks)]
    assert [c[1] for c in log if c[0] == "plant.set_input"] == want["applied"]
    # The controller: once per T_y, at t_i, with the plant's measurements at t_i.
    steps = [c[1] for c in log if c[0] == "controller.step"]
    assert steps == [t for t, _ in want["measured"]]
    assert len(steps) == n_ticks // per_period
    assert [c[1] for c in log if c[0] == "controller.set_measurements"] == \
        [m for _, m in want["measured"]]
    for t, meas in want["measured"]:                  # read after the plant reached t_i
        assert meas[MEASUREMENTS.index("p_a_meas")] == t
    # Controller first: per period, measurements, step, commands, then the plant's steps.
    order = [c[0] for c in log if c[0] != "plant.outputs"]
    period = (["controller.set_measurements", "controller.step", "controller.commands",
               "controller.diagnostics"] + ["plant.set_input", "plant.step"] * per_period)
    assert order == period * (n_ticks // per_period)
    # check() once per measurement instant, before that instant's controller calls.
    assert len(checks) == n_ticks // per_period
    starts = [i for i, c in enumerate(log) if c[0] == "controller.set_measurements"]
    assert all(before <= start for before, start in zip(checks, starts))

    # What it returns: one row per communication point.
    names = (("time", "u") + PLANT_OUTPUTS + tuple(f"U[{j}]" for j in range(1, n + 1))
             + CONTROLLER_DIAGNOSTICS)
    assert tuple(data) == names
    assert {len(v) for v in data.values()} == {n_ticks + 1}
    assert data["time"].tolist() == [schedule.start_time + k * schedule.T_plant
                                     for k in range(n_ticks + 1)]
    assert data["u"][:-1].tolist() == want["applied"] and np.isnan(data["u"][-1])
    for i, name in enumerate(PLANT_OUTPUTS):
        assert np.array_equal(data[name], [y[i] for y in want["ys"]], equal_nan=True), name
    for j in range(n):
        assert data[f"U[{j + 1}]"].tolist() == [U[j] for U in want["Us"]], j
    for m, name in enumerate(CONTROLLER_DIAGNOSTICS):
        assert data[name].tolist() == [d[m] for d in want["diags"]], name


def test_a_small_loop_call_by_call():
    # T_plant 1, T_y 2, two outputs, 4 s: written out in full.
    schedule = Schedule(T_plant=1.0, T_y=2.0, stop_time=4.0)
    log = []
    data = run_loop(schedule, FakePlant(log, schedule), FakeController(log, 2))
    x0 = 3.0
    U0 = [100 + x0 / 8, 101 + x0 / 8]              # decision 0 from z_meas = x(0)
    x1 = x0 / 2 + U0[0] + 1
    x2 = x1 / 2 + U0[1] + 1
    U1 = [200 + x2 / 8, 201 + x2 / 8]              # decision 1 from z_meas = x(2)
    x3 = x2 / 2 + U1[0] + 1
    x4 = x3 / 2 + U1[1] + 1
    calls = [c for c in log if c[0] != "plant.outputs"]
    assert calls == [
        ("controller.set_measurements", [x0, 0.0, 0.0, 7.0]), ("controller.step", 0.0),
        ("controller.commands",), ("controller.diagnostics",),
        ("plant.set_input", U0[0]), ("plant.step", 0.0),
        ("plant.set_input", U0[1]), ("plant.step", 1.0),
        ("controller.set_measurements", [x2, 2.0, 2.0, 7.0]), ("controller.step", 2.0),
        ("controller.commands",), ("controller.diagnostics",),
        ("plant.set_input", U1[0]), ("plant.step", 2.0),
        ("plant.set_input", U1[1]), ("plant.step", 3.0)]
    assert data["z"].tolist() == [x0, x1, x2, x3, x4]
    assert data["u"][:-1].tolist() == [U0[0], U0[1], U1[0], U1[1]]
    assert data["U[1]"].tolist() == [U0[0], U0[0], U1[0], U1[0], U1[0]]
    assert data["U[2]"].tolist() == [U0[1], U0[1], U1[1], U1[1], U1[1]]
    assert data["J"].tolist() == [1000.0, 1000.0, 2000.0, 2000.0, 2000.0]
    # outputs() is read once at the start and once after every plant step
    assert [c[0] for c in log].count("plant.outputs") == 5


@pytest.mark.parametrize("master_delay", [0.0, 0.5])
def test_open_loop_calls_u_once_per_step_and_returns_the_plant_columns(master_delay):
    schedule = Schedule(T_plant=0.25, T_y=1.0, stop_time=3.0, master_delay=master_delay)
    log, asked, checks = [], [], []

    def u(t):
        asked.append(t)
        return 10.0 + 4 * t

    data = run_loop(schedule, FakePlant(log, schedule), open_loop_u=u,
                    check=lambda: checks.append(1))
    want = expected_run(schedule, 0, open_loop_u=lambda t: 10.0 + 4 * t)
    n_ticks = want["n_ticks"]
    assert asked == [k * 0.25 for k in range(n_ticks)]            # once per step, at t_k
    assert [c[1] for c in log if c[0] == "plant.set_input"] == want["applied"]
    assert want["applied"][:2] == ([10.0, 11.0] if master_delay == 0 else [0.0, 0.0])
    assert len(checks) == n_ticks // 4
    assert tuple(data) == ("time", "u") + PLANT_OUTPUTS
    assert {len(v) for v in data.values()} == {n_ticks + 1}
    assert data["u"][:-1].tolist() == want["applied"] and np.isnan(data["u"][-1])
    assert data["z"].tolist() == [y[_OUT["z"]] for y in want["ys"]]


def test_either_a_controller_or_an_open_loop_input():
    schedule = Schedule(T_plant=0.25, T_y=1.0, stop_time=1.0)
    with pytest.raises(ValueError, match="either a controller or an open-loop input"):
        run_loop(schedule, FakePlant([], schedule))
    with pytest.raises(ValueError, match="either a controller or an open-loop input"):
        run_loop(schedule, FakePlant([], schedule), FakeController([], 4),
                 open_loop_u=lambda t: 0.0)


# -- both engines drive the loop the same way --------------------------------------------------
class Recorder:
    """Wraps a loop object (plant or controller) and records each call and what it gave."""

    def __init__(self, inner, role, log):
        self.inner, self.role, self.log = inner, role, log
        if hasattr(inner, "n_outputs"):
            self.n_outputs = inner.n_outputs

    def _call(self, name, *args):
        result = getattr(self.inner, name)(*args)
        self.log.append((self.role, name, [float(a) if np.isscalar(a) else list(a) for a in args],
                         None if result is None else list(result)))
        return result

    def set_input(self, u):
        return self._call("set_input", u)

    def step(self, t):
        return self._call("step", t)

    def outputs(self):
        return self._call("outputs")

    def set_measurements(self, y):
        return self._call("set_measurements", y)

    def commands(self):
        return self._call("commands")

    def diagnostics(self):
        return self._call("diagnostics")


def recorded_run(monkeypatch, module, engine, schedule, plant, controller=None, u=None):
    log = []

    def recording_loop(schedule, plant, controller=None, open_loop_u=None, check=None):
        wrapped = Recorder(controller, "controller", log) if controller is not None else None
        kwargs = {} if check is None else {"check": check}
        return run_loop(schedule, Recorder(plant, "plant", log), wrapped, open_loop_u, **kwargs)

    monkeypatch.setattr(module, "run_loop", recording_loop)
    data = engine.run(schedule, plant, controller, open_loop_u=u)
    monkeypatch.undo()
    return log, data


@pytest.fixture(scope="module")
def fmu_engine(fmus):
    plant = ExtractedFmu(fmus[PLANT])
    controller = ExtractedFmu(fmus[CONTROLLER])
    yield FmuEngine(plant, controller)
    plant.cleanup()
    controller.cleanup()


def _same_calls(fmu_log, core_log):
    assert [c[:2] for c in fmu_log] == [c[:2] for c in core_log]      # the same calls, in order
    for a, b in zip(fmu_log, core_log):
        for x, y in ((a[2], b[2]), (a[3], b[3])):
            if x is None or y is None:
                assert x is y is None, a[:2]
                continue
            assert np.allclose(np.array(x, dtype=float), np.array(y, dtype=float),
                               rtol=1e-9, atol=1e-300, equal_nan=True), (a, b)


@pytest.mark.parametrize("master_delay", [0.0, 0.01])
def test_the_fmu_and_the_inprocess_engine_drive_the_loop_the_same_way(
        monkeypatch, fmu_engine, master_delay):
    schedule = Schedule(T_plant=0.005, T_y=0.02, stop_time=0.4, master_delay=master_delay)
    plant = {"impulse_time": 0.05, "sensor_noise": True, "seed": 4}
    fmu_log, fmu_data = recorded_run(monkeypatch, fmu_master, fmu_engine, schedule, plant, {})
    core_log, core_data = recorded_run(monkeypatch, inprocess, InProcessEngine("linear"),
                                       schedule, plant, {})
    _same_calls(fmu_log, core_log)
    steps = [c[2][0] for c in fmu_log if c[:2] == ("controller", "step")]
    assert steps == [0.02 * i for i in range(20)]
    assert len([c for c in fmu_log if c[:2] == ("plant", "step")]) == 80
    assert set(fmu_data) == set(core_data)
    assert any(c[2][0] != 0 for c in fmu_log if c[:2] == ("plant", "set_input"))   # it acted
    for name in core_data:
        assert np.allclose(fmu_data[name], core_data[name], rtol=1e-9, atol=1e-300,
                           equal_nan=True), name


def test_both_engines_drive_an_open_loop_run_the_same_way(monkeypatch, fmu_engine):
    schedule = Schedule(T_plant=0.005, T_y=0.02, stop_time=0.2)
    pulse = lambda t: 2.7e-4 if 0.05 <= t < 0.07 else 0.0   # noqa: E731
    fmu_log, _ = recorded_run(monkeypatch, fmu_master, fmu_engine, schedule, {}, u=pulse)
    core_log, _ = recorded_run(monkeypatch, inprocess, InProcessEngine("linear"), schedule, {},
                               u=pulse)
    _same_calls(fmu_log, core_log)
    assert {c[0] for c in fmu_log} == {"plant"}
    assert [c[2][0] for c in fmu_log if c[1] == "set_input"] == [pulse(0.005 * k)
                                                                 for k in range(40)]
