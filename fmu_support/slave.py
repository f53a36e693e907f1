"""FMI 2.0 co-simulation state machine and error policy, shared by the FMUs.

The FMU classes derive from :class:`GuardedSlave` and only provide their
variable table and three hooks (``setup``, ``step``, and optionally the saved
state); everything about the FMI call sequence lives here once. Following the
allowed-state masks of FMI 2.0 (as the Modelica Association's Reference-FMUs
implement them):

- every method the host calls goes through :func:`fmi_call`: a refused step
  returns ``False`` (``fmi2Discard``, the instance stays at the last good
  communication point); any other refused call logs its text and raises it
  (``fmi2Fatal`` with that text), and the instance stays unchanged;
- getters are refused before ``fmi2EnterInitializationMode``; in
  Initialization Mode they return the initial outputs computed from the
  parameters set so far (recomputed lazily after a set, as the
  InitialUnknowns declare), the same values ``fmi2ExitInitializationMode``
  then publishes;
- ``fmi2Terminate`` is allowed only in step mode and after a failed step;
- a step that ends within the time tolerance of the instance's time (the
  rounding remainder of a host that sums its step sizes) is empty
  (:func:`~fmu_support.fmi_states.empty_step`): OK and a ``logEvents`` note,
  the model is not called and nothing changes, for every FMU alike;
- a step whose result is not finite (from finite inputs) puts the instance in
  the "step failed" state: doStep returns fmi2Discard with a message naming the
  output, and only getters, terminate, reset and the saved-state calls are
  allowed from then on;
- a value is checked (type, settability, bound) before any of a call's
  values is stored;
- saved states are :mod:`fmu_support.saved_state`;
- every log message carries one of the declared log categories
  (``logEvents`` for the FMU's notes, a ``logStatus*`` one per status).

The states and the exceptions are :mod:`fmu_support.fmi_states`. What
pythonfmu 0.7.0's C layer needs on top (keeping the instance alive through an
exception, the GUID check, the host's log-category selection, never-raising
state serialization) is :mod:`fmu_support.pythonfmu_070`, reached only through
the hooks marked ``pythonfmu_070`` below.
"""

from __future__ import annotations

import functools
import math
import numbers

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

from table_model.timegrid import TIME_RTOL

from . import pythonfmu_070
from .fmi_states import (GET_STATES, INITIALIZATION, INSTANTIATED, STEP, STEP_FAILED, TERMINATED,
                         FmuUsageError, ResultNotFinite, StepRefused, empty_step,
                         empty_step_note)
from .model_description import model_description_element
from .saved_state import SavedStateMixin
from .threads import limit_blas_threads

__all__ = ["GuardedSlave", "fmi_call"]


def fmi_call(method):
    """Decorate a method that pythonfmu's C layer calls: the FMI error policy.

    A ``do_step`` that raises :class:`~fmu_support.fmi_states.StepRefused`
    returns ``False`` (``fmi2Discard``); one that raises
    :class:`~fmu_support.fmi_states.ResultNotFinite` also puts the instance in
    the "step failed" state. Any other exception is a refused call: it is
    logged and raised as :class:`~fmu_support.fmi_states.FmuUsageError` whose
    text names the call and what was wrong (for an instance pythonfmu 0.7.0's
    C layer created, :meth:`fmu_support.pythonfmu_070.CLayer.refusal` delivers
    the text instead and keeps the instance alive through the raise).

    Parameters
    ----------
    method : callable
        A method of :class:`GuardedSlave` named as pythonfmu calls it.

    Returns
    -------
    callable
    """

    @functools.wraps(method)
    def wrapper(self, *args):
        try:
            return method(self, *args)
        except Exception as exc:  # every exception: the host must not crash
            if method.__name__ == "do_step" and isinstance(exc, (StepRefused, ResultNotFinite)):
                if isinstance(exc, ResultNotFinite):
                    self.fmi_state = STEP_FAILED
                    self.log(f"doStep failed: {exc}; the instance is now in the error state "
                             f"(allowed: getters, fmi2Terminate, fmi2Reset, fmi2SetFMUstate, "
                             f"fmi2FreeInstance)", Fmi2Status.error)
                else:
                    self.log(f"doStep refused: {exc}", Fmi2Status.discard)
                return False
            text = f"{method.__name__}: " + (str(exc) if isinstance(exc, ValueError) else repr(exc))
            if self._c_layer.hosted:   # pythonfmu_070: keep the instance alive through the raise
                raise FmuUsageError(self._c_layer.refusal(self, text)) from None
            self.log(text, Fmi2Status.error)
            raise FmuUsageError(text) from None

    return wrapper


#: The category of a message of each status (the FMI 2.0 standard categories, and
#: logEvents for the FMU's own notes: the design summary, warnings at setup).
_STATUS_CATEGORY = {0: "logEvents", 1: "logStatusWarning", 2: "logStatusDiscard",
                    3: "logStatusError", 4: "logStatusFatal"}


class GuardedSlave(SavedStateMixin, Fmi2Slave):
    """Base of the project's FMUs: variables, FMI state machine, error policy.

    Subclasses set the class attributes and implement :meth:`setup` and
    :meth:`step` (and, for saved states, the hooks of
    :class:`~fmu_support.saved_state.SavedStateMixin`).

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
    VARIABLE_STEP_SIZE : bool
        ``canHandleVariableCommunicationStepSize``: False if the slave accepts
        only a step size fixed by its parameters.
    """

    VARIABLES = ()
    MODEL_DESCRIPTION = ""
    MODEL_VERSION = "0.1.0"
    DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 1.0, "stepSize": 0.001}
    CAN_GET_AND_SET_STATE = False
    VARIABLE_STEP_SIZE = True

    log_categories = {
        "logEvents": "Notes of the FMU: the design summary, the setup it chose.",
        "logStatusWarning": "Warnings: the call succeeded, but something needs attention.",
        "logStatusDiscard": "A step that was refused (fmi2Discard); the message says why.",
        "logStatusError": "Errors: the call was refused; the message says why.",
        "logStatusFatal": "Fatal errors.",
        "logAll": "Every message (selecting it delivers all categories).",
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
        cls._REAL_OUTPUTS = tuple(vr for vr, v in enumerate(cls.VARIABLES)
                                  if v.type == "Real" and v.causality == "output")
        # |value| <= _LIMIT[vr] (the largest float if unbounded): also false for NaN, inf.
        cls._LIMIT = [v.limit if v.type == "Real" else 0.0 for v in cls.VARIABLES]

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._c_layer = pythonfmu_070.CLayer(kwargs)      # pythonfmu_070: what the C layer needs
        problem = self._c_layer.instantiation_problem()   # pythonfmu_070: the GUID check
        if problem:
            # Raised here, the C layer's fmi2Instantiate returns NULL with this text.
            raise FmuUsageError(problem)
        self._dirty = True                # parameters changed since setup() last ran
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
        """Queue a log message with its category; '%' is doubled (FMI messages are printf formats).

        Parameters
        ----------
        msg : str
        status : pythonfmu.enums.Fmi2Status
        category : str, optional
            One of :attr:`log_categories`; by default the one of ``status``
            (``logEvents`` for OK). Sent as ``logAll`` when the host selected it,
            so that selecting ``logAll`` delivers every message.
        """
        if category is None:
            category = _STATUS_CATEGORY.get(int(status), "logAll")
        elif category not in self.log_categories:
            raise ValueError(f"log category {category!r} is not declared")
        self._check_log_selection()
        category = self._c_layer.category(category)   # pythonfmu_070: logAll delivers all
        super().log(str(msg).replace("%", "%%"), status, category)

    def _check_log_selection(self):
        # fmi2SetDebugLogging never reaches Python (and returns OK for any category):
        # report a category this FMU does not have, once per selection.
        self._c_layer.report_unknown_categories(self.log_categories)   # pythonfmu_070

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
            variable_step_size=self.VARIABLE_STEP_SIZE,
        )

    # -- hooks for subclasses ----------------------------------------------------
    def setup(self):
        """Check the parameters and build the numerical core.

        Called when a getter needs the initial outputs in initialization mode
        and when initialization mode is left, each time with the parameters
        as set then (and not again if none changed). Raise ``ValueError``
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

    def _build_core(self):
        # The core from the parameters as set now; a refused setup leaves no core.
        try:
            self.setup()
        except Exception:
            self.core_ready = False
            raise
        self.core_ready = True
        self._dirty = False
        self._check_initial_outputs()

    def _check_initial_outputs(self):
        for vr in self._REAL_OUTPUTS:
            x = self._v[vr]
            if not math.isfinite(x):
                self.core_ready, self._dirty = False, True
                raise FmuUsageError(f"the initial value of {self.VARIABLES[vr].name} is {x!r}: "
                                    f"the parameters are too large for a finite result")

    @fmi_call
    def setup_experiment(self, start_time, stop_time, tolerance):
        self._check_log_selection()
        self._require_state("fmi2SetupExperiment", INSTANTIATED)
        if not math.isfinite(start_time):
            raise FmuUsageError(f"startTime = {start_time!r} s is not finite")
        if stop_time is not None and not stop_time >= start_time:
            raise FmuUsageError(f"stopTime = {stop_time!r} s is before startTime = {start_time!r} s")
        self.start_time = float(start_time)
        self.stop_time = None if stop_time is None else float(stop_time)
        self.time = self.start_time
        self._dirty = True

    @fmi_call
    def enter_initialization_mode(self):
        self._check_log_selection()
        self._require_state("fmi2EnterInitializationMode", INSTANTIATED)
        self.fmi_state = INITIALIZATION

    @fmi_call
    def exit_initialization_mode(self):
        self._check_log_selection()
        self._require_state("fmi2ExitInitializationMode", INITIALIZATION)
        self.time = self.start_time
        if self._dirty or not self.core_ready:
            self._build_core()       # else: the core a getter built, from the same values
        limit_blas_threads()        # tiny matrices: BLAS worker threads only compete (threads.py)
        self.fmi_state = STEP
        self.check_experiment()

    def check_experiment(self):
        """Called when initialization mode is left (log a warning about the setup)."""

    @fmi_call
    def do_step(self, current_time, step_size):
        if self.fmi_state != STEP:
            raise StepRefused(f"fmi2DoStep is not allowed in {self.fmi_state} (only in {STEP})")
        if not (step_size > 0 and step_size - step_size == 0):
            raise StepRefused(f"communicationStepSize = {step_size!r} s must be > 0")
        now = self.time
        if not abs(current_time - now) <= TIME_RTOL * max(1.0, abs(now)):   # time_tolerance
            raise StepRefused(f"currentCommunicationPoint = {current_time!r} s, expected "
                              f"{now!r} s (the end of the last step)")
        end = current_time + step_size
        stop = self.stop_time
        if stop is not None and end > stop + TIME_RTOL * max(1.0, abs(stop)):
            raise StepRefused(f"step to {end!r} s goes past stopTime = {stop!r} s")
        if empty_step(now, end):
            # The rounding remainder of a host that sums its step sizes: the same rule
            # for every FMU and both builds (fmi_states.empty_step), before any model.
            self.log(empty_step_note(step_size, current_time, now))
            return True
        self.step(current_time, step_size)
        self.time = end
        return True

    @fmi_call
    def terminate(self):
        self._check_log_selection()
        self._require_state("fmi2Terminate", STEP, STEP_FAILED)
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
        if self.fmi_state != STEP:
            self._prepare_get(call)
        if not self._OF_TYPE[type_name].issuperset(vrs):
            for vr in vrs:
                self._variable(vr, type_name, call)   # raises, naming the culprit
        v = self._v
        return [v[vr] for vr in vrs]

    def _prepare_get(self, call):
        self._require_state(call, *GET_STATES)
        if self.fmi_state == INITIALIZATION and (self._dirty or not self.core_ready):
            # The InitialUnknowns: outputs from the parameters set so far.
            self._build_core()

    def _set(self, vrs, values, type_name, call):
        if len(vrs) != len(values):
            raise FmuUsageError(f"{call}: {len(vrs)} value references but {len(values)} values")
        if type_name == "Real" and self.fmi_state == STEP and self._PLAIN_INPUTS.issuperset(vrs):
            # The master's per-step inputs: only the bound (and finiteness) check applies.
            if len(vrs) == 1:               # the common case, without the generic loops
                vr, x = vrs[0], float(values[0])
                if -self._LIMIT[vr] <= x <= self._LIMIT[vr] or vr in self._NONFINITE_OK:
                    self._v[vr] = x
                    return
            checked = [float(x) for x in values]
            limit = self._LIMIT
            if (all(-limit[vr] <= x <= limit[vr] for vr, x in zip(vrs, checked))
                    or self._NONFINITE_OK.issuperset(vrs)):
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
        if self.fmi_state != STEP:
            self._dirty = True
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

    @fmi_call
    def get_string(self, vrs):
        # Guarded like every call: an exception here used to free the instance.
        self._require_state("fmi2GetString", *GET_STATES)
        if len(vrs):
            raise FmuUsageError(f"fmi2GetString: this model has no String variables "
                                f"(valueReference {vrs[0]!r})")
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
        self._require_state("fmi2SetString", INSTANTIATED, INITIALIZATION, STEP)
        if len(vrs):
            raise FmuUsageError(f"fmi2SetString: this model has no String variables (vr {vrs[0]})")

    # -- saved states (fmi2Get/SetFMUstate, fmi2(De)SerializeFMUstate) --------------------
    @fmi_call
    def _get_fmu_state(self):
        self._check_log_selection()
        return self.save_state()

    @fmi_call
    def _set_fmu_state(self, state):
        self._check_log_selection()
        self.restore_state(state)

    # pythonfmu_070: pythonfmu calls these on the class, where an exception cannot be
    # survived; they never raise (upgraded: serialize_state and deserialize_state).
    _fmu_state_to_bytes = staticmethod(pythonfmu_070.state_to_bytes)
    _fmu_state_from_bytes = staticmethod(pythonfmu_070.state_from_bytes)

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
