"""The closed loop, once: plant every T_plant, controller every T_y, over a small protocol.

Controller-first (Gauss-Seidel) ordering, per measurement instant ``t_i``:
read the plant's outputs, set the measurements as the controller's inputs,
step the controller over ``[t_i, t_i + T_y)``, read ``U[1..n]``, then step
the plant ``T_y / T_plant`` times, feeding the j-th part of the decision to
``u``. The loop delay is then exactly the plant's ``L``, as in the paper. A
``master_delay`` of the schedule holds every command back by that many plant
steps (to emulate other masters).

The loop knows neither FMI nor the cores; it drives two objects:

``plant``
    ``set_input(u)`` (the flow [kg/s] held over the next step),
    ``step(t)`` (one step from ``t`` by ``T_plant``) and ``outputs()`` (the
    values of :data:`~cosim.host.interface.PLANT_OUTPUTS`).
``controller``
    ``n_outputs`` (its built n), ``set_measurements(y)`` (the values of
    :data:`~cosim.host.interface.MEASUREMENTS`), ``step(t)`` (one step from
    ``t`` by ``T_y``), ``commands()`` (``U[1..n_outputs]``) and
    ``diagnostics()`` (the values of
    :data:`~cosim.host.interface.CONTROLLER_DIAGNOSTICS`).

:mod:`cosim.host.fmus` adapts FMU instances (through fmpy) to it,
:mod:`cosim.host.inprocess` the plain-Python cores; the tests drive it with
fakes.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from .interface import CONTROLLER_DIAGNOSTICS, MEASUREMENTS, PLANT_OUTPUTS

__all__ = ["run_loop"]

_MEASURED_AT = [PLANT_OUTPUTS.index(n) for n in MEASUREMENTS]


def _never():
    return None


def run_loop(schedule, plant, controller=None, open_loop_u=None, check=_never):
    """Run one closed loop (or an open-loop input) and record every plant step.

    Parameters
    ----------
    schedule : cosim.host.schedule.Schedule
        Rates, horizon and the master's added delay.
    plant : object
        See the module docs.
    controller : object, optional
        See the module docs; omit for an open-loop run.
    open_loop_u : callable, optional
        ``u(t)`` [kg/s] when there is no controller.
    check : callable
        Called at every measurement instant (the FMU adapters raise a pending
        Ctrl-C from there, never inside an FMU call).

    Returns
    -------
    dict of ndarray
        One value per plant communication point, ``time`` first: ``u`` (the
        plant input held from that point; NaN at the last one), the plant
        outputs, and with a controller ``U[1..n]`` and its diagnostics.
    """
    if (controller is None) == (open_loop_u is None):
        raise ValueError("give either a controller or an open-loop input u(t)")
    # The hot path (an FMU call costs microseconds): bound methods, local names, the
    # samples kept as references and stacked once at the end.
    set_u, step_plant, get_plant = plant.set_input, plant.step, plant.outputs
    n_out = 0
    if controller is not None:
        n_out = controller.n_outputs
        set_meas, step_controller = controller.set_measurements, controller.step
        get_U, get_diag = controller.commands, controller.diagnostics
    delay = schedule.master_delay_ticks
    pending = deque([0.0] * delay)
    U, diag = [0.0] * n_out, [0.0] * len(CONTROLLER_DIAGNOSTICS)
    ratio, start, T_plant = schedule.ratio, schedule.start_time, schedule.T_plant
    n_ticks = schedule.n_ticks
    sub_output = [schedule.output_index(j, n_out) for j in range(ratio)] if n_out else []
    times = [start + k * T_plant for k in range(n_ticks + 1)]   # = schedule.time(k)
    meas_at = _MEASURED_AT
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
    columns = [np.array(times, dtype=float)[:, None], np.array(inputs, dtype=float)[:, None],
               np.array(ys, dtype=float).reshape(len(ys), len(PLANT_OUTPUTS))]
    names = ("time", "u") + PLANT_OUTPUTS
    if controller is not None:
        columns += [np.array(Us, dtype=float).reshape(len(Us), n_out),
                    np.array(diags, dtype=float).reshape(len(diags), len(CONTROLLER_DIAGNOSTICS))]
        names += tuple(f"U[{j}]" for j in range(1, n_out + 1)) + CONTROLLER_DIAGNOSTICS
    data = np.hstack(columns)
    return {name: data[:, i] for i, name in enumerate(names)}
