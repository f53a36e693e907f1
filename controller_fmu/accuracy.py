"""Refined solutions of the design's Riccati and Lyapunov equations, and their check.

A solver's solution is refined by Newton's method in correction
form (Kleinman-Hewer): with the gain F of the current S, the correction ``E``
solves the closed-loop Lyapunov equation ``Acl' E Acl - E + Res(S) = 0``
(``Acl = A - B F``) and ``S + E`` is the next iterate; the steps go on while
the residual decreases, at most :data:`NEWTON_STEPS` of them. Each solution is
then judged by its *relative residual* (:func:`relative_residual`): the
largest ratio, entry by entry, of the residual to the same expression with
every matrix replaced by its absolute value -- the size of the terms that
cancel in it. That is the error the rounding of those terms alone can cause
(it does not change under any diagonal scaling of the states, so units do not
matter), and an exact solution rounded to double precision has one of a few
``eps``. A design is refused only if the refined residual stays above
:func:`residual_bound`, ``RESIDUAL_ULPS * N * eps`` for N states: then even
the solver plus Newton's method could not bring it to what the arithmetic
allows, which happens when the problem is too ill-conditioned for double
precision (a closed loop at the edge of stability) or has no stabilizing
solution at all.

Where the Riccati equation has no stabilizing solution because its weight
does not see a mode on the unit circle (the air's integrator at z = 1), the
dual PBH test says so and names the weights that would see it
(:func:`unit_circle_modes_unseen`). The native build
(``controller_fmu/native/design.c``) does the same with the constants
generated from this module into its config.h.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import LinAlgWarning, solve_discrete_lyapunov

__all__ = ["RESIDUAL_ULPS", "NEWTON_STEPS", "PBH_RTOL", "UNIT_CIRCLE_TOL", "relative_residual", "residual_bound",
           "check_accuracy", "riccati_residual", "lyapunov_residual", "newton_refine",
           "refined_solution", "doubling_dare", "unit_circle_modes_unseen", "unseen_mode_text",
           "mode_text", "sym", "schur_stable", "lyapunov_correction"]

#: Units of round-off per state that a refined relative residual may reach
#: (:func:`residual_bound`). Measured: the refined residuals of every design of
#: tests/test_design_accuracy.py are below 0.25 N eps.
RESIDUAL_ULPS = 64

#: Most Newton correction steps after the solver's solution (each one Lyapunov solve).
NEWTON_STEPS = 8

#: Singular value, relative to the largest, below which a PBH matrix counts as singular
#: (a mode the input cannot reach, or a weight too small for an accurate solution).
PBH_RTOL = 1e-10

#: An eigenvalue with ``||lambda| - 1| <=`` this counts as on the unit circle (and one
#: with ``|lambda| >= 1 -`` this as on or outside it) in the PBH tests.
UNIT_CIRCLE_TOL = 1e-9


def relative_residual(residual, magnitude):
    """``max |R_ij| / M_ij``: a residual relative to the terms it is computed from.

    Parameters
    ----------
    residual : ndarray
        The residual of an equation, computed in floating point.
    magnitude : ndarray
        The same expression with every matrix replaced by its absolute value
        and every difference by a sum (:func:`riccati_residual`,
        :func:`lyapunov_residual`); nonnegative.

    Returns
    -------
    float
        0 for an exact solution; a few ``eps`` for one the rounding of its
        terms explains; unchanged by any diagonal scaling of the states. An
        entry with ``M_ij = 0`` counts only if its residual is not 0; NaN
        counts as infinite.
    """
    residual = np.abs(np.asarray(residual, dtype=float))
    magnitude = np.asarray(magnitude, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(residual == 0, 0.0, residual / magnitude)
    ratio = np.where(np.isnan(ratio), np.inf, ratio)
    return float(ratio.max())


def residual_bound(n):
    """Largest acceptable relative residual of an ``n``-state Riccati or Lyapunov solution.

    ``RESIDUAL_ULPS * n * eps``: a residual the rounding of the equation's
    terms explains, with room for the ``n``-term sums of its products.

    Parameters
    ----------
    n : int
        Number of states of the equation.

    Returns
    -------
    float
    """
    return RESIDUAL_ULPS * int(n) * float(np.finfo(float).eps)


def riccati_residual(A, B, S, Q, R):
    """Residual of the control Riccati equation and the size of its terms.

    ``Res = A' S A - S - G' (R + B' S B)^-1 G + Q`` with ``G = B' S A``.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, 1)
    S : ndarray, shape (n, n)
        Symmetric.
    Q : ndarray, shape (n, n)
    R : float

    Returns
    -------
    Res : ndarray, shape (n, n)
    M : ndarray, shape (n, n)
        ``|A|' |S| |A| + |S| + |G|' |G| / (R + B' S B) + |Q|`` with
        ``|G| = |B|' |S| |A|`` (:func:`relative_residual`).
    F : ndarray, shape (1, n)
        The gain of S, ``(R + B' S B)^-1 G``.
    """
    SA = S @ A
    G = B.T @ SA
    den = float(R + (B.T @ S @ B)[0, 0])
    F = G / den
    Res = A.T @ SA - S - G.T @ F + Q
    aA, aS = np.abs(A), np.abs(S)
    aG = np.abs(B).T @ aS @ aA
    M = aA.T @ aS @ aA + aS + aG.T @ aG / abs(den) + np.abs(Q)
    return Res, M, F


def lyapunov_residual(Acl, P, Q_L):
    """Residual ``Acl' P Acl - P + Q_L`` and the size of its terms.

    Returns
    -------
    Res : ndarray
    M : ndarray
        ``|Acl|' |P| |Acl| + |P| + |Q_L|`` (:func:`relative_residual`).
    """
    aA, aP = np.abs(Acl), np.abs(P)
    return Acl.T @ P @ Acl - P + Q_L, aA.T @ aP @ aA + aP + np.abs(Q_L)


def sym(X):
    """``(X + X') / 2``."""
    return 0.5 * (X + X.T)


def schur_stable(A):
    """Whether every eigenvalue of A is inside the unit circle."""
    return bool(np.abs(np.linalg.eigvals(A)).max() < 1)


def unit_circle_modes_unseen(A, w, rtol):
    """Modes of ``A`` on the unit circle that the diagonal weight ``diag(w)`` does not see.

    The PBH test of ``(A, diag(w))``: ``lambda`` (on the unit circle to
    :data:`UNIT_CIRCLE_TOL`) is
    unseen when ``[A - lambda I; diag(w)]`` is singular -- its smallest singular
    value below ``rtol`` times the largest of ``[A; diag(w)]`` --, i.e. an
    eigenvector of lambda has no entry where ``w`` is nonzero. A Riccati equation
    with weight ``diag(w)^2`` has no stabilizing solution then.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    w : ndarray, shape (n,)
        Nonnegative.
    rtol : float
        :func:`residual_bound` asks whether the weight is zero to the
        arithmetic's accuracy (the first check, before a solve); :data:`PBH_RTOL`
        whether it is too small for an accurate solution (asked when the solve
        failed).

    Returns
    -------
    list of (complex, list of int)
        Each unseen mode, with the indices j (0-based) for which a weight
        ``w_j`` as large as the largest singular value of ``[A; diag(w)]``
        would see it.
    """
    n = len(A)
    scale = np.linalg.norm(np.vstack([A, np.diag(w)]), 2)
    found = []

    def sigma_min(lam, weights):
        M = np.vstack([A - lam * np.eye(n), np.diag(weights).astype(complex)])
        return np.linalg.svd(M, compute_uv=False)[-1]

    for lam in np.linalg.eigvals(A):
        if abs(abs(lam) - 1) <= UNIT_CIRCLE_TOL and sigma_min(lam, w) < rtol * scale:
            fixes = [j for j in range(n) if sigma_min(lam, np.where(np.arange(n) == j, scale, w))
                     >= rtol * scale]
            found.append((complex(lam), fixes))
    return found


def unseen_mode_text(head, lam, mid, name, fixes, states, tail, otherwise):
    """The message about a mode :func:`unit_circle_modes_unseen` found (both builds' words).

    ``"{head} the mode at {lambda} (|z| = ...){mid}; one of {name}[j], ... {states}
    {tail}"``, or ``...; {otherwise}`` when no single weight would see it.
    """
    return (f"{head} the mode at {mode_text(lam)}{mid}; "
            + ("one of " + ", ".join(f"{name}[{j + 1}]" for j in fixes) + f" {states} {tail}"
               if fixes else otherwise))


def mode_text(lam):
    """``lambda (|z| = ...)`` as the messages write a mode."""
    return f"{complex(lam):.6g} (|z| = {abs(lam):.6g})"


def lyapunov_correction(A, Res):
    """E of ``A E A' - E + Res = 0`` (``scipy.linalg.solve_discrete_lyapunov``), or None.

    None when A is not Schur stable (no Newton correction exists) or the solve
    fails; an ill-conditioned solve's ``LinAlgWarning``, raised as an error
    under a strict warnings filter, counts as a failure too: the refinement
    ends and the residual decides.
    """
    if not schur_stable(A):
        return None
    try:
        return solve_discrete_lyapunov(A, sym(Res))
    except (np.linalg.LinAlgError, LinAlgWarning, ValueError):
        return None


def newton_refine(S, step, max_steps=NEWTON_STEPS):
    """Newton (Kleinman-Hewer) correction steps while the relative residual decreases.

    Parameters
    ----------
    S : ndarray
        The solver's solution.
    step : callable
        ``step(S) -> (rho, E)``: the relative residual of S and its Newton
        correction (None if none can be computed).
    max_steps : int

    Returns
    -------
    S : ndarray
        The iterate with the smallest relative residual.
    rho : float
        Its relative residual.
    steps : int
        Corrections taken.
    """
    rho, E = step(S)
    steps = 0
    while steps < max_steps and E is not None and rho > 0:
        S_next = sym(S + E)
        rho_next, E_next = step(S_next)
        if not rho_next < rho:
            break
        S, rho, E = S_next, rho_next, E_next
        steps += 1
    return S, rho, steps


def doubling_dare(A, G, Q, max_steps=100):
    """Stabilizing X of ``X = A' X (I + G X)^-1 A + Q`` by structure-preserving doubling.

    The discrete Riccati equation with ``G = B R^-1 B'``; the native build's
    solver (``la_dare_sda``), here the second solver after the library's.

    Parameters
    ----------
    A, G, Q : ndarray, shape (n, n)
        ``G`` and ``Q`` symmetric positive semidefinite.
    max_steps : int

    Returns
    -------
    ndarray, shape (n, n)

    Raises
    ------
    ValueError
        If the iteration does not converge (relative change <= 1e-15) or
        leaves the finite numbers.
    """
    I = np.eye(len(A))
    Ak, Gk, Hk = A, G, Q
    for _ in range(max_steps):
        W = I + Gk @ Hk
        WA, WG = np.linalg.solve(W, Ak), np.linalg.solve(W, Gk)
        Gn = Gk + sym(Ak @ WG @ Ak.T)
        Hn = Hk + sym(Ak.T @ (Hk @ WA))
        d = np.sqrt(np.abs(np.outer(np.diag(Hk), np.diag(Hk))))
        d[d == 0] = 1.0
        change = float(np.max(np.abs(Hn - Hk) / d))
        Ak, Gk, Hk = Ak @ WA, Gn, Hn
        if not np.all(np.isfinite(Hk)):
            break
        if change <= 1e-15:
            return Hk
    raise ValueError("the doubling iteration did not converge")


def refined_solution(solvers, step, good):
    """The first solver's solution that Newton steps make good, else the best one.

    Parameters
    ----------
    solvers : sequence of callable
        Each returns a solution (or raises).
    step : callable
        As for :func:`newton_refine`.
    good : callable
        ``good(S, rho)``: whether a refined solution is acceptable.

    Returns
    -------
    found : (ndarray, float) or None
        The refined solution and its relative residual; None if every solver raised.
    error : Exception or None
        The last solver's exception.
    """
    best, error = None, None
    for solve in solvers:
        try:
            S0 = np.asarray(solve(), dtype=float)
        except Exception as exc:  # noqa: BLE001 - slycot or scipy: several exception types
            error = exc
            continue
        if not np.all(np.isfinite(S0)):
            continue
        S, rho, _ = newton_refine(sym(S0), step)
        if good(S, rho):
            return (S, rho), None
        if best is None or rho < best[1]:
            best = (S, rho)
    return best, error


def check_accuracy(what, residual, n):
    """Raise ValueError unless a relative residual is within :func:`residual_bound`.

    Parameters
    ----------
    what : str
        The solution and the parameters it is computed from, for the message.
    residual : float
        Its relative residual after refinement.
    n : int
        Number of states of the equation.
    """
    bound = residual_bound(n)
    if not residual <= bound:
        raise ValueError(f"{what} is inaccurate: relative residual {residual:.3g} after Newton "
                         f"refinement, above {bound:.3g} ({RESIDUAL_ULPS} x {n} states x eps); "
                         f"the problem is too ill-conditioned for double precision, or has no "
                         f"stabilizing solution")
