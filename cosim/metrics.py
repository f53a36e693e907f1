"""The paper's metrics (Sec. 6.3) and a few more, computed from a run's samples."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["rmse", "convergence_time", "peak", "final_value", "estimation_variance_ratio",
           "CONVERGENCE_BAND", "RMSE_WINDOW"]

#: |z| below this for good counts as converged [m] (Sec. 6.3).
CONVERGENCE_BAND = 1e-4
#: RMSE window of the paper [s] (Sec. 6.3).
RMSE_WINDOW = (2.0, 4.0)


def rmse(time, z, window=RMSE_WINDOW):
    """Root mean square of ``z`` over the samples with ``window[0] <= t <= window[1]`` [m]."""
    time, z = np.asarray(time), np.asarray(z)
    m = (time >= window[0] - 1e-9) & (time <= window[1] + 1e-9)
    if not m.any():
        raise ValueError(f"no samples in the RMSE window {window} s")
    return float(np.sqrt(np.mean(z[m] ** 2)))


def convergence_time(time, z, after, band=CONVERGENCE_BAND):
    """Time from ``after`` until ``|z| < band`` for good [s], or NaN ("none").

    "For good" means up to the end of the run: if ``|z| >= band`` at the last
    sample, the run did not converge.
    """
    time, z = np.asarray(time), np.asarray(z)
    outside = np.nonzero((np.abs(z) >= band) & (time >= after - 1e-9))[0]
    if len(outside) == 0:
        return 0.0
    last = outside[-1]
    if last + 1 >= len(time):
        return math.nan
    return float(time[last + 1] - after)


def peak(z):
    """Largest ``|z|`` [m]."""
    return float(np.max(np.abs(z)))


def final_value(z):
    """Last sample of ``z``."""
    return float(np.asarray(z)[-1])


def estimation_variance_ratio(truth, estimate, measurement):
    """``var(estimate - truth) / var(measurement - truth)``: below 1, the filter helps."""
    e = np.asarray(estimate) - np.asarray(truth)
    m = np.asarray(measurement) - np.asarray(truth)
    return float(np.var(e) / np.var(m))
