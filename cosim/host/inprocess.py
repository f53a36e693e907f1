"""The closed loop over the plain-Python cores, without FMI.

The same loop as the FMUs' (:mod:`cosim.host.loop`), with the cores adapted
to it: plant and controller are built from the same parameter dicts as the
FMUs (:func:`plant_fmu.parameters.build_plant`,
:func:`controller_fmu.parameters.settings_from_parameters`), which judge
every value as the FMUs do, and they are stepped as the FMUs step them, so
the two give the same trajectories and refuse the same values in the same
words. It is the reference the FMU loop is tested against, and the fast path
for studies that do not need FMUs.
"""

from __future__ import annotations

from controller_fmu.controller import MultirateController, on_output_grid
from controller_fmu.parameters import settings_from_parameters
from plant_fmu.parameters import PLANT_BUILDERS

from .loop import run_loop

__all__ = ["run_inprocess", "CorePlant", "CoreController"]


class CorePlant:
    """A plant simulator and its sensors as the loop's plant, stepped as the plant FMU steps."""

    def __init__(self, simulator, sensors, T_plant):
        self.simulator, self.sensors, self.T_plant = simulator, sensors, T_plant
        self._u = 0.0
        self._measured = sensors.measure(simulator.x)

    def set_input(self, u):
        self._u = u

    def step(self, t):
        self.simulator.advance(t + self.T_plant, self._u)
        self._measured = self.sensors.measure(self.simulator.x)

    def outputs(self):
        sim = self.simulator
        return [*sim.x.tolist(), *self._measured.tolist(), sim.u_act]


class CoreController:
    """A :class:`MultirateController` as the loop's controller, its decision on ``n_outputs``."""

    def __init__(self, controller, n_outputs):
        self.controller, self.n_outputs = controller, n_outputs
        self._y = None

    def set_measurements(self, y):
        self._y = y

    def step(self, t):
        self._decision = self.controller.decide(self._y)

    def commands(self):
        # The controller's output slots (its pulses), on the loop's n_outputs.
        return on_output_grid(self.controller.output, self.n_outputs)

    def diagnostics(self):
        d, c = self._decision, self.controller
        return [d.J, d.V, d.dV, float(d.branch), float(d.iterations),
                float(c.measurement_ok), *c.estimate.tolist()]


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
        As :func:`cosim.host.loop.run_loop`.

    Raises
    ------
    KeyError, ValueError
        A parameter the FMU would refuse, in its words.
    """
    if plant_model not in PLANT_BUILDERS:
        raise ValueError(f"plant model {plant_model!r} is not one of {', '.join(PLANT_BUILDERS)}")
    simulator, sensors = PLANT_BUILDERS[plant_model](plant_params, t0=schedule.start_time)
    controller = None
    if open_loop_u is None:
        params = {"T_y": schedule.T_y, **(controller_params or {})}
        controller = CoreController(
            MultirateController(settings_from_parameters(params, n_outputs)), n_outputs)
    return run_loop(schedule, CorePlant(simulator, sensors, schedule.T_plant), controller,
                    open_loop_u)
