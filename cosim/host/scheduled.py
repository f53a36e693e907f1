"""The closed loop with the controller by FMI 3.0 Scheduled Execution, through fmpy.

The plant is an FMI 3.0 co-simulation instance, stepped every ``T_plant`` as in
:mod:`cosim.host.fmi3`; the controller is an instance of the same FMU made through
fmpy's ``FMU3ScheduledExecution`` (``fmi3InstantiateScheduledExecution``), its
parameters set, initialized over the schedule's experiment, and then, at each
measurement instant ``t_i = startTime + i T_y``, its measurements are set and its
partition is activated (``fmi3ActivateModelPartition(decide, t_i)``: one decision), its
outputs ``U[1..n]`` read. The order of the calls is :mod:`cosim.host.loop`'s
(controller first); the activation takes the place of the controller's ``fmi3DoStep``
over ``[t_i, t_i + T_y)``, and the partition runs the model code that step runs, so a
run equals the co-simulation run bit for bit.

The FMU must have a ``<ScheduledExecution>`` element and one periodic input clock
(``<Clock causality="input">``, the controller's ``decide``); its interval, read with
``fmi3GetIntervalDecimal`` after initialization, must be the schedule's ``T_y``
(the clock has ``intervalVariability="fixed"``: it follows the parameter ``T_y``).
"""

from __future__ import annotations

import ctypes

from fmu_support.threads import limit_blas_threads

from .errors import FmuFileError, interrupts_deferred
from .fmi3 import Fmu3Instance, _Controller, _run3

__all__ = ["ScheduledInstance", "run_scheduled"]


class ScheduledInstance(Fmu3Instance):
    """One instance of an FMI 3.0 FMU through its Scheduled Execution interface.

    Parameters
    ----------
    fmu : path-like or cosim.host.fmi3.ExtractedFmu3
        An FMI 3.0 FMU with a ``<ScheduledExecution>`` element and one input clock.
    name : str
        Instance name, used in every error message.

    Raises
    ------
    cosim.host.errors.FmuFileError
        The FMU has no Scheduled Execution interface, or not exactly one input clock.
    """

    INTERFACE = "FMU3ScheduledExecution"

    def __init__(self, fmu, name):
        super().__init__(fmu, name)
        md = self.model_description
        clocks = [v for v in md.modelVariables if v.type == "Clock" and v.causality == "input"]
        problem = None
        if md.scheduledExecution is None:
            problem = "has no <ScheduledExecution> element"
        elif len(clocks) != 1:
            problem = f"has {len(clocks)} input clocks (the loop activates one)"
        if problem:
            path = getattr(fmu, "path", fmu)
            self.free()
            raise FmuFileError(f"{path} {problem}: it cannot be run by Scheduled Execution")
        self.clock = clocks[0]

    def interval(self):
        """The clock's interval [s] (``fmi3GetIntervalDecimal``)."""
        vr = (ctypes.c_uint32 * 1)(self.clock.valueReference)
        value, qualifier = (ctypes.c_double * 1)(), (ctypes.c_int * 1)()
        status = self._raw["fmi3GetIntervalDecimal"](self._slave.component, vr, 1, value,
                                                     qualifier)
        if status > 1:
            self._failed("fmi3GetIntervalDecimal", status)
        return value[0]

    def activator(self):
        """A function ``activate(t)``: ``fmi3ActivateModelPartition(clock, t)``."""
        fn, component = self._raw["fmi3ActivateModelPartition"], self._slave.component
        vr = self.clock.valueReference

        def activate(activation_time):
            self.time = activation_time
            status = fn(component, vr, activation_time)
            if status > 1:      # fmi3Warning: the partition ran; its message is in the log
                self._failed("fmi3ActivateModelPartition", status)
        return activate


class _ScheduledController(_Controller):
    def __init__(self, instance, T_y):
        super().__init__(instance, T_y)
        interval = instance.interval()
        if interval != T_y:
            raise ValueError(f"{instance.name}: its clock {instance.clock.name} ticks every "
                             f"{interval!r} s, the schedule's T_y is {T_y!r} s")
        self.step = instance.activator()


def run_scheduled(schedule, plant_fmu, controller_fmu, plant_params=None,
                  controller_params=None):
    """Run one closed loop: the plant by co-simulation, the controller by Scheduled Execution.

    Parameters
    ----------
    schedule : cosim.host.schedule.Schedule
        Rates and horizon (``master_delay`` as in :func:`cosim.host.loop.run_loop`).
    plant_fmu : path-like or cosim.host.fmi3.ExtractedFmu3
        An FMI 3.0 co-simulation FMU with the plant's interface.
    controller_fmu : path-like or cosim.host.fmi3.ExtractedFmu3
        An FMI 3.0 FMU with the controller's interface and Scheduled Execution.
    plant_params, controller_params : dict, optional
        Parameters by name, set before initialization (the controller's ``T_y`` is
        the schedule's unless given).

    Returns
    -------
    dict of ndarray
        As :func:`cosim.host.loop.run_loop`.

    Raises
    ------
    FmuCallError
        A call returned worse than fmi3Warning (the instances are freed first).
    cosim.host.errors.FmuFileError
        The controller FMU has no Scheduled Execution interface.
    ValueError
        The controller's clock does not tick every ``schedule.T_y``.
    KeyboardInterrupt
        On Ctrl-C, never inside an FMU call; the instances are freed first.
    """
    limit_blas_threads()
    with interrupts_deferred() as check:
        return _run3(schedule, plant_fmu, controller_fmu, plant_params, controller_params,
                     None, check, controller_interface=(ScheduledInstance, _ScheduledController))
