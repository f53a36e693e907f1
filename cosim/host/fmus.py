"""The closed loop through FMUs with fmpy: adapters of FMU instances to the loop, FMU pairs.

:func:`run_cosim` instantiates the plant (and the controller), adapts both
to the loop's protocol (:mod:`cosim.host.loop`) with fmpy's raw ctypes calls
on prebuilt argument arrays (:class:`cosim.host.fmi.FmuInstance`'s fast
path), runs the loop and frees both instances.

A Ctrl-C during a run is held back while FMU code runs and raised as
KeyboardInterrupt from the loop (at the next measurement instant), after
both instances are freed; the process's BLAS is limited to one thread
(:mod:`fmu_support.threads`).
"""

from __future__ import annotations

from pathlib import Path

from fmu_support.threads import limit_blas_threads

from .fmi import ExtractedFmu, FmuInstance, interrupts_deferred
from .interface import (CONTROLLER_DIAGNOSTICS, MEASUREMENTS, PLANT_OUTPUTS, check_roles,
                        controller_outputs, parameter_starts)
from .loop import run_loop

__all__ = ["run_cosim", "FmuPair", "FmuPlant", "FmuController"]


class FmuPlant:
    """A plant FMU instance as the loop's plant: ``u`` in, :data:`PLANT_OUTPUTS` out."""

    def __init__(self, instance, T_plant):
        self.set_input = instance.scalar_setter("u")
        self.step = instance.stepper(T_plant)
        self.outputs = instance.getter(PLANT_OUTPUTS)


class FmuController:
    """A controller FMU instance as the loop's controller: measurements in, ``U[1..n]`` out."""

    def __init__(self, instance, T_y, n_outputs):
        self.n_outputs = n_outputs
        self.set_measurements = instance.real_setter(MEASUREMENTS)
        self.step = instance.stepper(T_y)
        self.commands = instance.getter([f"U[{j}]" for j in range(1, n_outputs + 1)])
        self.diagnostics = instance.getter(CONTROLLER_DIAGNOSTICS)


def run_cosim(schedule, plant_fmu, controller_fmu=None, plant_params=None, controller_params=None,
              open_loop_u=None, instances=None):
    """Run one co-simulation through fmpy.

    Parameters
    ----------
    schedule : Schedule
        Rates and horizon.
    plant_fmu : ExtractedFmu
        Any FMU with the plant interface (input ``u``, outputs of
        :data:`~cosim.host.interface.PLANT_OUTPUTS`).
    controller_fmu : ExtractedFmu, optional
        Any FMU with the controller interface; omit for an open-loop run.
    plant_params, controller_params : dict, optional
        Parameters by name, set before initialization.
    open_loop_u : callable, optional
        ``u(t)`` [kg/s] when there is no controller.
    instances : list, optional
        If given, the :class:`~cosim.host.fmi.FmuInstance` objects are appended
        (for tests that inspect the calls made).

    Returns
    -------
    dict of ndarray
        As :func:`cosim.host.loop.run_loop`: one value per plant communication
        point, ``time`` first.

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
        loop_controller = None
        if controller is not None:
            params = {"T_y": schedule.T_y, **(controller_params or {})}
            controller.instantiate(schedule.start_time, schedule.stop_time, params)
            loop_controller = FmuController(controller, schedule.T_y,
                                            controller_outputs(controller_fmu))
        return run_loop(schedule, FmuPlant(plant, schedule.T_plant), loop_controller,
                        open_loop_u, check)
    finally:
        for inst in (controller, plant):
            if inst is not None:
                inst.free()


class FmuPair:
    """The plant and controller FMUs, extracted once for a whole set of runs.

    Parameters
    ----------
    plant, controller : path-like
        Any FMU pair with the plant's and the controller's interface (the
        variables the master connects).

    Raises
    ------
    FileNotFoundError
        A file does not exist.
    cosim.host.fmi.FmuFileError
        A file is not a readable FMU.
    ValueError
        An FMU lacks the variables of its role (e.g. the two are swapped).
    """

    #: The class that extracts one FMU, and how to build a missing one (FMI 2.0 here;
    #: :class:`cosim.host.fmi3.Fmu3Pair` sets its own).
    extracted = ExtractedFmu
    build_hint = "build the FMUs with python scripts/build_fmus.py"

    def __init__(self, plant, controller):
        for role, path in (("plant", plant), ("controller", controller)):
            if not Path(path).is_file():
                raise FileNotFoundError(f"no {role} FMU at {path}; {self.build_hint}")
        self.plant = self.controller = None
        try:
            self.plant = self.extracted(plant)
            self.controller = self.extracted(controller)
            check_roles(self.plant, self.controller)
            self._check()
        except BaseException:
            self.close()
            raise

    def _check(self):
        """More checks of the two extracted FMUs (a subclass's); raise to refuse them."""

    def close(self):
        """Unload both FMUs and remove their extracted files; safe to call more than once."""
        for fmu in (self.plant, self.controller):
            if fmu is not None:
                fmu.cleanup()

    def parameters(self, role):
        """``{name: start value}`` of the parameters of the ``"plant"`` or ``"controller"`` FMU."""
        return parameter_starts(getattr(self, role).model_description)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
