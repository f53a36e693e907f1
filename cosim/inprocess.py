"""The closed loop over the plain-Python cores, without FMI.

It follows exactly the schedule of the fmpy master (controller-first,
Gauss-Seidel; see :mod:`cosim.master`) and builds plant and controller from
the same parameter dicts as the FMUs, so the two give the same trajectories.
It is the reference the FMU loop is tested against, and the fast path for
studies that do not need FMUs.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from controller_fmu.controller import MultirateController, on_output_grid
from controller_fmu.parameters import settings_from_parameters
from plant_fmu.parameters import build_nonlinear_plant, build_plant


__all__ = ["run_inprocess", "PLANT_OUTPUTS", "MEASUREMENTS", "CONTROLLER_DIAGNOSTICS"]

PLANT_OUTPUTS = ("z", "dz", "p_a", "p_b", "z_meas", "dz_meas", "p_a_meas", "p_b_meas", "u_act")
MEASUREMENTS = ("z_meas", "dz_meas", "p_a_meas", "p_b_meas")
CONTROLLER_DIAGNOSTICS = ("J", "V", "dV", "branch", "iterations", "measurement_ok",
                          "z_hat", "dz_hat", "p_a_hat", "p_b_hat")


_BUILDERS = {"linear": build_plant, "nonlinear": build_nonlinear_plant}


def run_inprocess(schedule, plant_params=None, controller_params=None, n_outputs=4,
                  open_loop_u=None, plant_model="linear"):
    """Run the closed loop (or an open-loop input) on the cores.

    Parameters
    ----------
    schedule : Schedule
        Rates and horizon.
    plant_params, controller_params : dict, optional
        FMU-style parameters (names as in the FMUs).
    n_outputs : int
        Number of controller outputs ``U[1..n]`` (the FMU's built n).
    open_loop_u : callable, optional
        ``u(t)`` [kg/s] for an open-loop run without controller.
    plant_model : {"linear", "nonlinear"}
        The identified plant (Eq. 1) or the physical one
        (:mod:`plant_fmu.nonlinear`); ``plant_params`` are that model's.

    Returns
    -------
    dict of ndarray
        One entry per recorded variable, one value per plant communication
        point (``time`` first); ``u`` is the plant input held from that point.
    """
    if plant_model not in _BUILDERS:
        raise ValueError(f"plant model {plant_model!r} is not one of {', '.join(_BUILDERS)}")
    sim, sensors = _BUILDERS[plant_model](plant_params, t0=schedule.start_time)
    controller = None
    if open_loop_u is None:
        settings = settings_from_parameters(controller_params, n_outputs)
        controller = MultirateController(settings)
    names = ("time", "u") + PLANT_OUTPUTS
    if controller is not None:
        names += tuple(f"U[{j}]" for j in range(1, n_outputs + 1)) + CONTROLLER_DIAGNOSTICS
    rows = []
    pending = deque([0.0] * schedule.master_delay_ticks)
    U_out = np.zeros(n_outputs)
    diag = (0.0,) * len(CONTROLLER_DIAGNOSTICS)
    meas = sensors.measure(sim.x)
    ratio, n_ticks = schedule.ratio, schedule.n_ticks     # validated once, not per tick
    sub_output = [schedule.output_index(j, n_outputs) for j in range(ratio)]
    for k in range(n_ticks):
        t = schedule.time(k)
        if controller is not None and k % ratio == 0:
            decision = controller.decide(meas)
            U_out = on_output_grid(decision.U, n_outputs)
            diag = (decision.J, decision.V, decision.dV, float(decision.branch),
                    float(decision.iterations), float(controller.measurement_ok),
                    *controller.estimate)
        if controller is None:
            command = float(open_loop_u(t))
        else:
            command = U_out[sub_output[k % ratio]]
        pending.append(command)
        u = pending.popleft()
        rows.append((t, u, *sim.x, *meas, sim.u_act, *(U_out if controller else ()),
                     *(diag if controller else ())))
        sim.advance(schedule.time(k + 1), u)
        meas = sensors.measure(sim.x)
    rows.append((schedule.time(n_ticks), np.nan, *sim.x, *meas, sim.u_act,
                 *(U_out if controller else ()), *(diag if controller else ())))
    data = np.array(rows)
    return {name: data[:, i] for i, name in enumerate(names)}
