"""Thin, name-based wrapper around fmpy's FMI 2.0 co-simulation API.

One :class:`FmuInstance` per FMU instance: value references are looked up by
variable name from modelDescription.xml, log messages are collected, and a
failed call raises :class:`FmuCallError` naming the FMU instance, the FMI
call, the simulation time and the FMU's log. In the master loop's fast path
(``do_step``, :meth:`FmuInstance.stepper`, :meth:`FmuInstance.getter`,
:meth:`FmuInstance.real_setter`, :meth:`FmuInstance.scalar_setter`: fmpy's raw
ctypes functions with prebuilt argument arrays)
any status other than OK fails; elsewhere, as in fmpy, worse than warning.
The error's text is one line with the FMU's own message (pythonfmu's
wrapping of the FMU's Python exception removed); a Ctrl-C that surfaced
inside an FMU is raised as KeyboardInterrupt, never as an FMU failure.
A file that is not an FMU raises :class:`FmuFileError` naming it, and the
extracted files are removed even if :meth:`ExtractedFmu.cleanup` is never
called.
"""

from __future__ import annotations

import ctypes
import itertools
import shutil
import tempfile
import weakref
import zipfile
from collections import Counter
from pathlib import Path

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2Boolean, fmi2CallbackAllocateMemoryTYPE,
                       fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                       fmi2Integer, fmi2Real, fmi2True, fmi2ValueReference)

# Defined apart (no fmpy there), for callers that only catch them; re-exported here.
from .errors import _STATUS, FmuCallError, FmuFileError, fmu_message, interrupts_deferred

__all__ = ["FmuCallError", "FmuFileError", "ExtractedFmu", "FmuInstance", "fmu_message",
           "interrupts_deferred"]

# fmpy's native logger proxy (which formats the printf-style messages) keeps a
# single Python logger for all FMUs, so every instance gets the same logger and
# a componentEnvironment token that routes the message to its own log.
_LOG_TARGETS = weakref.WeakValueDictionary()
_TOKENS = itertools.count(1)


def _route_log(env, instance, status, category, message):
    target = _LOG_TARGETS.get(env)
    if target is not None:
        target._on_log(status, message)


_LOGGER = fmi2CallbackLoggerTYPE(_route_log)


def _interrupted(log):
    # A Ctrl-C that surfaced inside the FMU's Python code: pythonfmu turns it
    # into fmi2Fatal with the exception's repr in the log.
    return any("KeyboardInterrupt" in m for m in log[-3:])


class ExtractedFmu:
    """An FMU unpacked once, from which any number of instances are made.

    Parameters
    ----------
    path : path-like
        The ``.fmu`` file.
    """

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"no FMU at {self.path}")
        self.model_description = _read_description(self.path)
        if self.model_description.fmiVersion != "2.0":
            raise FmuFileError(f"{self.path} is an FMI {self.model_description.fmiVersion} FMU, "
                               f"not FMI 2.0 (cosim run --fmi 3 runs FMI 3.0 FMUs)")
        if self.model_description.coSimulation is None:
            raise FmuFileError(f"{self.path} is not a co-simulation FMU (it has no "
                               f"<CoSimulation> element)")
        self._loaded = []           # every library loaded for this FMU, to unload at cleanup
        self._remove = lambda: None
        try:
            # A Ctrl-C between creating the folder and registering its removal, or inside
            # tempfile's probe of the temp folder, would leave files behind: hold it back.
            with interrupts_deferred():
                self._tmp = tempfile.mkdtemp(prefix=f"{self.path.stem}_")
                # Removes the extracted files even if cleanup() is never called (at garbage
                # collection or interpreter exit), and at once if extracting fails.
                self._remove = weakref.finalize(self, shutil.rmtree, self._tmp,
                                                ignore_errors=True)
                self.unzipdir = extract(str(self.path), unzipdir=self._tmp)
        except BaseException as exc:
            self._remove()
            if isinstance(exc, (zipfile.BadZipFile, OSError, EOFError)):
                raise FmuFileError(f"{self.path}: cannot extract the FMU: {exc}") from None
            raise
        self.variables = {v.name: v for v in self.model_description.modelVariables}
        # Loaded libraries of freed instances, reused by the next instance: fmpy
        # loads a library and inspects all its functions per instance (milliseconds).
        self._idle = []
        self._instances = weakref.WeakSet()

    @property
    def model_identifier(self):
        return self.model_description.coSimulation.modelIdentifier

    def _take_library(self, instance_name):
        if self._idle:
            slave = self._idle.pop()
            slave.instanceName = instance_name
            return slave
        md = self.model_description
        slave = FMU2Slave(guid=md.guid, unzipDirectory=self.unzipdir,
                          modelIdentifier=self.model_identifier, instanceName=instance_name)
        self._loaded.append(slave)
        return slave

    def _return_library(self, slave):
        self._idle.append(slave)

    def cleanup(self):
        """Free any instance still alive, unload the libraries, remove the extracted files.

        Safe to call more than once. Instances that returned fmi2Fatal are not
        called again (the FMI rule); only their library is unloaded.
        """
        with interrupts_deferred():      # freeing runs the FMU's code; finish it first
            for inst in list(self._instances):
                inst.free()
            self._idle.clear()
            while self._loaded:
                self._loaded.pop().freeLibrary()
            self._remove()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.cleanup()


def _read_description(path):
    try:
        return read_model_description(str(path))
    except zipfile.BadZipFile:
        raise FmuFileError(f"{path} is not an FMU: not a zip archive (corrupt or "
                           f"truncated file?)") from None
    except KeyError:
        raise FmuFileError(f"{path} is not an FMU: the archive has no "
                           f"modelDescription.xml") from None
    except Exception as exc:  # fmpy raises plain Exceptions and lxml errors for bad XML
        text = " ".join(str(exc).split())
        raise FmuFileError(f"{path} has an unreadable modelDescription.xml: {text}") from None


class FmuInstance:
    """One instance of an FMI 2.0 co-simulation FMU, addressed by variable names.

    Parameters
    ----------
    fmu : ExtractedFmu
        The unpacked FMU.
    name : str
        Instance name, used in every error message.
    """

    def __init__(self, fmu, name):
        self.fmu = fmu
        self.name = name
        self.log = []
        self.time = None
        self._step_counts = {}          # {communicationStepSize: [number of doStep calls]}
        self._alive = False
        self._fresh = True
        self._slave = fmu._take_library(name)
        fmu._instances.add(self)
        # fmpy's default logger only prints; keep the messages for error reports.
        token = next(_TOKENS)
        _LOG_TARGETS[token] = self
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = _LOGGER
        self._callbacks.componentEnvironment = token
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy  # formats printf-style messages
            addLoggerProxy(ctypes.byref(self._callbacks))
        except Exception:  # pragma: no cover - proxy missing on exotic platforms
            pass

    @property
    def step_sizes(self):
        """``Counter({communicationStepSize [s]: number of accepted doStep calls})``."""
        return Counter({h: n[0] for h, n in self._step_counts.items() if n[0]})

    def _on_log(self, status, message):
        text = message.decode("utf-8", "replace") if message else ""
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        self.log.append(f"[{label}] {text}")

    def _call(self, call, fn, *args):
        try:
            return fn(*args)
        except FMICallException as exc:
            if exc.status >= 4:
                # After fmi2Fatal the FMI standard allows no further call.
                self._alive = False
            if _interrupted(self.log):
                raise KeyboardInterrupt from None
            raise FmuCallError(self.name, call, self.time, exc.status, list(self.log)) from None

    # -- life cycle -----------------------------------------------------------------
    def instantiate(self, start_time=0.0, stop_time=None, parameters=None, logging_on=True):
        """Instantiate, set parameters, and initialize.

        Parameters
        ----------
        start_time, stop_time : float
            Experiment interval [s]; ``stop_time`` None leaves it open.
        parameters : dict, optional
            ``{name: value}`` set before initialization.
        logging_on : bool
            pythonfmu forwards log messages only with logging on.
        """
        self.time = float(start_time)
        try:
            self._slave.instantiate(loggingOn=logging_on, callbacks=self._callbacks)
        except Exception:
            self._fresh = False
            if _interrupted(self.log):
                raise KeyboardInterrupt from None
            raise FmuCallError(self.name, "fmi2Instantiate", self.time, 4, list(self.log)) from None
        self._fresh = False
        self._alive = True
        self.setup(start_time, stop_time, parameters)

    def free(self):
        """Terminate and free the instance; safe to call more than once."""
        if self._fresh:                     # never instantiated: the library is reusable
            self._fresh = False
            self.fmu._return_library(self._slave)
        if self._alive:
            self._alive = False
            try:
                self._slave.terminate()
            except FMICallException:
                pass  # the instance is freed anyway
            self._slave.fmi2FreeInstance(self._slave.component)
            self._slave.component = None
            self.fmu._return_library(self._slave)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.free()

    # -- values ------------------------------------------------------------------------
    def _lookup(self, name):
        try:
            return self.fmu.variables[name]
        except KeyError:
            known = ", ".join(sorted(self.fmu.variables))
            raise KeyError(f"{self.name} has no variable {name!r}; it has: {known}") from None

    def value_references(self, names):
        """Value references of the named variables, in order."""
        return [self._lookup(n).valueReference for n in names]

    def set(self, values):
        """Set variables from a ``{name: value}`` dict (any FMI type)."""
        groups = {}
        for name, value in values.items():
            var = self._lookup(name)
            groups.setdefault(var.type, ([], []))
            groups[var.type][0].append(var.valueReference)
            groups[var.type][1].append(value)
        setters = {"Real": self._slave.setReal, "Integer": self._slave.setInteger,
                   "Boolean": self._slave.setBoolean, "String": self._slave.setString}
        for type_name, (vrs, vals) in groups.items():
            if type_name == "Integer":
                vals = [int(v) for v in vals]
            elif type_name == "Boolean":
                vals = [bool(v) for v in vals]
            self._call(f"fmi2Set{type_name}", setters[type_name], vrs, vals)

    def get_real(self, vrs):
        """Get Reals by value reference."""
        return self._call("fmi2GetReal", self._slave.getReal, vrs)

    def get(self, names):
        """Values of the named variables, as a list in order."""
        out = []
        getters = {"Real": self._slave.getReal, "Integer": self._slave.getInteger,
                   "Boolean": self._slave.getBoolean, "String": self._slave.getString}
        for name in names:
            var = self._lookup(name)
            out.extend(self._call(f"fmi2Get{var.type}", getters[var.type], [var.valueReference]))
        return out

    def do_step(self, current_time, step_size):
        """One communication step from ``current_time`` [s] by ``step_size`` [s].

        A status worse than fmi2Warning stops the run (raises :class:`FmuCallError`).
        """
        self.time = current_time
        status = self._raw["fmi2DoStep"](self._slave.component, current_time, step_size, fmi2True)
        if status > 1:      # fmi2Warning: the step was taken; its message is in the log
            self._failed("fmi2DoStep", status)
        self._step_counts.setdefault(step_size, [0])[0] += 1
        self.time = current_time + step_size

    def stepper(self, step_size):
        """A function ``step(current_time)``: :meth:`do_step` by a fixed ``step_size`` [s].

        The master's fast path: the ctypes function, the component and the
        step are bound once.
        """
        fn, component = self._raw["fmi2DoStep"], self._slave.component
        count = self._step_counts.setdefault(step_size, [0])

        def step(current_time):
            self.time = current_time
            status = fn(component, current_time, step_size, fmi2True)
            if status > 1:  # fmi2Warning: the step was taken; its message is in the log
                self._failed("fmi2DoStep", status)
            count[0] += 1
            self.time = current_time + step_size
        return step

    # -- saved states and reset ------------------------------------------------------------
    def get_state(self):
        """fmi2GetFMUstate: an opaque snapshot (free it with :meth:`free_state`)."""
        return self._call("fmi2GetFMUstate", self._slave.getFMUstate)

    def set_state(self, state):
        """fmi2SetFMUstate: go back to a snapshot."""
        self._call("fmi2SetFMUstate", self._slave.setFMUstate, state)

    def free_state(self, state):
        """fmi2FreeFMUstate."""
        self._call("fmi2FreeFMUstate", self._slave.freeFMUstate, state)

    def serialize_state(self, state):
        """fmi2SerializeFMUstate: the snapshot as bytes."""
        return bytes(self._call("fmi2SerializeFMUstate", self._slave.serializeFMUstate, state))

    def deserialize_state(self, data):
        """fmi2DeSerializeFMUstate: a snapshot from bytes (of this FMU)."""
        return self._call("fmi2DeSerializeFMUstate", self._slave.deSerializeFMUstate, data)

    def reset(self):
        """fmi2Reset: back to the state right after instantiation."""
        self._call("fmi2Reset", self._slave.reset)

    def setup(self, start_time=0.0, stop_time=None, parameters=None):
        """After :meth:`reset`: setupExperiment, parameters, initialization."""
        self.time = float(start_time)
        self._call("fmi2SetupExperiment", self._slave.setupExperiment, None, start_time, stop_time)
        if parameters:
            self.set(parameters)
        self._call("fmi2EnterInitializationMode", self._slave.enterInitializationMode)
        self._call("fmi2ExitInitializationMode", self._slave.exitInitializationMode)

    # -- the master loop's fast path: fixed variable lists, preallocated buffers ---------------
    @property
    def _raw(self):
        return self._slave._functions      # fmpy's ctypes functions, argument types set

    def _failed(self, call, status):
        if status >= 4:
            self._alive = False
        if _interrupted(self.log):
            raise KeyboardInterrupt
        raise FmuCallError(self.name, call, self.time, status, list(self.log))

    def getter(self, names):
        """A function returning the current values of the named variables, as floats.

        Variables may be of any numeric type; each type is read with one call.
        """
        ctypes_of = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}
        groups = []
        for type_name, c_type in ctypes_of.items():
            pos = [i for i, n in enumerate(names) if self._lookup(n).type == type_name]
            if pos:
                vr = (fmi2ValueReference * len(pos))(*self.value_references([names[i] for i in pos]))
                groups.append((self._raw[f"fmi2Get{type_name}"], f"fmi2Get{type_name}", vr,
                               len(pos), (c_type * len(pos))(), pos))
        component = self._slave.component
        out = [0.0] * len(names)
        if len(groups) == 1 and groups[0][0] is self._raw["fmi2GetReal"] \
                and groups[0][5] == list(range(len(names))):
            fn, call, vr, n, buf, _ = groups[0]

            def get_reals():
                status = fn(component, vr, n, buf)
                if status:
                    self._failed(call, status)
                return buf[:]            # a c_double array slices to a list of floats
            return get_reals

        def get():
            for fn, call, vr, n, buf, pos in groups:
                status = fn(component, vr, n, buf)
                if status:
                    self._failed(call, status)
                for i, v in zip(pos, buf[:]):     # slicing: one conversion of the array
                    out[i] = float(v)
            return list(out)
        return get

    def real_setter(self, names):
        """A function setting the named Reals from a sequence of values."""
        n = len(names)
        vr = (fmi2ValueReference * n)(*self.value_references(names))
        buf = (fmi2Real * n)()
        fn, component = self._raw["fmi2SetReal"], self._slave.component

        def set_(values):
            buf[:] = values
            status = fn(component, vr, n, buf)
            if status:
                self._failed("fmi2SetReal", status)
        return set_

    def scalar_setter(self, name):
        """A function ``set_(value)`` setting the one Real ``name``."""
        vr = (fmi2ValueReference * 1)(*self.value_references([name]))
        buf = (fmi2Real * 1)()
        fn, component = self._raw["fmi2SetReal"], self._slave.component

        def set_(value):
            buf[0] = value
            status = fn(component, vr, 1, buf)
            if status:
                self._failed("fmi2SetReal", status)
        return set_

