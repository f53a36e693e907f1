"""The fmpy co-simulation master: plant every T_plant, controller every T_y.

Controller-first (Gauss-Seidel) ordering, per measurement instant ``t_i``:
read the plant's outputs, set them as the controller's inputs, step the
controller over ``[t_i, t_i + T_y)``, read ``U[1..n]``, then step the plant
``T_y / T_plant`` times, feeding the j-th part of the decision to ``u``. The
loop delay is then exactly the plant's ``L``, as in the paper.

A Ctrl-C during a run is held back while FMU code runs and raised as
KeyboardInterrupt from the loop (at the next measurement instant), after
both instances are freed; the process's BLAS is limited to one thread
(:mod:`fmu_support.threads`).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from fmu_support.threads import limit_blas_threads

from .fmi import FmuInstance, interrupts_deferred
from .inprocess import CONTROLLER_DIAGNOSTICS, MEASUREMENTS, PLANT_OUTPUTS

__all__ = ["run_cosim", "controller_outputs", "interrupts_deferred"]


def controller_outputs(fmu):
    """Number of ``U[j]`` outputs of a controller FMU (its built n)."""
    n = 0
    while f"U[{n + 1}]" in fmu.variables:
        n += 1
    if n == 0:
        raise ValueError(f"{fmu.path.name} has no outputs U[1], U[2], ...: not a controller FMU")
    return n


def run_cosim(schedule, plant_fmu, controller_fmu=None, plant_params=None, controller_params=None,
              open_loop_u=None, instances=None):
    """Run one co-simulation through fmpy.

    Parameters
    ----------
    schedule : Schedule
        Rates and horizon.
    plant_fmu : ExtractedFmu
        Any FMU with the plant interface (input ``u``, outputs of
        :data:`~cosim.inprocess.PLANT_OUTPUTS`).
    controller_fmu : ExtractedFmu, optional
        Any FMU with the controller interface; omit for an open-loop run.
    plant_params, controller_params : dict, optional
        Parameters by name, set before initialization.
    open_loop_u : callable, optional
        ``u(t)`` [kg/s] when there is no controller.
    instances : list, optional
        If given, the :class:`~cosim.fmi.FmuInstance` objects are appended
        (for tests that inspect the calls made).

    Returns
    -------
    dict of ndarray
        As :func:`cosim.inprocess.run_inprocess`: one value per plant
        communication point, ``time`` first.

    Raises
    ------
    FmuCallError
        On any FMI status other than OK in the loop (worse than warning while
        setting up), naming FMU, call and time; both instances are
        terminated and freed first.
    KeyboardInterrupt
        On Ctrl-C (SIGINT), never inside an FMU call; the instances are freed
        first and the FMUs stay usable.
    """
    if (controller_fmu is None) == (open_loop_u is None):
        raise ValueError("give either a controller FMU or an open-loop input u(t)")
    limit_blas_threads()
    with interrupts_deferred() as check:
        return _run(schedule, plant_fmu, controller_fmu, plant_params, controller_params,
                    open_loop_u, instances, check)


def _run(schedule, plant_fmu, controller_fmu, plant_params, controller_params, open_loop_u,
         instances, check):
    plant = FmuInstance(plant_fmu, "plant")
    controller = FmuInstance(controller_fmu, "controller") if controller_fmu else None
    if instances is not None:
        instances.extend([i for i in (plant, controller) if i is not None])
    try:
        check()
        plant.instantiate(schedule.start_time, schedule.stop_time, plant_params)
        n_out = 0
        if controller is not None:
            params = {"T_y": schedule.T_y, **(controller_params or {})}
            controller.instantiate(schedule.start_time, schedule.stop_time, params)
            n_out = controller_outputs(controller_fmu)
        # The hot path (the FMUs' own cost is microseconds per call): fmpy's raw ctypes
        # functions with prebuilt arrays, and the samples kept as references, stacked once.
        set_u = plant.scalar_setter("u")
        step_plant = plant.stepper(schedule.T_plant)
        get_plant = plant.getter(PLANT_OUTPUTS)
        meas_at = [PLANT_OUTPUTS.index(n) for n in MEASUREMENTS]
        if controller is not None:
            set_meas = controller.real_setter(MEASUREMENTS)
            step_controller = controller.stepper(schedule.T_y)
            get_U = controller.getter([f"U[{j}]" for j in range(1, n_out + 1)])
            get_diag = controller.getter(CONTROLLER_DIAGNOSTICS)
        delay = schedule.master_delay_ticks
        pending = deque([0.0] * delay)
        U, diag = [0.0] * n_out, [0.0] * len(CONTROLLER_DIAGNOSTICS)
        ratio, start, T_plant = schedule.ratio, schedule.start_time, schedule.T_plant
        n_ticks = schedule.n_ticks
        sub_output = [schedule.output_index(j, n_out) for j in range(ratio)] if n_out else []
        times = [start + k * T_plant for k in range(n_ticks + 1)]   # = schedule.time(k)
        inputs, ys, Us, diags = [], [], [], []
        y = get_plant()
        for k in range(n_ticks):
            t = times[k]
            j = k % ratio
            if controller is not None:
                if j == 0:
                    check()
                    set_meas([y[i] for i in meas_at])
                    step_controller(t)
                    U = get_U()
                    diag = get_diag()
                u = U[sub_output[j]]
            else:
                if j == 0:
                    check()
                u = float(open_loop_u(t))
            if delay:
                pending.append(u)
                u = pending.popleft()
            inputs.append(u)
            ys.append(y)
            Us.append(U)
            diags.append(diag)
            set_u(u)
            step_plant(t)
            y = get_plant()
        inputs.append(np.nan)
        ys.append(y)
        Us.append(U)
        diags.append(diag)
    finally:
        for inst in (controller, plant):
            if inst is not None:
                inst.free()
    columns = [np.array(times, dtype=float)[:, None], np.array(inputs, dtype=float)[:, None],
               np.array(ys, dtype=float).reshape(len(ys), len(PLANT_OUTPUTS))]
    if controller is not None:
        columns += [np.array(Us, dtype=float).reshape(len(Us), n_out),
                    np.array(diags, dtype=float).reshape(len(diags), len(CONTROLLER_DIAGNOSTICS))]
    data = np.hstack(columns)
    names = ("time", "u") + PLANT_OUTPUTS
    if controller is not None:
        names += tuple(f"U[{j}]" for j in range(1, n_out + 1)) + CONTROLLER_DIAGNOSTICS
    return {name: data[:, i] for i, name in enumerate(names)}
