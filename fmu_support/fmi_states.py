"""The FMI 2.0 co-simulation states and the refusals of the FMI calls.

The vocabulary that the state machine (:mod:`fmu_support.slave`) and the
saved-state handling (:mod:`fmu_support.saved_state`) share, and that the
FMUs' own slaves raise: the names of the states (FMI 2.0.4 Sec. 4.2.4, as
used here), the exceptions of a refused call or step, and the tolerance for
comparing communication points (the time grid's, :mod:`table_model.timegrid`).
"""

from __future__ import annotations

from table_model.timegrid import TIME_RTOL

__all__ = ["FmuUsageError", "StepRefused", "ResultNotFinite", "time_tolerance",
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
