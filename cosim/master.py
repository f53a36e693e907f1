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
        set_u = plant.real_setter(["u"])
        get_plant = plant.getter(PLANT_OUTPUTS)
        meas_at = [PLANT_OUTPUTS.index(n) for n in MEASUREMENTS]
        if controller is not None:
            set_meas = controller.real_setter(MEASUREMENTS)
            get_U = controller.getter([f"U[{j}]" for j in range(1, n_out + 1)])
            get_diag = controller.getter(CONTROLLER_DIAGNOSTICS)
        pending = deque([0.0] * schedule.master_delay_ticks)
        U, diag = [0.0] * n_out, [0.0] * len(CONTROLLER_DIAGNOSTICS)
        rows = []
        ratio, T_plant, T_y = schedule.ratio, schedule.T_plant, schedule.T_y
        sub_output = [schedule.output_index(j, n_out) for j in range(ratio)] if n_out else []
        y = get_plant()
        for k in range(schedule.n_ticks):
            t = schedule.time(k)
            j = k % ratio
            if j == 0:
                check()
            if controller is not None and j == 0:
                set_meas([y[i] for i in meas_at])
                controller.do_step(t, T_y)
                U = get_U()
                diag = get_diag()
            pending.append(U[sub_output[j]] if controller else float(open_loop_u(t)))
            u = pending.popleft()
            rows.append([t, u, *y, *U, *diag] if controller else [t, u, *y])
            set_u([u])
            plant.do_step(t, T_plant)
            y = get_plant()
        rows.append([schedule.time(schedule.n_ticks), np.nan, *y, *U, *(diag if controller else ())])
    finally:
        for inst in (controller, plant):
            if inst is not None:
                inst.free()
    names = ("time", "u") + PLANT_OUTPUTS
    if controller is not None:
        names += tuple(f"U[{j}]" for j in range(1, n_out + 1)) + CONTROLLER_DIAGNOSTICS
    data = np.array(rows, dtype=float)
    return {name: data[:, i] for i, name in enumerate(names)}
