"""Saved states of the FMUs: fmi2Get/SetFMUstate and their (de)serialization.

A saved state is plain JSON-compatible data: a format tag
(:data:`STATE_FORMAT`), the model's name, the FMI state, the experiment's
times, the value of every variable and the numerical core's own state (the
subclass's :meth:`SavedStateMixin.core_state`). :class:`SavedStateMixin`
gives :class:`fmu_support.slave.GuardedSlave` the snapshot and the restore:

- a snapshot is a copy: the instance goes on without changing it;
- a state is checked completely (every field, its type and range, then the
  core's fields through the subclass's :meth:`~SavedStateMixin.check_core_state`)
  before any of it is taken, and refused naming the first bad field;
- a restore is all or nothing: if any part fails, the instance is as before.

Serialized, a state is its JSON text in UTF-8 (:func:`serialize_state`,
:func:`deserialize_state`). Nothing here knows pythonfmu: the never-raising
forms pythonfmu 0.7.0 needs are in :mod:`fmu_support.pythonfmu_070`.
"""

from __future__ import annotations

import json
import math

from .fmi_states import STATES, STEP, STEP_FAILED, TERMINATED, FmuUsageError, time_tolerance

__all__ = ["STATE_FORMAT", "SavedStateMixin", "check_state_value", "serialize_state",
           "deserialize_state", "not_a_state"]

#: Tag of the saved-state format; a state with another tag is refused.
STATE_FORMAT = "multirate-mpc-fmu/state/1"


def check_state_value(value, kind, name, length=None):
    """Check one field of a saved state; return it converted, or raise naming it.

    Parameters
    ----------
    value : object
        The field as read from the state.
    kind : {"real", "finite", "int", "bool", "reals", "finites"}
        ``real``: a float or int (NaN and infinity allowed); ``finite``: a finite
        one; ``int``: an int >= 0; ``bool``; ``reals``/``finites``: a list of them.
    name : str
        Field name for the message.
    length : int, optional
        Required length of a list.

    Raises
    ------
    FmuUsageError
    """
    def number(x, finite):
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise FmuUsageError(f"fmi2SetFMUstate: {name} = {x!r} is not a number")
        x = float(x)
        if finite and not math.isfinite(x):
            raise FmuUsageError(f"fmi2SetFMUstate: {name} = {x!r} is not finite")
        return x

    if kind in ("real", "finite"):
        return number(value, kind == "finite")
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise FmuUsageError(f"fmi2SetFMUstate: {name} = {value!r} is not an integer >= 0")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise FmuUsageError(f"fmi2SetFMUstate: {name} = {value!r} is not a boolean")
        return value
    if not isinstance(value, list) or (length is not None and len(value) != length):
        want = "a list" if length is None else f"a list of {length}"
        raise FmuUsageError(f"fmi2SetFMUstate: {name} is not {want} numbers")
    return [number(x, kind == "finites") for x in value]


def not_a_state(reason):
    """A stand-in for data that is not a saved state; restoring it is refused with ``reason``.

    Parameters
    ----------
    reason : str
        Why the data is not a state (the refusal's text after ``fmi2SetFMUstate:``).

    Returns
    -------
    dict
    """
    return {"invalid": reason}


def serialize_state(state):
    """The bytes of a saved state (``fmi2SerializeFMUstate``).

    Parameters
    ----------
    state : dict
        A state from :meth:`SavedStateMixin.save_state`.

    Returns
    -------
    bytes
        Its JSON text (NaN and infinity allowed), UTF-8.
    """
    return json.dumps(state, allow_nan=True).encode("utf-8")


def deserialize_state(data):
    """The saved state in ``data`` (``fmi2DeSerializeFMUstate``), checked only when restored.

    Parameters
    ----------
    data : bytes-like
        Bytes from :func:`serialize_state`, or anything else.

    Returns
    -------
    dict
        The decoded state, or :func:`not_a_state` if the JSON is not an object.

    Raises
    ------
    ValueError
        The bytes are not UTF-8 JSON text.
    TypeError
        ``data`` is not bytes-like.
    """
    state = json.loads(bytes(data).decode("utf-8"))
    return state if isinstance(state, dict) else not_a_state("not a state of this FMU")


class SavedStateMixin:
    """Snapshot and all-or-nothing restore of a :class:`~fmu_support.slave.GuardedSlave`.

    The mixin works on the slave's attributes ``CAN_GET_AND_SET_STATE``,
    ``VARIABLES``, ``_v`` (the value of every variable), ``fmi_state``,
    ``start_time``, ``stop_time``, ``time``, ``core_ready`` and ``_dirty``
    (parameters set since :meth:`setup` last ran), and calls :meth:`setup` to
    rebuild the core of a restored state. A subclass that sets
    ``CAN_GET_AND_SET_STATE = True`` implements the three hooks
    :meth:`core_state`, :meth:`check_core_state` and :meth:`restore_core_state`.
    """

    # -- hooks for subclasses ----------------------------------------------------
    def core_state(self):
        """The numerical core's dynamic state as JSON-compatible data (subclasses)."""
        raise NotImplementedError

    def restore_core_state(self, state):
        """Restore :meth:`core_state` data into a core freshly built by :meth:`setup`.

        ``state`` has passed :meth:`check_core_state`.
        """
        raise NotImplementedError

    def check_core_state(self, state):
        """Check every field of :meth:`core_state` data before anything is restored.

        Raise :class:`FmuUsageError` naming the field (see :func:`check_state_value`).
        Called with the core built from the state's parameters.
        """
        raise NotImplementedError

    # -- fmi2GetFMUstate / fmi2SetFMUstate -------------------------------------------
    def save_state(self):
        """A snapshot of the instance (``fmi2GetFMUstate``).

        Returns
        -------
        dict
            Plain data, copied: the instance can go on without changing it.

        Raises
        ------
        FmuUsageError
            The FMU does not support saved states.
        """
        if not self.CAN_GET_AND_SET_STATE:
            raise FmuUsageError("fmi2GetFMUstate is not supported by this FMU")
        # A core built before the last parameter set (Initialization Mode) is stale: saved
        # without it, the restored instance rebuilds it from the saved parameters when
        # needed, as this one would; with it, restoring would build the core from
        # parameters that may be refused, and a state this FMU gave out could not be set.
        fresh = self.core_ready and not self._dirty
        return {"format": STATE_FORMAT, "model": type(self).__name__,
                "fmi_state": self.fmi_state, "start_time": self.start_time,
                "stop_time": self.stop_time, "time": self.time, "values": list(self._v),
                "core": self.core_state() if fresh else None}

    def restore_state(self, state):
        """Make the instance what it was when ``state`` was saved (``fmi2SetFMUstate``).

        Every field is checked before any is taken; if anything fails (the
        check, :meth:`setup` of the saved parameters, the core's check or
        restore), the instance is left as it was.

        Parameters
        ----------
        state : dict
            A state from :meth:`save_state` (or :func:`deserialize_state`).

        Raises
        ------
        FmuUsageError
            Naming the first field that is wrong.
        """
        if not self.CAN_GET_AND_SET_STATE:
            raise FmuUsageError("fmi2SetFMUstate is not supported by this FMU")
        fmi_state, start, stop, time, values, core = self._checked_header(state)
        saved = self.__dict__.copy()     # attributes are replaced below, never mutated
        try:
            self._v = list(values)
            self.start_time, self.stop_time = start, stop
            self.fmi_state, self.time = fmi_state, time
            self.core_ready = core is not None
            self._dirty = not self.core_ready
            if self.core_ready:
                self.setup()                         # the core, from the restored parameters
                self.check_core_state(core)
                self.restore_core_state(core)
                self._v = list(values)               # setup() published fresh outputs
        except Exception:
            self.__dict__.update(saved)              # a failed restore changes nothing
            raise

    def _checked_header(self, state):
        # Every field but the core, converted; raises naming the first bad one.
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            reason = state.get("invalid") if isinstance(state, dict) else None
            raise FmuUsageError("fmi2SetFMUstate: " + (reason if isinstance(reason, str)
                                                      else "not a state of this FMU"))
        if state.get("model") != type(self).__name__:
            raise FmuUsageError(f"fmi2SetFMUstate: a state of {state.get('model')!r}, "
                                f"not of {type(self).__name__}")
        missing = [k for k in ("fmi_state", "start_time", "stop_time", "time", "values", "core")
                   if k not in state]
        if missing:
            raise FmuUsageError(f"fmi2SetFMUstate: the state lacks {', '.join(missing)}")
        fmi_state = STATES.get(state["fmi_state"]) if isinstance(state["fmi_state"], str) else None
        if fmi_state is None:
            raise FmuUsageError(f"fmi2SetFMUstate: fmi_state = {state['fmi_state']!r} is not one "
                                f"of {', '.join(STATES)}")
        start = check_state_value(state["start_time"], "finite", "start_time")
        stop = state["stop_time"]
        if stop is not None:
            stop = check_state_value(stop, "finite", "stop_time")
            if stop < start:
                raise FmuUsageError(f"fmi2SetFMUstate: stop_time = {stop!r} s is before "
                                    f"start_time = {start!r} s")
        time = check_state_value(state["time"], "finite", "time")
        if time < start - time_tolerance(start) or (
                stop is not None and time > stop + time_tolerance(stop)):
            raise FmuUsageError(f"fmi2SetFMUstate: time = {time!r} s is outside "
                                f"[{start!r}, {stop!r}] s")
        values = state["values"]
        if not isinstance(values, list) or len(values) != len(self.VARIABLES):
            raise FmuUsageError(f"fmi2SetFMUstate: values is not a list of "
                                f"{len(self.VARIABLES)} values (one per variable)")
        checked = []
        for var, value in zip(self.VARIABLES, values):
            kind = {"Integer": int, "Boolean": bool}.get(var.type, float)
            if isinstance(value, bool) != (kind is bool) or not isinstance(value, (int, float)) \
                    or (kind is int and not isinstance(value, int)):
                raise FmuUsageError(f"fmi2SetFMUstate: {var.name} = {value!r} is not "
                                    f"{'an' if var.type == 'Integer' else 'a'} {var.type}")
            if var.settable:
                try:
                    value = var.coerce(value)
                except (TypeError, ValueError, OverflowError) as exc:
                    raise FmuUsageError(f"fmi2SetFMUstate: {exc}") from None
            elif kind is float:        # outputs: finite, unless the saved step had failed
                value = check_state_value(value, "real" if fmi_state == STEP_FAILED
                                          else "finite", var.name)
            checked.append(value)
        core = state["core"]
        needs_core = fmi_state in (STEP, STEP_FAILED, TERMINATED)
        if core is None and needs_core:
            raise FmuUsageError(f"fmi2SetFMUstate: a state in {fmi_state} needs its core")
        if core is not None and not isinstance(core, dict):
            raise FmuUsageError(f"fmi2SetFMUstate: core = {core!r} is not a dict")
        return fmi_state, start, stop, time, checked, core
