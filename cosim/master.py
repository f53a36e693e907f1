"""The fmpy co-simulation master: plant every T_plant, controller every T_y.

Controller-first (Gauss-Seidel) ordering, per measurement instant ``t_i``:
read the plant's outputs, set them as the controller's inputs, step the
controller over ``[t_i, t_i + T_y)``, read ``U[1..n]``, then step the plant
``T_y / T_plant`` times, feeding the j-th part of the decision to ``u``. The
loop delay is then exactly the plant's ``L``, as in the paper.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from .fmi import FmuInstance
from .inprocess import CONTROLLER_DIAGNOSTICS, PLANT_OUTPUTS

__all__ = ["run_cosim", "controller_outputs"]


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
        On any FMI status worse than warning, naming FMU, call and time;
        both instances are terminated and freed first.
    """
    if (controller_fmu is None) == (open_loop_u is None):
        raise ValueError("give either a controller FMU or an open-loop input u(t)")
    plant = FmuInstance(plant_fmu, "plant")
    controller = FmuInstance(controller_fmu, "controller") if controller_fmu else None
    if instances is not None:
        instances.extend([i for i in (plant, controller) if i is not None])
    try:
        plant.instantiate(schedule.start_time, schedule.stop_time, plant_params)
        n_out = 0
        if controller is not None:
            params = {"T_y": schedule.T_y, **(controller_params or {})}
            controller.instantiate(schedule.start_time, schedule.stop_time, params)
            n_out = controller_outputs(controller_fmu)
        vr_u = plant.value_references(["u"])
        vr_plant = plant.value_references(PLANT_OUTPUTS)
        vr_meas = plant.value_references(("z_meas", "dz_meas", "p_a_meas", "p_b_meas"))
        if controller is not None:
            vr_inputs = controller.value_references(("z_meas", "dz_meas", "p_a_meas", "p_b_meas"))
            vr_U = controller.value_references([f"U[{j}]" for j in range(1, n_out + 1)])
            real_diag = ("J", "V", "dV", "z_hat", "dz_hat", "p_a_hat", "p_b_hat")
            vr_diag = controller.value_references(real_diag)
            other_diag = [n for n in CONTROLLER_DIAGNOSTICS if n not in real_diag]
        pending = deque([0.0] * schedule.master_delay_ticks)
        U, diag = [0.0] * n_out, [0.0] * len(CONTROLLER_DIAGNOSTICS)
        rows = []
        y = plant.get_real(vr_plant)
        for k in range(schedule.n_ticks):
            t = schedule.time(k)
            if controller is not None and k % schedule.ratio == 0:
                meas = plant.get_real(vr_meas)
                controller.set_real(vr_inputs, meas)
                controller.do_step(t, schedule.T_y)
                U = controller.get_real(vr_U)
                values = dict(zip(real_diag, controller.get_real(vr_diag)))
                values.update(zip(other_diag, (float(v) for v in controller.get(other_diag))))
                diag = [values[n] for n in CONTROLLER_DIAGNOSTICS]
            command = U[schedule.output_index(k, n_out)] if controller else float(open_loop_u(t))
            pending.append(command)
            u = pending.popleft()
            rows.append([t, u, *y, *U, *(diag if controller else ())])
            plant.set_real(vr_u, [u])
            plant.do_step(t, schedule.T_plant)
            y = plant.get_real(vr_plant)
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
