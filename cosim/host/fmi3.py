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
The elements of an FMI 3.0 array (the controller's commands ``U``, its weights
``q``) are named as the FMI 2.0 build's scalars, ``U[1]`` ... ``U[N]``
(:class:`Element`): a getter reads the whole array once (nValues = N) and hands
out the elements asked for; a set writes the whole array, the elements not given
keeping the values set before (the start values at first).

Any status worse than fmi3Warning raises :class:`~cosim.host.errors.FmuCallError`
naming the instance, the call and the time, with the FMU's messages; both
instances are terminated and freed first.

For a whole set of runs (``cosim run SCENARIO --fmi 3``), :class:`Fmu3Pair`
extracts the plant and controller FMUs once (:class:`ExtractedFmu3`) and checks
their roles as :class:`cosim.host.fmus.FmuPair` does; each run's instances are
made from the extracted files.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import tempfile
import weakref
import zipfile
from pathlib import Path

from fmu_support.threads import limit_blas_threads

from .errors import FmuCallError, FmuFileError, interrupts_deferred
from .fmus import FmuPair
from .interface import (CONTROLLER_DIAGNOSTICS, MEASUREMENTS, PLANT_OUTPUTS, array_size,
                        element_names)
from .loop import run_loop

__all__ = ["Element", "ExtractedFmu3", "Fmu3Pair", "Fmu3Instance", "run_cosim3", "FUNCTION_TYPES",
           "converted", "set_calls", "array_starts"]

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal")


def _read_fmi3_description(path):
    """fmpy's model description of an FMI 3.0 co-simulation FMU, or FmuFileError saying why not."""
    from .fmi import _read_description
    md = _read_description(path)
    if md.fmiVersion != "3.0":
        raise FmuFileError(f"{path} is an FMI {md.fmiVersion} FMU, not FMI 3.0 (--fmi 3 runs "
                           f"FMI 3.0 FMUs; without it, FMI 2.0 ones)")
    if md.coSimulation is None:
        raise FmuFileError(f"{path} is not a co-simulation FMU (it has no <CoSimulation> "
                           f"element)")
    return md


class Element:
    """A value the master names: a scalar variable, or one element ``NAME[i]`` of an array.

    Attributes
    ----------
    name : str
        ``NAME`` or ``NAME[i]``.
    variable : fmpy.model_description.ModelVariable
        The FMI 3.0 variable (the array, for an element).
    index : int or None
        0-based position in the array; None for a scalar.
    size : int
        The variable's number of values (1 for a scalar).
    """

    __slots__ = ("name", "variable", "index", "size")

    def __init__(self, name, variable, index, size):
        self.name, self.variable, self.index, self.size = name, variable, index, size

    @property
    def causality(self):
        return self.variable.causality

    @property
    def type(self):
        return self.variable.type

    @property
    def valueReference(self):
        return self.variable.valueReference


def _elements(model_description):
    """``{name: Element}`` of every value of the FMU, arrays by their elements' names."""
    out = {}
    for v in model_description.modelVariables:
        n = array_size(v)
        for i, name in enumerate(element_names(v)):
            out[name] = Element(name, v, None if n is None else i, 1 if n is None else n)
    return out


def array_starts(model_description):
    """``{array name: [start of each element]}`` of the arrays (NaN where none is declared)."""
    out = {}
    for v in model_description.modelVariables:
        n = array_size(v)
        if n is not None:
            starts = str(v.start).split() if v.start is not None else []
            out[v.name] = [float(x) for x in starts] if len(starts) == n else [math.nan] * n
    return out


class ExtractedFmu3:
    """An FMI 3.0 co-simulation FMU unpacked once, from which any number of instances are made.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file; its files are removed at :meth:`cleanup` (or when
        the object is garbage collected).

    Raises
    ------
    FileNotFoundError
        No such file.
    cosim.host.errors.FmuFileError
        Not a readable FMU, not FMI 3.0, or without co-simulation.
    """

    def __init__(self, path):
        from fmpy import extract
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"no FMU at {self.path}")
        self.model_description = _read_fmi3_description(self.path)
        #: ``{name: Element}``: the scalars and every array's elements ``NAME[i]``.
        self.variables = _elements(self.model_description)
        with interrupts_deferred():
            self._tmp = tempfile.mkdtemp(prefix=f"{self.path.stem}_fmi3_")
            self._remove = weakref.finalize(self, shutil.rmtree, self._tmp, ignore_errors=True)
        try:
            self.unzipdir = extract(str(self.path), unzipdir=self._tmp)
        except (zipfile.BadZipFile, OSError, EOFError) as exc:
            self._remove()
            raise FmuFileError(f"{self.path}: cannot extract the FMU: {exc}") from None

    @property
    def model_identifier(self):
        return self.model_description.coSimulation.modelIdentifier

    def cleanup(self):
        """Remove the extracted files; safe to call more than once."""
        self._remove()


class Fmu3Pair(FmuPair):
    """The FMI 3.0 plant and controller FMUs, extracted once for a whole set of runs.

    :class:`cosim.host.fmus.FmuPair` over FMI 3.0 FMUs (the same checks, the same
    :meth:`parameters`), for :func:`run_cosim3`.

    Parameters
    ----------
    plant, controller : path-like
        FMI 3.0 co-simulation FMUs with the plant's and the controller's interface.
    scheduled : bool
        Run the controller by Scheduled Execution (:mod:`cosim.host.scheduled`): its FMU
        must have a ``<ScheduledExecution>`` element.
    """

    extracted = ExtractedFmu3
    build_hint = "build the FMI 3.0 FMUs with python scripts/build_fmus.py --fmi 3"

    def __init__(self, plant, controller, scheduled=False):
        self.scheduled = bool(scheduled)
        super().__init__(plant, controller)

    def _check(self):
        if self.scheduled and self.controller.model_description.scheduledExecution is None:
            raise FmuFileError(f"{self.controller.path} has no <ScheduledExecution> "
                               f"element: it cannot be run by Scheduled Execution (drop "
                               f"--scheduled to step it by co-simulation)")


#: The FMI 3.0 get and set functions of each variable type (``fmi3Get<suffix>``), with the
#: ctypes type of a value (``c_<name>``): an ``Enumeration`` is read and written as Int64.
FUNCTION_TYPES = {"Float64": ("Float64", "double"), "Int32": ("Int32", "int32"),
                  "Enumeration": ("Int64", "int64"), "Boolean": ("Boolean", "bool")}


def converted(variable, values):
    """``values`` as the Python type of the variable's FMI 3.0 set function's values."""
    suffix = FUNCTION_TYPES[variable.type][0]
    convert = float if suffix == "Float64" else bool if suffix == "Boolean" else int
    return [convert(x) for x in values]


def set_calls(variables, arrays, values, instance="the FMU"):
    """The FMI 3.0 set calls that write ``values``: ``[(variable, [value, ...])]``.

    Parameters
    ----------
    variables : dict
        ``{name: Element}`` of the FMU (:attr:`ExtractedFmu3.variables`).
    arrays : dict
        ``{array name: [value of each element]}`` as last set (at first the start values);
        updated with the arrays written here.
    values : dict
        ``{name: value}``; an array's elements by ``NAME[i]``.
    instance : str
        Named in the KeyError of an unknown name.

    Returns
    -------
    list of (fmpy.model_description.ModelVariable, list)
        A scalar with its one value, in the order given; then each array once, whole: the
        elements given, the others as in ``arrays``.
    """
    calls, pending = [], {}
    for name, value in values.items():
        if name not in variables:
            raise KeyError(f"{instance} has no variable {name!r}; it has: "
                           f"{', '.join(sorted(variables))}")
        element = variables[name]
        if element.index is None:
            calls.append((element.variable, [value]))
        else:
            key = element.variable.name
            pending.setdefault(key, (element.variable, list(arrays[key])))[1][element.index] = value
    for name, (variable, elements) in pending.items():
        calls.append((variable, elements))
        arrays[name] = elements
    return calls


class Fmu3Instance:
    """One instance of an FMI 3.0 co-simulation FMU, addressed by variable names.

    Parameters
    ----------
    fmu : path-like or ExtractedFmu3
        The ``.fmu`` file (extracted into a temporary folder until :meth:`free`),
        or an FMU extracted already (its files are left in place).
    name : str
        Instance name, used in every error message.
    """

    #: The fmpy class of the interface this instance is made through (a subclass may name
    #: another: :class:`cosim.host.scheduled.ScheduledInstance`).
    INTERFACE = "FMU3Slave"

    def __init__(self, fmu, name):
        import fmpy.fmi3
        from fmpy.fmi3 import fmi3LogMessageCallback

        self.name, self.time, self.log = name, None, []
        self._own = not isinstance(fmu, ExtractedFmu3)
        if self._own:
            fmu = ExtractedFmu3(fmu)
        self._fmu = fmu
        self.model_description, self.variables = fmu.model_description, fmu.variables
        self._slave = getattr(fmpy.fmi3, self.INTERFACE)(
            guid=self.model_description.guid, unzipDirectory=fmu.unzipdir,
            modelIdentifier=fmu.model_identifier, instanceName=name)
        self._log_callback = fmi3LogMessageCallback(self._on_log)
        self._alive = False
        #: The values of each array as last set (at first its start values).
        self._arrays = array_starts(self.model_description)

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
            if self._own:
                self._fmu.cleanup()

    # -- values --------------------------------------------------------------------------
    _TYPES = {type_name: (suffix, getattr(ctypes, f"c_{c_type}"))
              for type_name, (suffix, c_type) in FUNCTION_TYPES.items()}

    def set(self, values):
        """Set variables from a ``{name: value}`` dict (each with its type's function).

        An array's elements ``NAME[i]`` are written with one call for the whole array:
        the elements given, the others as last set (their start values at first).
        """
        for variable, elements in set_calls(self.variables, self._arrays, values, self.name):
            self._set_values(variable, elements)

    def _set_values(self, variable, values):
        suffix, c_type = self._TYPES[variable.type]
        vr = (ctypes.c_uint32 * 1)(variable.valueReference)
        n = len(values)
        status = self._raw[f"fmi3Set{suffix}"](self._slave.component, vr, 1,
                                               (c_type * n)(*converted(variable, values)), n)
        if status > 1:
            self._failed(f"fmi3Set{suffix}", status)

    def _layout(self, names, type_names):
        """The value references of ``names`` (an array once) and each name's value position."""
        vrs, offset, at, positions = [], 0, {}, []
        for name in names:
            element = self._lookup(name)
            if element.type not in type_names:
                raise TypeError(f"{self.name}: {name} is a {element.type}, not "
                                f"{' or '.join(type_names)}")
            key = element.variable.name
            if key not in at:
                at[key] = offset
                vrs.append(element.valueReference)
                offset += element.size
            positions.append(at[key] + (element.index or 0))
        return vrs, offset, positions

    def getter(self, names):
        """A function returning the current values of the named variables, as floats."""
        groups = []
        for type_name, (suffix, c_type) in self._TYPES.items():
            pos = [i for i, n in enumerate(names) if self._lookup(n).type == type_name]
            if pos:
                vrs, n_values, at = self._layout([names[i] for i in pos], (type_name,))
                vr = (ctypes.c_uint32 * len(vrs))(*vrs)
                groups.append((self._raw[f"fmi3Get{suffix}"], f"fmi3Get{suffix}", vr, len(vrs),
                               (c_type * n_values)(), n_values, list(zip(pos, at))))
        component, out = self._slave.component, [0.0] * len(names)

        def get():
            for fn, call, vr, nvr, buf, n_values, where in groups:
                status = fn(component, vr, nvr, buf, n_values)
                if status:
                    self._failed(call, status)
                for i, j in where:
                    out[i] = float(buf[j])
            return list(out)
        return get

    def real_setter(self, names):
        """A function setting the named Float64 variables from a sequence of values.

        Elements of an array not among ``names`` keep the values last set through this
        instance's :meth:`set` (their start values at first).
        """
        vrs, n_values, at = self._layout(names, ("Float64",))
        vr = (ctypes.c_uint32 * len(vrs))(*vrs)
        buf = (ctypes.c_double * n_values)()
        for name in names:
            element = self._lookup(name)
            if element.index is not None:
                first = at[names.index(name)] - element.index
                buf[first:first + element.size] = self._arrays[element.variable.name]
        fn, component, nvr = self._raw["fmi3SetFloat64"], self._slave.component, len(vrs)

        def set_(values):
            for j, x in zip(at, values):
                buf[j] = x
            status = fn(component, vr, nvr, buf, n_values)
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
    plant_fmu, controller_fmu : path-like or ExtractedFmu3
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

    Raises
    ------
    FmuCallError
        As :func:`cosim.host.fmus.run_cosim`.
    KeyboardInterrupt
        On Ctrl-C, never inside an FMU call; the instances are freed first.
    """
    if (controller_fmu is None) == (open_loop_u is None):
        raise ValueError("give either a controller FMU or an open-loop input u(t)")
    limit_blas_threads()
    with interrupts_deferred() as check:
        return _run3(schedule, plant_fmu, controller_fmu, plant_params, controller_params,
                     open_loop_u, check)


def _run3(schedule, plant_fmu, controller_fmu, plant_params, controller_params, open_loop_u,
          check, controller_interface=None):
    # controller_interface: (instance class, adapter class) of the controller; default
    # co-simulation (cosim.host.scheduled passes Scheduled Execution's)
    instance_class, adapter = controller_interface or (Fmu3Instance, _Controller)
    instances = []
    try:
        check()
        plant = Fmu3Instance(plant_fmu, "plant")
        instances.append(plant)
        plant.instantiate(schedule.start_time, schedule.stop_time, plant_params)
        loop_controller = None
        if controller_fmu is not None:
            controller = instance_class(controller_fmu, "controller")
            instances.append(controller)
            controller.instantiate(schedule.start_time, schedule.stop_time,
                                   {"T_y": schedule.T_y, **(controller_params or {})})
            loop_controller = adapter(controller, schedule.T_y)
        return run_loop(schedule, _Plant(plant, schedule.T_plant), loop_controller,
                        open_loop_u, check)
    finally:
        for inst in reversed(instances):
            inst.free()
