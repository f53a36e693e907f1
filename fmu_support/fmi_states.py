"""The FMI 2.0 co-simulation states and the refusals of the FMI calls.

The vocabulary that the state machine (:mod:`fmu_support.slave`) and the
saved-state handling (:mod:`fmu_support.saved_state`) share, and that the
FMUs' own slaves raise: the names of the states (FMI 2.0.4 Sec. 4.2.4, as
used here), the exceptions of a refused call or step, and the tolerance for
comparing communication points (the time grid's, :mod:`table_model.timegrid`).
"""

from __future__ import annotations

from table_model.timegrid import TIME_RTOL

__all__ = ["FmuUsageError", "StepRefused", "ResultNotFinite", "time_tolerance", "empty_step",
           "empty_step_note", "EMPTY_STEP_NOTE", "LAYER_CONSTANTS",
           "INSTANTIATED", "INITIALIZATION", "STEP", "STEP_FAILED", "STATE_ERROR", "TERMINATED",
           "STATES", "GET_STATES"]


class FmuUsageError(ValueError):
    """An FMI call that is not allowed in the current state or with these values."""


class StepRefused(ValueError):
    """``do_step`` cannot advance; the instance stays at the current time."""


class ResultNotFinite(ValueError):
    """A step gave a non-finite output from finite inputs; the instance is unusable."""


def time_tolerance(t):
    """Tolerance [s] for comparing communication points near time ``t`` [s].

    Parameters
    ----------
    t : float
        A communication point [s].

    Returns
    -------
    float
        ``TIME_RTOL * max(1, |t|)`` [s], ``TIME_RTOL = 1e-9``.
    """
    return TIME_RTOL * max(1.0, abs(t))


def empty_step(now, end):
    """Whether a step from the FMU's time ``now`` to ``end`` [s] is empty.

    A host that adds up its step sizes (``t += h``) reaches its stop time short
    by a rounding remainder and steps it: 250 steps of 20 ms sum to
    4.999999999999981 s, a last step of 1.9e-14 s. Such a step ends at the
    communication point it starts from: it is empty when ``end`` is within
    :func:`time_tolerance` of ``now``. The FMI layer of both builds
    (:class:`fmu_support.slave.GuardedSlave`, ``fmu_support/native``) then
    returns OK without calling the model: no state, output or time of the FMU
    changes, and the next step starts from ``now`` (the host's next
    communication point, ``end``, is within the tolerance of it), so the model
    covers any interval skipped this way in that step. Every FMU alike: a model
    never sees a step shorter than the time tolerance (the nonlinear plant's
    integrator could not take one).

    Parameters
    ----------
    now : float
        The FMU's time, the end of its last step [s].
    end : float
        ``currentCommunicationPoint + communicationStepSize`` [s].

    Returns
    -------
    bool
    """
    return abs(end - now) <= time_tolerance(now)


#: The note (category logEvents, status OK) of an empty step: the step size, its start,
#: the time tolerance (``%.3g``) and the FMU's time, each put in at a ``%s`` (Python's
#: ``%`` and C's printf read it alike; the native layer gets it through config.h).
EMPTY_STEP_NOTE = ("doStep: a step of %s s from t = %s s is shorter than the time tolerance "
                   "(%s s): nothing changes, the FMU stays at t = %s s")


def empty_step_note(step_size, current_time, now):
    """:data:`EMPTY_STEP_NOTE` for a step of ``step_size`` from ``current_time`` at ``now`` [s]."""
    return EMPTY_STEP_NOTE % (repr(step_size), repr(current_time),
                              f"{time_tolerance(now):.3g}", repr(now))


#: The facts of the FMI layer that the native layer shares, generated into every native
#: FMU's config.h as ``FMU_CONST_<NAME>`` (fmu_build/native_build.py): the time tolerance
#: and the empty step's note.
LAYER_CONSTANTS = {"TIME_RTOL": TIME_RTOL, "EMPTY_STEP_NOTE": [EMPTY_STEP_NOTE]}


# FMI 2.0 co-simulation states (FMI 2.0.4 spec, Sec. 4.2.4), as used here.
INSTANTIATED = "instantiated"
INITIALIZATION = "initialization mode"
STEP = "step mode"
STEP_FAILED = STATE_ERROR = "step failed"
TERMINATED = "terminated"

#: Every state, by its name (a saved state names its FMI state).
STATES = {s: s for s in (INSTANTIATED, INITIALIZATION, STEP, STEP_FAILED, TERMINATED)}
#: The states in which the getters are allowed.
GET_STATES = (INITIALIZATION, STEP, STEP_FAILED, TERMINATED)
