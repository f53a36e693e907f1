"""Small drivers used by several test modules."""

import subprocess
import sys
import textwrap

import numpy as np

from cosim.host.fmi import ExtractedFmu, FmuInstance
from fmu_build.catalogue import (closed_loop_fmu, controller_fmu, native_models, plant_fmu,
                                 rate_transition_fmu)
from plant_fmu import PlantSimulator

STATE = ("z", "dz", "p_a", "p_b")
#: The FMUs by role, as the catalogue names them.
PLANT, NONLINEAR = plant_fmu("linear").model, plant_fmu("nonlinear").model
CONTROLLER, RATE = controller_fmu().model, rate_transition_fmu().model
#: The closed loop (plant and controller in one FMU; native only).
CLOSED_LOOP = closed_loop_fmu().model
#: The FMUs that have a native build.
NATIVE_MODELS = native_models()


def step_times(step_sizes, t0=0.0):
    """Communication points for a list of step sizes, as exact as floats allow."""
    return t0 + np.concatenate([[0.0], np.cumsum(step_sizes)])


def run_core(steps, u_of_t, **kwargs):
    """Drive the plain-Python plant over ``steps`` with ``u`` from ``u_of_t(t_start)``.

    Returns the times and the states at every communication point.
    """
    sim = PlantSimulator(**kwargs)
    times = step_times(steps, sim.t)
    xs = [sim.x.copy()]
    for t, t_next in zip(times[:-1], times[1:]):
        xs.append(sim.advance(t_next, u_of_t(t)))
    return times, np.array(xs)


def run_fmu(path, steps, inputs, parameters=None, outputs=STATE, start_time=0.0):
    """Drive an FMU through fmpy: ``inputs(t) -> {name: value}`` set before each step."""
    fmu = ExtractedFmu(path)
    inst = FmuInstance(fmu, "dut")
    try:
        inst.instantiate(start_time=start_time, parameters=parameters)
        times = step_times(steps, start_time)
        rows = [inst.get(outputs)]
        for t, h in zip(times[:-1], steps):
            inst.set(inputs(t))
            inst.do_step(t, h)
            rows.append(inst.get(outputs))
        return times, np.array(rows)
    finally:
        inst.free()
        fmu.cleanup()


def run_python(code, timeout=120):
    """Run ``code`` in a fresh interpreter; return the CompletedProcess."""
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                          text=True, timeout=timeout)


def by_build(models=None, builds=("python", "native")):
    """``pytest.param(build, model)`` for every FMU of each build, the native ones marked.

    ``models``: model names (default: every FMU of the catalogue); a model
    gets a case for each build it has (no native case without C sources, no python
    case for the native-only closed loop).
    """
    import pytest

    from fmu_build.catalogue import CATALOGUE, native_models

    native = set(native_models())
    cases = []
    for build in builds:
        for model in models or CATALOGUE:
            if build == "native" and model not in native:
                continue
            if build == "python" and "python" not in CATALOGUE[model].builds:
                continue
            marks = [pytest.mark.native] if build == "native" else []
            cases.append(pytest.param(build, model, id=f"{build}-{model}", marks=marks))
    return cases
