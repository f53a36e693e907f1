"""The closed loop through FMI 3.0 co-simulation FMUs, with fmpy's ``FMU3Slave``.

The FMI 3.0 twin of :mod:`cosim.host.fmus` for the loop of
:mod:`cosim.host.loop` (the same loop, so the same order of calls): an
:class:`Fmu3Instance` is instantiated (``eventModeUsed=false``), its
parameters set, then ``fmi3EnterInitializationMode`` (with the schedule's
start and stop time: FMI 2's ``fmi2SetupExperiment``) and
``fmi3ExitInitializationMode``; in the loop it is read, written and stepped
through fmpy's ctypes functions on prebuilt argument arrays, as the FMI 2
master does. Variables are found by name, each written with the FMI 3 function
of its type (``Float64``, ``Int32``, ``Boolean``; an ``Enumeration`` as Int64).

Any status worse than fmi3Warning raises :class:`~cosim.host.errors.FmuCallError`
naming the instance, the call and the time, with the FMU's messages; both
instances are terminated and freed first.
"""

from __future__ import annotations

import ctypes
import shutil
import tempfile
from pathlib import Path

from .errors import FmuCallError
from .interface import CONTROLLER_DIAGNOSTICS, MEASUREMENTS, PLANT_OUTPUTS
from .loop import run_loop

__all__ = ["Fmu3Instance", "run_cosim3"]

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal")


class Fmu3Instance:
    """One instance of an FMI 3.0 co-simulation FMU, addressed by variable names.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file; extracted into a temporary folder until :meth:`free`.
    name : str
        Instance name, used in every error message.
    """

    def __init__(self, path, name):
        from fmpy import extract, read_model_description
        from fmpy.fmi3 import FMU3Slave, fmi3LogMessageCallback

        self.name, self.time, self.log = name, None, []
        self.model_description = read_model_description(str(path))
        if self.model_description.fmiVersion != "3.0":
            raise ValueError(f"{Path(path).name} is an FMI {self.model_description.fmiVersion} "
                             f"FMU, not FMI 3.0")
        self.variables = {v.name: v for v in self.model_description.modelVariables}
        self._dir = tempfile.mkdtemp(prefix=f"fmi3_{name}_")
        extract(str(path), self._dir)
        self._slave = FMU3Slave(guid=self.model_description.guid, unzipDirectory=self._dir,
                                modelIdentifier=self.model_description.coSimulation
                                .modelIdentifier, instanceName=name)
        self._log_callback = fmi3LogMessageCallback(self._on_log)
        self._alive = False

    def _on_log(self, environment, status, category, message):
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        self.log.append(f"[{label}] {message.decode('utf-8', 'replace') if message else ''}")

    def _failed(self, call, status):
        raise FmuCallError(self.name, call, self.time, status, list(self.log))

    @property
    def _raw(self):
        return self._slave._functions       # fmpy's ctypes functions, argument types set

    def _lookup(self, name):
        try:
            return self.variables[name]
        except KeyError:
            raise KeyError(f"{self.name} has no variable {name!r}; it has: "
                           f"{', '.join(sorted(self.variables))}") from None

    # -- life cycle ----------------------------------------------------------------------
    def instantiate(self, start_time=0.0, stop_time=None, parameters=None):
        """Instantiate, set ``parameters`` ``{name: value}``, initialize over the experiment."""
        self.time = float(start_time)
        self._slave.instantiate(loggingOn=True, logMessage=self._log_callback)
        self._alive = True
        if parameters:
            self.set(parameters)
        fn = self._raw["fmi3EnterInitializationMode"]
        status = fn(self._slave.component, False, 0.0, start_time, stop_time is not None,
                    0.0 if stop_time is None else stop_time)
        if status > 1:
            self._failed("fmi3EnterInitializationMode", status)
        status = self._raw["fmi3ExitInitializationMode"](self._slave.component)
        if status > 1:
            self._failed("fmi3ExitInitializationMode", status)

    def free(self):
        """Terminate and free the instance, unload and delete the files; safe to repeat."""
        if self._alive:
            self._alive = False
            self._raw["fmi3Terminate"](self._slave.component)
            self._raw["fmi3FreeInstance"](self._slave.component)
            self._slave.component = None
        if self._slave is not None:
            self._slave.freeLibrary()
            self._slave = None
            shutil.rmtree(self._dir, ignore_errors=True)

    # -- values --------------------------------------------------------------------------
    _TYPES = {"Float64": ("Float64", ctypes.c_double), "Int32": ("Int32", ctypes.c_int32),
              "Enumeration": ("Int64", ctypes.c_int64), "Boolean": ("Boolean", ctypes.c_bool)}

    def set(self, values):
        """Set variables from a ``{name: value}`` dict (each with its type's function)."""
        for name, value in values.items():
            var = self._lookup(name)
            suffix, c_type = self._TYPES[var.type]
            converted = float(value) if suffix == "Float64" else (
                bool(value) if suffix == "Boolean" else int(value))
            vr = (ctypes.c_uint32 * 1)(var.valueReference)
            status = self._raw[f"fmi3Set{suffix}"](self._slave.component, vr, 1,
                                                   (c_type * 1)(converted), 1)
            if status > 1:
                self._failed(f"fmi3Set{suffix}", status)

    def getter(self, names):
        """A function returning the current values of the named variables, as floats."""
        groups = []
        for type_name, (suffix, c_type) in self._TYPES.items():
            pos = [i for i, n in enumerate(names) if self._lookup(n).type == type_name]
            if pos:
                vr = (ctypes.c_uint32 * len(pos))(*[self._lookup(names[i]).valueReference
                                                    for i in pos])
                groups.append((self._raw[f"fmi3Get{suffix}"], f"fmi3Get{suffix}", vr, len(pos),
                               (c_type * len(pos))(), pos))
        component, out = self._slave.component, [0.0] * len(names)

        def get():
            for fn, call, vr, n, buf, pos in groups:
                status = fn(component, vr, n, buf, n)
                if status:
                    self._failed(call, status)
                for i, v in zip(pos, buf[:]):
                    out[i] = float(v)
            return list(out)
        return get

    def real_setter(self, names):
        """A function setting the named Float64 variables from a sequence of values."""
        n = len(names)
        vr = (ctypes.c_uint32 * n)(*[self._lookup(x).valueReference for x in names])
        buf = (ctypes.c_double * n)()
        fn, component = self._raw["fmi3SetFloat64"], self._slave.component

        def set_(values):
            buf[:] = values
            status = fn(component, vr, n, buf, n)
            if status:
                self._failed("fmi3SetFloat64", status)
        return set_

    def stepper(self, step_size):
        """A function ``step(current_time)``: one fmi3DoStep by ``step_size`` [s]."""
        fn, component = self._raw["fmi3DoStep"], self._slave.component
        flags = [ctypes.c_bool() for _ in range(3)]
        last = ctypes.c_double()
        refs = [ctypes.byref(f) for f in flags] + [ctypes.byref(last)]

        def step(current_time):
            self.time = current_time
            status = fn(component, current_time, step_size, True, *refs)
            if status > 1:      # fmi3Warning: the step was taken; its message is in the log
                self._failed("fmi3DoStep", status)
            self.time = current_time + step_size
        return step


class _Plant:
    def __init__(self, instance, T_plant):
        setter = instance.real_setter(["u"])
        self.set_input = lambda u: setter((u,))
        self.step = instance.stepper(T_plant)
        self.outputs = instance.getter(PLANT_OUTPUTS)


class _Controller:
    def __init__(self, instance, T_y):
        n = 0
        while f"U[{n + 1}]" in instance.variables:
            n += 1
        if n == 0:
            raise ValueError(f"{instance.name} has no outputs U[1], U[2], ...: not a controller")
        self.n_outputs = n
        self.set_measurements = instance.real_setter(MEASUREMENTS)
        self.step = instance.stepper(T_y)
        self.commands = instance.getter([f"U[{j}]" for j in range(1, n + 1)])
        self.diagnostics = instance.getter(CONTROLLER_DIAGNOSTICS)


def run_cosim3(schedule, plant_fmu, controller_fmu=None, plant_params=None,
               controller_params=None, open_loop_u=None):
    """Run one co-simulation of FMI 3.0 FMUs: :func:`cosim.host.fmus.run_cosim`'s loop.

    Parameters
    ----------
    schedule : cosim.host.schedule.Schedule
        Rates and horizon.
    plant_fmu, controller_fmu : path-like
        FMI 3.0 FMUs with the plant's and the controller's interface; omit the
        controller for an open-loop run.
    plant_params, controller_params : dict, optional
        Parameters by name, set before initialization (the controller's ``T_y`` is
        the schedule's unless given).
    open_loop_u : callable, optional
        ``u(t)`` [kg/s] when there is no controller.

    Returns
    -------
    dict of ndarray
        As :func:`cosim.host.loop.run_loop`.
    """
    if (controller_fmu is None) == (open_loop_u is None):
        raise ValueError("give either a controller FMU or an open-loop input u(t)")
    instances = []
    try:
        plant = Fmu3Instance(plant_fmu, "plant")
        instances.append(plant)
        plant.instantiate(schedule.start_time, schedule.stop_time, plant_params)
        loop_controller = None
        if controller_fmu is not None:
            controller = Fmu3Instance(controller_fmu, "controller")
            instances.append(controller)
            controller.instantiate(schedule.start_time, schedule.stop_time,
                                   {"T_y": schedule.T_y, **(controller_params or {})})
            loop_controller = _Controller(controller, schedule.T_y)
        return run_loop(schedule, _Plant(plant, schedule.T_plant), loop_controller,
                        open_loop_u)
    finally:
        for inst in reversed(instances):
            inst.free()
