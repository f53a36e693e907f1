"""Whole multiples of a period: delays, step sizes and stop times on a time grid.

Every check in the project that one time is a whole number of periods of
another (a delay of input periods, a controller period of plant steps, a run
of controller periods, a step size that divides a period) is
:func:`whole_multiple`, and its C twin ``fmu_whole_multiple`` in the native
FMI layer (``fmu_support/native/``) applies the same rule: the ratio is
within ``rtol`` (relative, at least absolute for ratios below 1) of a whole
number. Times are then ``k * period``, never sums of floats.

Plain Python, no numpy: the rate transition FMU uses it too.
"""

from __future__ import annotations

import math

__all__ = ["whole_multiple", "TIME_RTOL"]

#: Relative tolerance on a ratio of times being a whole number [-].
TIME_RTOL = 1e-9


def whole_multiple(a, b, rtol=TIME_RTOL):
    """``k`` such that ``a = k b`` for a whole number ``k >= 0``, or None.

    Parameters
    ----------
    a : float
        The longer time [s] (a delay, a period, a run's length), ``>= 0``.
    b : float
        The period [s], ``> 0``.
    rtol : float
        Tolerance on ``a / b`` being whole, relative to ``max(1, a / b)``.

    Returns
    -------
    int or None
        ``round(a / b)``, or None if ``a / b`` is not within the tolerance of
        a whole number, ``a < 0``, ``b <= 0`` or either is not finite.

    Examples
    --------
    >>> whole_multiple(0.020, 0.005)
    4
    >>> whole_multiple(0.0213, 0.005) is None
    True
    """
    if not (math.isfinite(a) and math.isfinite(b) and b > 0 and a >= 0):
        return None
    ratio = a / b
    if not math.isfinite(ratio):          # b so small that a / b overflows (T_u = 5e-324)
        return None
    k = round(ratio)
    if abs(ratio - k) > rtol * max(1.0, ratio):
        return None
    return int(k)
