"""Adaptive exponential Rosenbrock integrator (exprb32) for small stiff systems.

``exprb32`` (Hochbruck, Ostermann & Schweitzer, SIAM J. Numer. Anal. 47,
2009) advances ``y' = f(y)`` with the Jacobian ``J`` of the current state:

    U    = y + h phi_1(hJ) f(y)                        (order 2)
    y+   = U + 2 h phi_3(hJ) (f(U) - f(y) - J (U - y))  (order 3)

and ``y+ - U`` estimates the error of the order-2 solution. Both are exact
for a linear system with a constant forcing, whatever the step: the linear
part of the table (a pole at -816 1/s) costs no steps, only its nonlinearity
does. The ``phi_k`` products come from the exponential of an augmented matrix
(Al-Mohy & Higham, SIAM J. Sci. Comput. 33, 2011, Theorem 2.1) with
:func:`scipy.linalg.expm`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

__all__ = ["phi_times", "exprb32_step", "OutsideDomain", "StepSizeTooSmall", "integrate",
           "STEP_CONTROL"]

#: The step-size control of :func:`integrate` (the native build's C twin reads the same
#: numbers, generated into its config.h): after a step with error ``err`` (in units of the
#: tolerance) the next is ``h * min(GROW_MAX, max(SHRINK_MIN, SAFETY * err^(-1/3)))``, a
#: rejected one shrinking by at least ``REJECT_MAX``; a trial that left the domain or met
#: non-finite numbers shrinks by ``FAIL_SHRINK``; a step below ``H_MIN_REL * max(1, |t|)``
#: gives up, and one ending within ``LAST_REL * max(1, |t_end|)`` of the end lands on it.
STEP_CONTROL = {"SAFETY": 0.9, "GROW_MAX": 5.0, "SHRINK_MIN": 0.2, "REJECT_MAX": 0.9,
                "FAIL_SHRINK": 0.2, "H_MIN_REL": 1e-14, "LAST_REL": 1e-12}
_C = STEP_CONTROL


class OutsideDomain(ArithmeticError):
    """The right-hand side was asked at a state where it is not defined."""


class StepSizeTooSmall(ArithmeticError):
    """The step size fell below the round-off of time without meeting the tolerance.

    Attributes
    ----------
    t : float
        Time reached [s].
    y : ndarray or None
        State reached.
    reason : {"domain", "non-finite", "tolerance"}
        Why the last trial step failed: it left the domain of ``f``, met
        non-finite numbers, or missed the tolerance.
    """

    def __init__(self, message, t, reason="tolerance", y=None):
        super().__init__(message)
        self.t = t
        self.reason = reason
        self.y = y


def phi_times(A, v, k):
    """``phi_k(A) v`` by the exponential of an augmented matrix.

    ``phi_0(A) = exp(A)``, ``phi_k(A) = sum_j A^j / (j + k)!``.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    v : ndarray, shape (n,)
    k : int
        ``k >= 1``.

    Returns
    -------
    ndarray, shape (n,)
    """
    n = A.shape[0]
    M = np.zeros((n + k, n + k))
    M[:n, :n] = A
    M[:n, n] = v
    for i in range(k - 1):                   # the shift block of Theorem 2.1
        M[n + i, n + i + 1] = 1.0
    return expm(M)[:n, n + k - 1]


def exprb32_step(f, y, F, J, h):
    """One exprb32 step from ``y`` with ``F = f(y)`` and ``J = f'(y)``.

    Returns
    -------
    y_new : ndarray
        Order-3 solution at ``t + h``.
    error : ndarray
        ``y_new`` minus the order-2 solution: the local error estimate.

    Raises
    ------
    OutsideDomain
        If ``f`` is not defined at the intermediate state.
    """
    hJ = h * J
    U = y + phi_times(hJ, h * F, 1)
    D = f(U) - F - J @ (U - y)
    correction = phi_times(hJ, 2.0 * h * D, 3)
    return U + correction, correction


def integrate(f, f_and_jacobian, y, t_span, rtol, atol, h0, max_steps=100_000):
    """Integrate ``y' = f(y)`` over ``t_span`` with exprb32 and step-size control.

    Parameters
    ----------
    f : callable
        ``f(y) -> ndarray``; raises :class:`OutsideDomain` where undefined.
    f_and_jacobian : callable
        ``f_and_jacobian(y) -> (f(y), f'(y))``; raises :class:`OutsideDomain`.
    y : ndarray, shape (n,)
        State at ``t_span[0]``.
    t_span : (float, float)
        Start and end time [s].
    rtol : float
        Relative tolerance.
    atol : ndarray, shape (n,)
        Absolute tolerances, in the units of ``y``.
    h0 : float
        First trial step [s] (the step the last call proposed).
    max_steps : int
        Steps (accepted or not) after which the call gives up.

    Returns
    -------
    y : ndarray
        State at ``t_span[1]``.
    h : float
        Step proposed for the next call [s].
    steps : int
        Accepted steps (0 from an equilibrium, ``f(y) = 0``, which is the
        solution at every time).

    Raises
    ------
    StepSizeTooSmall
        If the step size falls to the round-off of time, or ``max_steps``
        is reached, without meeting the tolerance (the state at the failure
        time is in the exception's ``t``).
    OutsideDomain
        If ``f`` is undefined at the initial state.
    """
    t, t_end = (float(v) for v in t_span)
    F, J = f_and_jacobian(y)
    if not F.any():
        return y, h0, 0            # an equilibrium: it stays put, exactly
    h = min(h0, t_end - t)
    accepted = tries = 0
    seen = set()          # why the trial steps since the last accepted one failed
    while t < t_end:
        h_min = _C["H_MIN_REL"] * max(1.0, abs(t))
        if h < h_min or tries >= max_steps:
            reason = next(r for r in ("domain", "non-finite", "tolerance")
                          if r in seen or r == "tolerance")
            raise StepSizeTooSmall(f"no step of at least {h_min:.3g} s meets the tolerance "
                                   f"(after {tries} tries)", t, reason, y)
        proposed = h
        last = t_end - (t + h) <= _C["LAST_REL"] * max(1.0, abs(t_end))
        if last:
            h = t_end - t
        tries += 1
        try:
            y_new, correction = exprb32_step(f, y, F, J, h)
            scale = atol + rtol * np.maximum(np.abs(y), np.abs(y_new))
            err = math.sqrt(float(np.mean((correction / scale) ** 2)))
            if err <= 1.0:
                F_new, J_new = f_and_jacobian(y_new)
            if not math.isfinite(err):
                seen.add("non-finite")
        except OutsideDomain:
            err = math.inf
            seen.add("domain")
        if not math.isfinite(err):
            h *= _C["FAIL_SHRINK"]
            continue
        # The usual controller for an order-2 estimate: h ~ err^(-1/3).
        factor = (_C["GROW_MAX"] if err == 0.0 else
                  min(_C["GROW_MAX"], max(_C["SHRINK_MIN"], _C["SAFETY"] * err ** (-1.0 / 3.0))))
        if err <= 1.0:
            t = t_end if last else t + h
            y, F, J = y_new, F_new, J_new
            accepted += 1
            seen.clear()
            # A step cut short to land on t_end says nothing against the longer one.
            h = max(h * factor, proposed) if last and factor >= 1.0 else h * factor
        else:
            h *= min(factor, _C["REJECT_MAX"])
    return y, h, accepted
