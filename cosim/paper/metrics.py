"""The paper's metrics (Sec. 6.3) and a few more, computed from a run's samples."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["rmse", "convergence_time", "peak", "final_value", "estimation_variance_ratio",
           "last_switch", "switches", "switches_after", "CONVERGENCE_BAND", "RMSE_WINDOW",
           "TAIL_START"]

#: |z| below this for good counts as converged [m] (Sec. 6.3).
CONVERGENCE_BAND = 1e-4
#: RMSE window of the paper [s] (Sec. 6.3).
RMSE_WINDOW = (2.0, 4.0)
#: Start of the "tail" [s]: valve switchings after it are those of a valve that should have
#: settled (the RMSE window's middle, 2 s after the ball; ``tail_switches``).
TAIL_START = 3.0
_TIME_TOLERANCE = 1e-9          # sample times are k * T_plant, off by rounding only


def _signal(time, values, name):
    time, values = np.asarray(time, dtype=float), np.asarray(values, dtype=float)
    if time.ndim != 1 or time.shape != values.shape:
        raise ValueError(f"time and {name} must be 1-d and of equal length, got shapes "
                         f"{time.shape} and {values.shape}")
    if len(time) == 0:
        raise ValueError(f"time and {name} are empty")
    return time, values


def rmse(time, z, window=RMSE_WINDOW):
    """Root mean square of ``z`` over the samples in a time window.

    Parameters
    ----------
    time : array_like
        Sample times [s].
    z : array_like
        Displacement [m], one value per sample.
    window : (float, float)
        ``(start, end)`` [s]; samples with ``start <= t <= end`` count (both ends included).

    Returns
    -------
    float
        RMS of ``z`` [m].
    """
    time, z = _signal(time, z, "z")
    m = (time >= window[0] - _TIME_TOLERANCE) & (time <= window[1] + _TIME_TOLERANCE)
    if not m.any():
        raise ValueError(f"no samples in the RMSE window {window} s (the run covers "
                         f"{time[0]:g} to {time[-1]:g} s)")
    return float(np.sqrt(np.mean(z[m] ** 2)))


def convergence_time(time, z, after, band=CONVERGENCE_BAND):
    """Time from ``after`` until ``|z| < band`` for good [s], or NaN ("none").

    Parameters
    ----------
    time : array_like
        Sample times [s], increasing.
    z : array_like
        Displacement [m].
    after : float
        Start of the count [s] (the impulse); samples before it are ignored.
    band : float
        Half width of the band [m]; ``|z| == band`` is outside.

    Returns
    -------
    float
        ``t_k - after`` for the first sample ``t_k`` from which ``|z| < band`` holds
        up to the end of the run; 0 if it holds from ``after`` on; NaN if ``|z| >= band``
        at the last sample (the run never settles).
    """
    time, z = _signal(time, z, "z")
    if not band > 0:
        raise ValueError(f"band = {band!r} m must be > 0")
    if not time[0] - _TIME_TOLERANCE <= after <= time[-1] + _TIME_TOLERANCE:
        raise ValueError(f"after = {after!r} s is outside the run ({time[0]:g} to "
                         f"{time[-1]:g} s)")
    counted = time >= after - _TIME_TOLERANCE
    outside = np.nonzero((np.abs(z) >= band) & counted)[0]
    if len(outside) == 0:
        return 0.0
    last = outside[-1]
    if last + 1 >= len(time):
        return math.nan
    return float(time[last + 1] - after)


def peak(z):
    """Largest ``|z|`` (same unit as ``z``)."""
    z = np.asarray(z, dtype=float)
    if z.size == 0:
        raise ValueError("peak of an empty signal")
    return float(np.max(np.abs(z)))


def final_value(z):
    """Last sample of ``z`` (same unit as ``z``)."""
    z = np.asarray(z, dtype=float)
    if z.size == 0:
        raise ValueError("final value of an empty signal")
    return float(z[-1])


def estimation_variance_ratio(truth, estimate, measurement):
    """``var(estimate - truth) / var(measurement - truth)``: below 1, the filter helps.

    Parameters
    ----------
    truth, estimate, measurement : array_like
        The same state at the same instants (any unit, the same for all three).

    Returns
    -------
    float
        Dimensionless ratio of the error variances.
    """
    truth, estimate, measurement = (np.asarray(a, dtype=float)
                                    for a in (truth, estimate, measurement))
    if not truth.shape == estimate.shape == measurement.shape:
        raise ValueError(f"truth, estimate and measurement must have one shape, got "
                         f"{truth.shape}, {estimate.shape}, {measurement.shape}")
    noise = np.var(measurement - truth)
    if not noise > 0:
        raise ValueError("the measurement equals the truth up to a constant (zero error "
                         "variance): the ratio is undefined")
    return float(np.var(estimate - truth) / noise)


def last_switch(time, u):
    """Time [s] of the sample where ``u`` last changes value, or None if it never does.

    Parameters
    ----------
    time : array_like
        Sample times [s].
    u : array_like
        A piecewise-constant command (the valve's flow [kg/s]), one value per sample.
    """
    time, u = _signal(time, u, "u")
    changes = np.nonzero(np.diff(u))[0]
    return float(time[changes[-1] + 1]) if len(changes) else None


def switches(data):
    """Number of valve switchings of a run: changes of the plant input ``u`` between samples.

    Parameters
    ----------
    data : dict of array_like
        A run's samples; ``u`` is the input held from each sample (NaN at the last).
    """
    u = np.asarray(data["u"][:-1])
    return int(np.count_nonzero(np.diff(u)))


def switches_after(time, u, after):
    """Valve switchings from ``after`` on: changes of ``u`` at samples later than ``after``.

    The settled valve's count: a law (or the settling mode) that has settled
    gives 0; a limit cycle keeps counting.

    Parameters
    ----------
    time : array_like
        Sample times [s].
    u : array_like
        The input held from each sample [kg/s] (a NaN at the last sample is ignored).
    after : float
        Start of the count [s].

    Returns
    -------
    int
    """
    time, u = _signal(time, u, "u")
    if np.isnan(u[-1]):
        time, u = time[:-1], u[:-1]
    changed = np.nonzero(np.diff(u))[0] + 1
    return int(np.count_nonzero(time[changed] > after + _TIME_TOLERANCE))
