"""A host that accumulates time by addition (t += h), as OMSimulator does.

Summing 0.005 s a thousand times gives 4.999999999999916 s, not 5: such a host
passes communication points off the exact grid and ends with a step of the
remainder, 8.4e-14 s, to its stop time. The controller and the rate
transition accept a step size within the time tolerance of their own and take
a step shorter than the tolerance as no change; a step that is really wrong is
still refused. Both builds.
"""

import numpy as np
import pytest

from cosim.host.fmi import ExtractedFmu, FmuCallError, FmuInstance
from cosim.host.fmus import FmuPair, run_cosim
from cosim.host.interface import MEASUREMENTS, PLANT_OUTPUTS
from cosim.host.schedule import Schedule
from helpers import CONTROLLER, PLANT, RATE

STOP, T_PLANT, T_Y = 5.0, 0.005, 0.02
N_IN = 4
BUILDS = [pytest.param("python", id="python"),
          pytest.param("native", id="native", marks=pytest.mark.native)]


def _summing_run(paths):
    """The closed loop through plant, controller and rate transition, every clock summed.

    Gauss-Seidel order as our master (controller, rate transition, plant), so the
    results must be the master's; each FMU keeps its own clock ``t += h``. Returns
    the plant outputs at every 5 ms point, the controller's and the rate
    transition's outputs before and after the final remainder step, and the
    remainders.
    """
    fmus = {name: ExtractedFmu(path) for name, path in paths.items()}
    inst = {name: FmuInstance(fmu, name) for name, fmu in fmus.items()}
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
        before = {CONTROLLER: inst[CONTROLLER].get(U_names), RATE: inst[RATE].get(["u"])}
        remainders = {name: STOP - t for name, t in clock.items()}
        for name, h in remainders.items():
            inst[name].do_step(clock[name], h)          # raises on any status beyond warning
        after = {CONTROLLER: inst[CONTROLLER].get(U_names), RATE: inst[RATE].get(["u"])}
        logs = {name: list(i.log) for name, i in inst.items()}
        return np.array(rows), before, after, remainders, logs
    finally:
        for i in inst.values():
            i.free()
        for fmu in fmus.values():
            fmu.cleanup()


@pytest.mark.parametrize("build", BUILDS)
def test_a_host_summing_its_steps_runs_through_5_s_and_gives_the_masters_loop(build, build_fmus):
    paths = {name: build_fmus(build)[name] for name in (PLANT, CONTROLLER, RATE)}
    rows, before, after, remainders, logs = _summing_run(paths)
    # The host's remainders are those a summing host really makes (none is zero).
    assert 0 < remainders[PLANT] < 1e-12 and 0 < remainders[CONTROLLER] < 1e-12
    assert remainders[RATE] == remainders[PLANT]
    with FmuPair(paths[PLANT], paths[CONTROLLER]) as pair:
        master = run_cosim(Schedule(stop_time=STOP), pair.plant, pair.controller)
    expected = np.column_stack([master[name] for name in PLANT_OUTPUTS])
    assert rows.shape == expected.shape
    scale = np.max(np.abs(expected), axis=0)
    assert np.max(np.abs(rows - expected) / scale) <= 1e-12
    assert np.any(master["u"][:-1] != 0)            # the loop acted: not a trivial equality
    # The remainder step changes nothing and says so.
    assert after == before
    for name in (CONTROLLER, RATE):
        assert any("shorter than the time tolerance: nothing changes" in line
                   for line in logs[name]), logs[name][-3:]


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
