"""FMI 2.0 co-simulation state machine and error handling, shared by the FMUs.

The FMU classes derive from :class:`GuardedSlave` and only provide their
variable table and three hooks (``setup``, ``step``, and optionally the saved
state); everything about the FMI call sequence lives here once.

What pythonfmu's C layer does with a Python exception (pythonfmu 0.7.0,
``PySlaveInstance::handle_py_exception``): it logs the exception, returns
``fmi2Fatal`` and *drops one reference* to the slave instance, its class and
its log queue, although it keeps using them and drops them again in
``fmi2FreeInstance``. The next call after an exception then runs on a freed
object and crashes the host (seen: a segmentation fault in fmpy). So every
method the C layer calls goes through :func:`fmi_call`, which

- turns ``do_step`` refusals into ``False`` (``fmi2Discard``, the instance
  stays at the last good communication point), and
- for any other refused call gives the C layer the references it is about
  to drop and raises an exception whose text names what was wrong: the caller
  sees ``fmi2Fatal`` with that text in the log, and the instance stays alive
  and unchanged, so the host does not crash whatever it calls next.

Only the pythonfmu binary drops those references, so the compensation is only
made when the C layer created the instance (it passes a ``logger`` argument).
"""

from __future__ import annotations

import ctypes
import functools
import json
import math
import numbers

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

from .model_description import model_description_element

__all__ = ["GuardedSlave", "FmuUsageError", "StepRefused", "fmi_call", "time_tolerance"]


class FmuUsageError(ValueError):
    """An FMI call that is not allowed in the current state or with these values."""


class StepRefused(ValueError):
    """``do_step`` cannot advance; the instance stays at the current time."""


def time_tolerance(t):
    """Tolerance [s] for comparing communication points near time ``t`` [s]."""
    return 1e-9 * max(1.0, abs(t))


def _keep_alive_for_host(slave):
    # pythonfmu's handle_py_exception decrefs these three objects once more
    # than it increfed them; give it the references it will drop.
    for obj in (type(slave), slave, slave.log_queue):
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))


def fmi_call(method):
    """Decorate a method that pythonfmu's C layer calls (see module docs)."""

    @functools.wraps(method)
    def wrapper(self, *args):
        try:
            return method(self, *args)
        except Exception as exc:  # every exception: the host must not crash
            if isinstance(exc, StepRefused) and method.__name__ == "do_step":
                self.log(f"doStep refused: {exc}", Fmi2Status.error)
                return False
            text = f"{method.__name__}: " + (str(exc) if isinstance(exc, ValueError) else repr(exc))
            if not self._hosted:
                self.log(text, Fmi2Status.error)
                raise FmuUsageError(text) from None
            # pythonfmu flushes the log queue into the host's logger callback while the
            # exception is still pending, which runs Python code with an exception set
            # (it loses the exception, and can corrupt memory). So the queue is emptied
            # here and its messages travel in the exception, which pythonfmu logs as
            # fmi2Fatal; the text is a printf format there, hence the doubled '%'.
            queued = [m.msg for m in self.log_queue]
            self.log_queue.clear()
            _keep_alive_for_host(self)
            raise FmuUsageError(" | ".join(queued + [text.replace("%", "%%")])) from None

    return wrapper


#: Tag of the saved-state format; a state with another tag is refused.
STATE_FORMAT = "multirate-mpc-fmu/state/1"

# FMI 2.0 co-simulation states (FMI 2.0.4 spec, Sec. 4.2.4), as used here.
INSTANTIATED = "instantiated"
INITIALIZATION = "initialization mode"
STEP = "step mode"
TERMINATED = "terminated"


class GuardedSlave(Fmi2Slave):
    """Base of the project's FMUs: variables, FMI state machine, error policy.

    Subclasses set the class attributes and implement :meth:`setup` and
    :meth:`step`.

    Class attributes
    ----------------
    VARIABLES : tuple of fmu_support.variables.Variable
        All variables; the value reference is the index in this tuple.
    MODEL_DESCRIPTION : str
    MODEL_VERSION : str
    DEFAULT_EXPERIMENT : dict
        ``startTime``, ``stopTime``, ``stepSize`` [s].
    CAN_GET_AND_SET_STATE : bool
        Whether the subclass implements :meth:`core_state` and
        :meth:`restore_core_state` (fmi2Get/SetFMUstate and serialization).
    """

    VARIABLES = ()
    MODEL_DESCRIPTION = ""
    MODEL_VERSION = "0.1.0"
    DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 1.0, "stepSize": 0.001}
    CAN_GET_AND_SET_STATE = False

    log_categories = {
        "logStatusWarning": "Warnings: the call succeeded, but something needs attention.",
        "logStatusDiscard": "A step that was refused.",
        "logStatusError": "Errors: the call was refused; the message says why.",
        "logStatusFatal": "Fatal errors.",
        "logAll": "Everything.",
    }

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        # Per-class lookup tables, so that the hot path (get/set/doStep) is a few
        # set and list operations.
        cls.VR = {v.name: vr for vr, v in enumerate(cls.VARIABLES)}
        cls._OF_TYPE = {t: frozenset(vr for vr, v in enumerate(cls.VARIABLES) if v.type == t)
                        for t in ("Real", "Integer", "Boolean")}
        cls._PLAIN_INPUTS = frozenset(
            vr for vr, v in enumerate(cls.VARIABLES)
            if v.type == "Real" and v.causality == "input" and v.check is None)
        cls._NONFINITE_OK = frozenset(vr for vr, v in enumerate(cls.VARIABLES)
                                      if v.type == "Real" and v.causality == "input"
                                      and v.allow_nonfinite)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._hosted = "logger" in kwargs
        # Current value of every variable, indexed by value reference.
        self._v = [v.start if v.settable else (0.0 if v.type == "Real" else
                                                False if v.type == "Boolean" else 0)
                   for v in self.VARIABLES]
        self.fmi_state = INSTANTIATED
        self.core_ready = False           # whether setup() has built the numerical core
        self.start_time = 0.0
        self.stop_time = None
        self.time = 0.0

    def parameters(self):
        """``{name: value}`` of every parameter and input, as set now."""
        return {v.name: self._v[vr] for vr, v in enumerate(self.VARIABLES) if v.settable}

    def log(self, msg, status=Fmi2Status.ok, category=None, debug=None):
        """Queue a log message; '%' is doubled, FMI log messages are printf formats."""
        super().log(str(msg).replace("%", "%%"), status, category)

    # -- model description ----------------------------------------------------
    @classmethod
    def variable_index(cls):
        """``{name: value reference}`` of all variables."""
        return dict(cls.VR)

    def to_xml(self, model_options=None):
        """modelDescription.xml (called by pythonfmu's builder)."""
        from pythonfmu import __version__ as pythonfmu_version
        return model_description_element(
            model_name=type(self).__name__,
            description=self.MODEL_DESCRIPTION,
            variables=self.VARIABLES,
            version=self.MODEL_VERSION,
            generation_tool=f"multirate-mpc-fmu build_fmus.py with PythonFMU {pythonfmu_version}",
            default_experiment=self.DEFAULT_EXPERIMENT,
            log_categories=self.log_categories,
            can_get_and_set_state=self.CAN_GET_AND_SET_STATE,
        )

    # -- hooks for subclasses ----------------------------------------------------
    def setup(self):
        """Check the parameters and build the numerical core.

        Called once when initialization mode is left. Raise ``ValueError``
        naming the parameter that is wrong. Must set the initial outputs.
        """
        raise NotImplementedError

    def step(self, current_time, step_size):
        """Advance from ``current_time`` by ``step_size`` [s] and set the outputs.

        Raise :class:`StepRefused` to refuse the step without changing anything.
        """
        raise NotImplementedError

    # -- FMI calls -----------------------------------------------------------------
    def _require_state(self, call, *allowed):
        if self.fmi_state not in allowed:
            raise FmuUsageError(f"{call} is not allowed in {self.fmi_state} "
                                f"(allowed in: {', '.join(allowed)})")

    @fmi_call
    def setup_experiment(self, start_time, stop_time, tolerance):
        self._require_state("fmi2SetupExperiment", INSTANTIATED)
        if not math.isfinite(start_time):
            raise FmuUsageError(f"startTime = {start_time!r} s is not finite")
        if stop_time is not None and not stop_time >= start_time:
            raise FmuUsageError(f"stopTime = {stop_time!r} s is before startTime = {start_time!r} s")
        self.start_time = float(start_time)
        self.stop_time = None if stop_time is None else float(stop_time)
        self.time = self.start_time

    @fmi_call
    def enter_initialization_mode(self):
        self._require_state("fmi2EnterInitializationMode", INSTANTIATED)
        self.fmi_state = INITIALIZATION

    @fmi_call
    def exit_initialization_mode(self):
        self._require_state("fmi2ExitInitializationMode", INITIALIZATION)
        self.time = self.start_time
        self.setup()
        self.core_ready = True
        self.fmi_state = STEP

    @fmi_call
    def do_step(self, current_time, step_size):
        if self.fmi_state != STEP:
            raise StepRefused(f"fmi2DoStep is not allowed in {self.fmi_state} (only in {STEP})")
        if not (step_size > 0 and step_size - step_size == 0):
            raise StepRefused(f"communicationStepSize = {step_size!r} s must be > 0")
        now = self.time
        if not abs(current_time - now) <= 1e-9 * max(1.0, abs(now)):   # time_tolerance(now)
            raise StepRefused(f"currentCommunicationPoint = {current_time!r} s, expected "
                              f"{now!r} s (the end of the last step)")
        end = current_time + step_size
        stop = self.stop_time
        if stop is not None and end > stop + 1e-9 * max(1.0, abs(stop)):
            raise StepRefused(f"step to {end!r} s goes past stopTime = {stop!r} s")
        self.step(current_time, step_size)
        self.time = end
        return True

    @fmi_call
    def terminate(self):
        self._require_state("fmi2Terminate", INITIALIZATION, STEP)
        self.fmi_state = TERMINATED

    # -- getters and setters --------------------------------------------------------
    def _variable(self, vr, type_name, call):
        if not isinstance(vr, numbers.Integral) or not 0 <= vr < len(self.VARIABLES):
            raise FmuUsageError(f"{call}: no variable with valueReference {vr!r}")
        var = self.VARIABLES[vr]
        if var.type != type_name:
            raise FmuUsageError(f"{call}: valueReference {vr} is {var.name}, of type {var.type}, "
                                f"not {type_name}")
        return var

    def _get(self, vrs, type_name, call):
        if not self._OF_TYPE[type_name].issuperset(vrs):
            for vr in vrs:
                self._variable(vr, type_name, call)   # raises, naming the culprit
        v = self._v
        return [v[vr] for vr in vrs]

    def _set(self, vrs, values, type_name, call):
        if len(vrs) != len(values):
            raise FmuUsageError(f"{call}: {len(vrs)} value references but {len(values)} values")
        if self.fmi_state == STEP and self._PLAIN_INPUTS.issuperset(vrs):
            # The master's per-step inputs: only the finiteness check applies.
            checked = [float(x) for x in values]
            if all(x - x == 0.0 for x in checked) or self._NONFINITE_OK.issuperset(vrs):
                for vr, x in zip(vrs, checked):
                    self._v[vr] = x
                return
        self._require_state(call, INSTANTIATED, INITIALIZATION, STEP)
        checked = []
        for vr, value in zip(vrs, values):
            var = self._variable(vr, type_name, call)
            if not var.settable:
                raise FmuUsageError(f"{call}: {var.name} is an {var.causality} and cannot be set")
            if self.fmi_state == STEP and var.causality == "parameter" and var.variability != "tunable":
                raise FmuUsageError(f"{call}: {var.name} is a fixed parameter; set it before "
                                    f"fmi2ExitInitializationMode")
            try:
                checked.append((vr, var.coerce(value)))
            except (TypeError, ValueError, OverflowError) as exc:
                raise FmuUsageError(f"{call}: {exc}") from None
        # All values are checked before any is stored: a refused call changes nothing.
        for vr, value in checked:
            self._v[vr] = value
        self.on_set([self.VARIABLES[vr].name for vr, _ in checked])

    def on_set(self, names):
        """Called after variables were set (tunable parameters may react)."""

    @fmi_call
    def get_real(self, vrs):
        return self._get(vrs, "Real", "fmi2GetReal")

    @fmi_call
    def get_integer(self, vrs):
        return self._get(vrs, "Integer", "fmi2GetInteger")

    @fmi_call
    def get_boolean(self, vrs):
        return self._get(vrs, "Boolean", "fmi2GetBoolean")

    def get_string(self, vrs):
        if len(vrs):
            raise FmuUsageError(f"fmi2GetString: this model has no String variables (vr {vrs[0]})")
        return []

    @fmi_call
    def set_real(self, vrs, values):
        self._set(vrs, values, "Real", "fmi2SetReal")

    @fmi_call
    def set_integer(self, vrs, values):
        self._set(vrs, values, "Integer", "fmi2SetInteger")

    @fmi_call
    def set_boolean(self, vrs, values):
        self._set(vrs, values, "Boolean", "fmi2SetBoolean")

    @fmi_call
    def set_string(self, vrs, values):
        if len(vrs):
            raise FmuUsageError(f"fmi2SetString: this model has no String variables (vr {vrs[0]})")

    # -- saved states (fmi2Get/SetFMUstate, fmi2(De)SerializeFMUstate) --------------------
    def core_state(self):
        """The numerical core's dynamic state as JSON-compatible data (subclasses)."""
        raise NotImplementedError

    def restore_core_state(self, state):
        """Restore :meth:`core_state` data into a core freshly built by :meth:`setup`."""
        raise NotImplementedError

    @fmi_call
    def _get_fmu_state(self):
        if not self.CAN_GET_AND_SET_STATE:
            raise FmuUsageError("fmi2GetFMUstate is not supported by this FMU")
        # A snapshot: plain data, copied, so the instance can go on without changing it.
        return {"format": STATE_FORMAT, "model": type(self).__name__,
                "fmi_state": self.fmi_state, "start_time": self.start_time,
                "stop_time": self.stop_time, "time": self.time, "values": list(self._v),
                "core": self.core_state() if self.core_ready else None}

    @fmi_call
    def _set_fmu_state(self, state):
        if not self.CAN_GET_AND_SET_STATE:
            raise FmuUsageError("fmi2SetFMUstate is not supported by this FMU")
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            reason = state.get("invalid") if isinstance(state, dict) else None
            raise FmuUsageError("fmi2SetFMUstate: " + (reason or "not a state of this FMU"))
        if state.get("model") != type(self).__name__:
            raise FmuUsageError(f"fmi2SetFMUstate: a state of {state.get('model')!r}, "
                                f"not of {type(self).__name__}")
        if len(state["values"]) != len(self.VARIABLES) or state["fmi_state"] not in (
                INSTANTIATED, INITIALIZATION, STEP, TERMINATED):
            raise FmuUsageError("fmi2SetFMUstate: the state does not match this FMU's variables")
        saved = self.__dict__.copy()     # attributes are replaced below, never mutated
        try:
            self._v = list(state["values"])
            self.start_time, self.stop_time = state["start_time"], state["stop_time"]
            self.fmi_state, self.time = state["fmi_state"], state["time"]
            self.core_ready = state["core"] is not None
            if self.core_ready:
                self.setup()                         # the core, from the restored parameters
                self.restore_core_state(state["core"])
                self._v = list(state["values"])      # setup() published fresh outputs
        except Exception:
            self.__dict__.update(saved)              # a failed restore changes nothing
            raise

    @staticmethod
    def _fmu_state_to_bytes(state):
        # Called on the class by pythonfmu: it must not raise (no instance to protect).
        try:
            return json.dumps(state, allow_nan=True).encode("utf-8")
        except Exception:
            return b"{}"

    @staticmethod
    def _fmu_state_from_bytes(data):
        # Must not raise either; a bad buffer becomes a state that fmi2SetFMUstate refuses.
        try:
            state = json.loads(bytes(data).decode("utf-8"))
            return state if isinstance(state, dict) else {"invalid": "not a state of this FMU"}
        except Exception as exc:
            return {"invalid": f"the bytes are not a serialized state of this FMU ({exc})"}

    # -- convenience for Python users and tests -------------------------------------------
    def set_by_name(self, **values):
        """Set variables by name, as an importing tool would (checked like FMI sets)."""
        for name, value in values.items():
            if name not in self.VR:
                raise KeyError(f"{type(self).__name__} has no variable {name!r}")
            setter = {"Real": self.set_real, "Integer": self.set_integer,
                      "Boolean": self.set_boolean}[self.VARIABLES[self.VR[name]].type]
            setter([self.VR[name]], [value])

    def get_by_name(self, *names):
        """Values of the named variables, as a list."""
        return [self._v[self.VR[name]] for name in names]
