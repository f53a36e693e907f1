"""A host that accumulates time by addition (t += h), as OMSimulator does.

Summing 0.005 s a thousand times gives 4.999999999999916 s, not 5 (250 steps of
20 ms: 4.999999999999981 s): such a host passes communication points off the
exact grid and ends with a step of the remainder, 8.4e-14 s (1.9e-14 s), to its
stop time. Every FMU of both builds takes that last step as empty, by the one
rule of the FMI layer (fmu_support.fmi_states.empty_step: OK, a note, nothing
changes), and the controller and the rate transition accept a step size within
the time tolerance of their own; a step that is really wrong is still refused.
"""

import math

import numpy as np
import pytest

from cosim.host.fmi import ExtractedFmu, FmuCallError, FmuInstance
from cosim.host.fmus import FmuPair, run_cosim
from cosim.host.interface import MEASUREMENTS, PLANT_OUTPUTS
from cosim.host.schedule import Schedule
from fmu_build.catalogue import CATALOGUE
from fmu_support.fmi_states import empty_step_note
from helpers import CONTROLLER, NONLINEAR, PLANT, RATE, by_build

STOP, T_PLANT, T_Y = 5.0, 0.005, 0.02
N_IN = 4
BUILDS = [pytest.param("python", id="python"),
          pytest.param("native", id="native", marks=pytest.mark.native)]


def _summing_run(paths, plant=PLANT):
    """The closed loop through plant, controller and rate transition, every clock summed.

    Gauss-Seidel order as our master (controller, rate transition, plant), so the
    results must be the master's; each FMU keeps its own clock ``t += h``. Returns
    the plant outputs at every 5 ms point, the controller's and the rate
    transition's outputs before and after the final remainder step, and the
    remainders.
    """
    fmus = {name: ExtractedFmu(path) for name, path in paths.items()}
    inst = {name: FmuInstance(fmu, name) for name, fmu in fmus.items()}
    if plant != PLANT:                                 # the nonlinear plant, in the same role
        inst[PLANT] = inst.pop(plant)
    try:
        inst[PLANT].instantiate(0.0, STOP)
        inst[CONTROLLER].instantiate(0.0, STOP, {"T_y": T_Y})
        inst[RATE].instantiate(0.0, STOP, {"T_y": T_Y})
        U_names = [f"U[{j}]" for j in range(1, N_IN + 1)]
        clock = {name: 0.0 for name in inst}
        rows = [inst[PLANT].get(PLANT_OUTPUTS)]
        n_ticks = round(STOP / T_PLANT)
        for k in range(n_ticks):
            if k % round(T_Y / T_PLANT) == 0:
                y = dict(zip(PLANT_OUTPUTS, rows[-1]))
                inst[CONTROLLER].set({name: y[name] for name in MEASUREMENTS})
                inst[CONTROLLER].do_step(clock[CONTROLLER], T_Y)
                clock[CONTROLLER] += T_Y
                inst[RATE].set(dict(zip(U_names, inst[CONTROLLER].get(U_names))))
            inst[RATE].do_step(clock[RATE], T_PLANT)
            clock[RATE] += T_PLANT
            inst[PLANT].set({"u": inst[RATE].get(["u"])[0]})
            inst[PLANT].do_step(clock[PLANT], T_PLANT)
            clock[PLANT] += T_PLANT
            rows.append(inst[PLANT].get(PLANT_OUTPUTS))
        outputs = {PLANT: PLANT_OUTPUTS, CONTROLLER: U_names, RATE: ["u"]}
        before = {name: inst[name].get(names) for name, names in outputs.items()}
        remainders = {name: STOP - t for name, t in clock.items()}
        for name, h in remainders.items():
            inst[name].do_step(clock[name], h)          # raises on any status beyond warning
        after = {name: inst[name].get(names) for name, names in outputs.items()}
        logs = {name: list(i.log) for name, i in inst.items()}
        return np.array(rows), before, after, remainders, logs, clock
    finally:
        for i in inst.values():
            i.free()
        for fmu in fmus.values():
            fmu.cleanup()


def _slow_python_nonlinear(cases):
    """``cases`` (``pytest.param(build, model)``) with the pythonfmu nonlinear plant's marked
    slow: its plain-Python integrator takes seconds a run (the full tier runs them)."""
    return [pytest.param(*c.values, id=c.id, marks=[*c.marks, pytest.mark.slow]
                         if c.values == ("python", NONLINEAR) else c.marks) for c in cases]


@pytest.mark.parametrize("build, plant", _slow_python_nonlinear(
    [pytest.param(b.values[0], plant, id=f"{b.id}-{plant}", marks=b.marks)
     for plant in (PLANT, NONLINEAR) for b in BUILDS]))
def test_a_host_summing_its_steps_runs_through_5_s_and_gives_the_masters_loop(build, plant,
                                                                              build_fmus):
    paths = {name: build_fmus(build)[name] for name in (plant, CONTROLLER, RATE)}
    rows, before, after, remainders, logs, clock = _summing_run(paths, plant)
    # The host's remainders are those a summing host really makes (none is zero).
    assert 0 < remainders[PLANT] < 1e-12 and 0 < remainders[CONTROLLER] < 1e-12
    assert remainders[RATE] == remainders[PLANT]
    with FmuPair(paths[plant], paths[CONTROLLER]) as pair:
        master = run_cosim(Schedule(stop_time=STOP), pair.plant, pair.controller)
    expected = np.column_stack([master[name] for name in PLANT_OUTPUTS])
    assert rows.shape == expected.shape
    scale = np.max(np.abs(expected), axis=0)
    # measured: 8.1e-14 (linear, both builds), 1.6e-13 and 6.8e-14 (nonlinear, python, native)
    assert np.max(np.abs(rows - expected) / scale) <= 1e-12
    assert np.any(master["u"][:-1] != 0)            # the loop acted: not a trivial equality
    # The remainder step changes nothing and says so, in every FMU, in the same words.
    assert after == before
    for name in (PLANT, CONTROLLER, RATE):
        note = empty_step_note(remainders[name], clock[name], clock[name])
        assert logs[name][-1] == f"[OK] {note}", logs[name][-3:]
        assert not [line for line in logs[name] if not line.startswith("[OK]")]


# -- every FMU alone, three hosts, three step sizes -------------------------------------------

G_PLUS, G_MINUS = 2.7e-4, -2.57e-4
#: The hosts' step sizes h [s] and the stop time each reaches on its grid: 5 s, or 4.995 s
#: for 15 ms (5 s is no whole multiple of it; a host would end with a 5 ms step, which
#: the controller and the rate transition refuse as any other wrong size).
GRIDS = [pytest.param(0.005, 5.0, id="5ms"), pytest.param(0.02, 5.0, id="20ms"),
         pytest.param(0.015, 4.995, id="15ms")]


def _parameters(role, h):
    """An FMU's parameters for a host stepping it every ``h`` [s]."""
    if role == "controller":      # it takes T_y, or T_step (a divisor of T_u) when set
        return {0.005: {"T_y": 0.02, "T_step": 0.005}, 0.02: {"T_y": 0.02},
                0.015: {"T_y": 0.015, "T_u": 0.015, "L": 0.03}}[h]
    if role == "rate_transition":         # its T_y: four of its steps
        return {"T_y": 4 * h}
    return {"sensor_noise": True, "seed": 5}        # the plants and the closed loop


def _inputs(role, k, h):
    """The inputs before step ``k`` (a function of ``k``: every host sets the same)."""
    s = k * h
    if role == "plant":               # valve pulses of about 40 ms, both ways
        return {"u": (G_PLUS, 0.0, G_MINUS, 0.0)[(k // max(1, round(0.04 / h))) % 4]}
    if role == "controller":          # a damped oscillation the controller acts on
        w, e = 2 * math.pi / 0.8, 3e-4 * math.exp(-s / 2)
        return {"z_meas": e * math.cos(w * s), "dz_meas": -e * w * math.sin(w * s),
                "p_a_meas": 2e3 * math.sin(w * s), "p_b_meas": 1e3 * math.sin(w * s)}
    if role == "rate_transition":
        return {f"U[{j}]": (G_PLUS, 0.0, G_MINUS)[(k + j) % 3] for j in range(1, 5)}
    return {"f_d": -0.5 if 2.0 <= s < 2.1 else 0.0}  # the closed loop: a force besides the impulse


def _host_run(path, role, h, stop, host):
    """One FMU over ``[0, stop]`` in steps of ``h`` [s] by a host that keeps its time as

    - ``"ticks"``: ``t = k h``, steps ``h`` (the reference);
    - ``"summing"``: ``t += h``, steps ``h``, then the remainder ``stop - t``;
    - ``"differences"``: ``t = k h``, steps ``(k + 1) h - k h`` (a few ulps off ``h``).

    Returns the output names, the outputs at every point ``k h`` (rows), the log, and for
    the summing host the remainder step (its size, its start, the outputs after it).
    """
    fmu = ExtractedFmu(path)
    names = [v.name for v in fmu.model_description.modelVariables if v.causality == "output"]
    inst = FmuInstance(fmu, host)
    try:
        inst.instantiate(0.0, stop, _parameters(role, h))
        rows, t = [inst.get(names)], 0.0
        for k in range(round(stop / h)):
            inst.set(_inputs(role, k, h))
            if host == "summing":
                inst.do_step(t, h)               # raises on any status beyond warning
                t += h
            else:
                inst.do_step(k * h, h if host == "ticks" else (k + 1) * h - k * h)
            rows.append(inst.get(names))
        last = None
        if host == "summing":
            inst.do_step(t, stop - t)
            last = (stop - t, t, inst.get(names))
        return names, np.array(rows, dtype=float), list(inst.log), last
    finally:
        inst.free()
        fmu.cleanup()


@pytest.mark.parametrize("h, stop", GRIDS)
@pytest.mark.parametrize("build, model", _slow_python_nonlinear(by_build()))
def test_every_fmu_takes_a_summing_hosts_steps_to_the_stop_time(build, model, h, stop,
                                                                build_fmus):
    """Summed time, a rounding-sized last step, steps a few ulps off: the tick host's run.

    Measured (relative to each output's largest value): linear plant 1.5e-13,
    nonlinear plant 4.0e-13, controller, rate transition and closed loop exactly equal.
    """
    role = CATALOGUE[model].role
    path = build_fmus(build)[model]
    names, reference, ref_log, _ = _host_run(path, role, h, stop, "ticks")
    scale = np.max(np.abs(reference), axis=0)
    moving = {"plant": "z", "controller": "U[1]", "rate_transition": "u", "closed_loop": "z"}
    assert scale[names.index(moving[role])] > 0          # the run is not trivially equal
    scale[scale == 0] = 1.0
    for host in ("summing", "differences"):
        _, rows, log, last = _host_run(path, role, h, stop, host)
        assert rows.shape == reference.shape
        # the same run to round-off, to the last point (exactly for the discrete FMUs)
        assert np.max(np.abs(rows - reference) / scale) <= 1e-12, host
        if role in ("controller", "rate_transition"):
            assert np.array_equal(rows, reference), host
        # no error, no warning, nothing refused
        assert [line for line in log + ref_log if not line.startswith("[OK]")] == [], host
        if host == "summing":
            remainder, t, outputs = last
            assert 0 < remainder < 1e-12
            assert outputs == rows[-1].tolist()            # the empty step changed nothing
            assert log[-1] == f"[OK] {empty_step_note(remainder, t, t)}"


@pytest.mark.parametrize("build", BUILDS)
def test_the_step_size_tolerance_is_the_time_tolerance(build, build_fmus):
    """Accepted: T_y within 1e-9 s (x max(1, T_y / 1 s)); refused: just beyond it."""
    path = build_fmus(build)[CONTROLLER]
    fmu = ExtractedFmu(path)
    try:
        for h, ok in ((T_Y * (1 + 4e-8), True), (T_Y - 0.9e-9, True), (T_Y + 1.1e-9, False),
                      (T_Y * (1 - 1e-6), False)):
            with FmuInstance(fmu, "c") as c:
                c.instantiate(0.0, None, {"T_y": T_Y})
                if ok:
                    c.do_step(0.0, h)
                    c.do_step(h, T_Y)       # the grid goes on from where the host put it
                else:
                    with pytest.raises(FmuCallError, match=f"communicationStepSize = {h!r} s "
                                                           f"must equal T_y = 0.02 s"):
                        c.do_step(0.0, h)
    finally:
        fmu.cleanup()


@pytest.mark.parametrize("build", BUILDS)
def test_the_rate_transition_keeps_its_first_step_within_the_time_tolerance(build, build_fmus):
    fmu = ExtractedFmu(build_fmus(build)[RATE])
    try:
        with FmuInstance(fmu, "rt") as rt:
            rt.instantiate(0.0, None, {"T_y": T_Y})
            t = 0.0
            for h in (T_PLANT, T_PLANT * (1 + 4e-8), T_PLANT - 0.9e-9):
                rt.do_step(t, h)
                t += h
            with pytest.raises(FmuCallError, match=r"communicationStepSize = 0\.0049 s must stay "
                                                   r"0\.005 s \(the first step's size\)"):
                rt.do_step(t, 0.0049)
    finally:
        fmu.cleanup()
