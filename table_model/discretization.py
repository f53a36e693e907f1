"""Exact zero-order-hold discretization and the delay augmentation (Eq. 2-4).

The table's matrices are badly scaled (entries from 1e-4 to 3e9: metres next
to pascals), and a matrix exponential of such a matrix loses accuracy in its
small entries: without balancing, scipy's ``expm`` of the 10 s transition is
off by 1e-9 relative in its largest entries, and a C implementation of the
same algorithm already by 1e-8 at 1 ms. The exponential is therefore computed
in the basis balanced by LAPACK ``dgebal`` (scaling only): ``D`` is a diagonal
of powers of two, so ``D^-1 M D`` and the way back are exact, and the balanced
matrix has entries of comparable size, whose exponential is accurate entry by
entry. The native builds (``table_model/native/dense.c``) compute the same
balanced exponential, so both builds agree to round-off.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm, matrix_balance

from .timegrid import TIME_RTOL, whole_multiple

__all__ = ["c2d_zoh", "expm_balanced", "delay_steps", "augment_delay"]


def expm_balanced(M):
    """Matrix exponential in the balanced basis, ``D expm(D^-1 M D) D^-1``.

    ``D = diag(scale)`` is the diagonal scaling of LAPACK ``dgebal`` without
    permutation (powers of two, so the change of basis adds no round-off).

    Parameters
    ----------
    M : array_like, shape (k, k)
        A finite square matrix (dimensionless: a system matrix times a time).

    Returns
    -------
    ndarray, shape (k, k)
        ``expm(M)``.
    """
    M = np.asarray(M, dtype=float)
    if M.ndim != 2 or M.shape[0] != M.shape[1]:
        raise ValueError(f"M must be a square matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError("M must be finite, got a NaN or infinite entry")
    _, (scale, _) = matrix_balance(M, permute=False, separate=True)
    balanced = M / scale[:, None] * scale
    return scale[:, None] * expm(balanced) / scale


def c2d_zoh(A, B, dt):
    """Discretize ``dx/dt = A x + B u`` with a zero-order hold.

    Uses the matrix exponential of the augmented matrix ``[[A, B], [0, 0]] dt``,
    which is exact for piecewise-constant inputs, computed in the balanced
    basis (:func:`expm_balanced`) so that every entry is accurate to round-off
    even when the entries of ``A`` and ``B`` span many orders of magnitude.

    Parameters
    ----------
    A : array_like, shape (n, n)
        Continuous system matrix [1/s].
    B : array_like, shape (n, m)
        Continuous input matrix.
    dt : float
        Hold period [s], ``dt >= 0``.

    Returns
    -------
    Ad : ndarray, shape (n, n)
        ``expm(A dt)``.
    Bd : ndarray, shape (n, m)
        ``integral_0^dt expm(A s) ds B``.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B[:, None]
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"A must be square, got shape {A.shape}")
    if B.shape[0] != n:
        raise ValueError(f"B must have {n} rows like A, got shape {B.shape}")
    if not (math.isfinite(dt) and dt >= 0):
        raise ValueError(f"dt must be a finite period >= 0 s, got {dt!r}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise ValueError("A and B must be finite, got a NaN or infinite entry")
    m = B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    with np.errstate(over="ignore"):
        M = M * dt
    if not np.all(np.isfinite(M)):
        raise ValueError(f"[[A, B], [0, 0]] dt overflows for dt = {dt!r} s "
                         f"(largest |A|, |B| entry {max(abs(A).max(), abs(B).max()):g})")
    E = expm_balanced(M)
    return E[:n, :n], E[:n, n:]


def delay_steps(L, dt, rtol=TIME_RTOL):
    """Number of whole periods in a transport delay, ``d = L / dt``.

    Parameters
    ----------
    L : float
        Transport delay [s], ``L >= 0``.
    dt : float
        Sampling period [s], ``dt > 0``.
    rtol : float
        Relative tolerance on ``L / dt`` being an integer.

    Returns
    -------
    int
        ``d`` such that ``L = d dt``.

    Raises
    ------
    ValueError
        If ``L`` is not a non-negative integer multiple of ``dt``.
    """
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"sampling period must be > 0 s, got {dt!r}")
    if not (math.isfinite(L) and L >= 0):
        raise ValueError(f"delay L must be >= 0 s, got {L!r}")
    d = whole_multiple(L, dt, rtol)
    if d is None:
        raise ValueError(
            f"delay L = {L!r} s is not an integer multiple of the period {dt!r} s "
            f"(L / period = {L / dt:.6g})")
    return d


def augment_delay(Ad, Bd, d):
    """Delay-augmented model of Eq. 3-4.

    ``x~[k] = [x[k], u[k-d], u[k-d+1], ..., u[k-1]]`` and
    ``x~[k+1] = A~ x~[k] + B~ u[k]``. For ``d = 0`` the model is returned
    unchanged.

    Parameters
    ----------
    Ad : array_like, shape (N, N)
        Discrete system matrix.
    Bd : array_like, shape (N, 1)
        Discrete input matrix of the single input.
    d : int
        Delay in periods, ``d >= 0``.

    Returns
    -------
    At : ndarray, shape (N + d, N + d)
    Bt : ndarray, shape (N + d, 1)
    """
    Ad = np.atleast_2d(np.asarray(Ad, dtype=float))
    Bd = np.asarray(Bd, dtype=float).reshape(-1, 1)
    N = Ad.shape[0]
    if Bd.shape[0] != N:
        raise ValueError(f"Bd must have {N} rows like Ad, got shape {Bd.shape}")
    if int(d) != d or d < 0:
        raise ValueError(f"delay d must be an integer >= 0, got {d!r}")
    d = int(d)
    if d == 0:
        return Ad.copy(), Bd.copy()
    n = N + d
    At = np.zeros((n, n))
    At[:N, :N] = Ad
    At[:N, N] = Bd[:, 0]               # the oldest stored input acts now
    At[N:n - 1, N + 1:n] = np.eye(d - 1)  # shift the input history by one
    Bt = np.zeros((n, 1))
    Bt[-1, 0] = 1.0
    return At, Bt
