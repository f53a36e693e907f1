"""Controller design: LQ gain, Lyapunov matrix, lifted multirate model (Eq. 3-12).

Each function is usable alone (like python-control's ``dare`` -> ``dlqr``):

- :func:`lq_gain` - F by ``control.dlqr`` (``u = -F x~``), in a balanced basis;
- :func:`lyapunov_matrix` - P of Eq. 10 for a Schur-stable closed loop;
- :func:`lift` - ``A_m = A~^n`` and ``B_m`` of Eq. 8;
- :func:`mpc_weights` - X and Y of Eq. 12, and W for Delta V;
- :func:`design` - all of it from the design model, the rates and the weights.

The states mix metres and pascals (and kg/s in the delay states), so every
solve is done in a basis balanced by ``scipy.linalg.matrix_balance`` (powers
of two, hence exact), and each result is checked by its residual, scaled by
the diagonal of the solution so that small and large entries count alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from scipy.linalg import matrix_balance, solve_discrete_lyapunov

from table_model.discretization import augment_delay, c2d_zoh, delay_steps
from table_model.model import DEFAULT_COEFFICIENTS, continuous_matrices

__all__ = ["Design", "lq_gain", "lyapunov_matrix", "lift", "mpc_weights", "design",
           "scaled_residual", "PAPER_WEIGHTS", "paper_weights", "RESIDUAL_TOLERANCE"]

#: Largest acceptable scaled residual of a Riccati or Lyapunov solution.
RESIDUAL_TOLERANCE = 1e-8

#: Diagonals of Q from the paper: physical states, then the weight of every delay state.
PAPER_WEIGHTS = {
    17: ((1e3, 4e5, 9.5e-6, 9.5e-6), 1e7),     # conventional, simulation (Sec. 5.1.1)
    21: ((1e9, 1e7, 5e-5, 5e-5), 1e7),         # proposed, simulation (Sec. 5.1.2)
    27: ((4e7, 5e6, 1e-6, 1e-6), 10.0),        # conventional, experiment (Sec. 6.3)
    28: ((4e4, 2.6e6, 1e-5, 1e-5), 10.0),      # proposed, experiment (Sec. 6.3)
}


def paper_weights(equation, n_delay_states):
    """Diagonal of Q from the paper's equation 17, 21, 27 or 28.

    Parameters
    ----------
    equation : {17, 21, 27, 28}
    n_delay_states : int
        Number of delay states d of the augmented model; each gets the
        paper's delay weight (all of them are equal in the paper).

    Returns
    -------
    tuple of float, length ``4 + n_delay_states``
    """
    if equation not in PAPER_WEIGHTS:
        raise ValueError(f"the paper gives Q in Eq. {sorted(PAPER_WEIGHTS)}, not Eq. {equation}")
    physical, delay = PAPER_WEIGHTS[equation]
    return tuple(physical) + (delay,) * int(n_delay_states)


def scaled_residual(residual, solution):
    """``max |R_ij| / sqrt(|S_ii S_jj|)``: a residual that does not care about units."""
    d = np.sqrt(np.abs(np.diag(solution)))
    d[d == 0] = 1.0
    return float(np.max(np.abs(residual / np.outer(d, d))))


def _balance(A):
    """Diagonal scaling s (powers of two) such that ``A / s[:, None] * s`` is balanced."""
    _, (scale, _) = matrix_balance(A, permute=False, separate=True)
    return scale


def lq_gain(At, Bt, Q, R):
    """Discrete LQ gain, ``u = -F x~`` (``control.dlqr`` in a balanced basis).

    Parameters
    ----------
    At : array_like, shape (n, n)
    Bt : array_like, shape (n, 1)
    Q : array_like, shape (n, n)
        State weight, symmetric positive semidefinite.
    R : float
        Input weight, > 0.

    Returns
    -------
    F : ndarray, shape (1, n)
    S : ndarray, shape (n, n)
        Solution of the Riccati equation.
    residual : float
        Scaled residual of the Riccati equation.

    Raises
    ------
    ValueError
        If the pair is not stabilizable or the closed loop is not Schur stable.
    """
    At = np.asarray(At, dtype=float)
    Bt = np.asarray(Bt, dtype=float).reshape(At.shape[0], -1)
    Q = np.asarray(Q, dtype=float)
    Rm = np.atleast_2d(float(R))
    s = _balance(At)
    Ah = At / s[:, None] * s
    Bh = Bt / s[:, None]
    Qh = Q * np.outer(s, s)
    # PBH test: every eigenvalue on or outside the unit circle must be controllable.
    scale = np.linalg.norm(np.hstack([Ah, Bh]), 2)
    for lam in np.linalg.eigvals(Ah):
        if abs(lam) >= 1 - 1e-9:
            sv = np.linalg.svd(np.hstack([Ah - lam * np.eye(len(Ah)), Bh]), compute_uv=False)
            if sv[-1] < 1e-10 * scale:
                raise ValueError(f"the design model is not stabilizable: the mode at "
                                 f"{complex(lam):.6g} (|z| = {abs(lam):.6g}) cannot be reached "
                                 f"by the input (check b_u)")
    try:
        Kh, Sh, _ = control.dlqr(Ah, Bh, Qh, Rm)
    except Exception as exc:  # slycot or scipy: several exception types
        raise ValueError(f"the design model is not stabilizable with this Q and R ({exc})") from exc
    F = np.asarray(Kh) / s
    S = np.asarray(Sh) / np.outer(s, s)
    eig = np.abs(np.linalg.eigvals(At - Bt @ F)).max()
    if not eig < 1:
        raise ValueError(f"the LQ closed loop is not Schur stable (spectral radius {eig:.6g})")
    G = Bt.T @ S @ At
    res = At.T @ S @ At - S - G.T @ np.linalg.solve(Rm + Bt.T @ S @ Bt, G) + Q
    return F, S, scaled_residual(res, S)


def lyapunov_matrix(Acl, Q_L=None):
    """P of Eq. 10: ``Acl' P Acl - P = -Q_L`` for a Schur-stable ``Acl``.

    Parameters
    ----------
    Acl : array_like, shape (n, n)
        Closed-loop matrix ``A~ - B~ F``.
    Q_L : array_like, shape (n, n), optional
        Positive definite right-hand side; the paper uses the identity.

    Returns
    -------
    P : ndarray, shape (n, n)
        Symmetric positive definite.
    residual : float
        Scaled residual of the Lyapunov equation.
    """
    Acl = np.asarray(Acl, dtype=float)
    n = Acl.shape[0]
    Q_L = np.eye(n) if Q_L is None else np.asarray(Q_L, dtype=float)
    s = _balance(Acl)
    Ah = Acl / s[:, None] * s
    Ph = solve_discrete_lyapunov(Ah.T, Q_L * np.outer(s, s))
    P = Ph / np.outer(s, s)
    P = 0.5 * (P + P.T)
    res = Acl.T @ P @ Acl - P + Q_L
    d = 1.0 / np.sqrt(np.abs(np.diag(P)))
    if np.linalg.eigvalsh(P * np.outer(d, d)).min() <= 0:
        raise ValueError("the Lyapunov matrix P is not positive definite")
    return P, scaled_residual(res, P)


def lift(At, Bt, n):
    """Lifted model of Eq. 8 over ``n`` input periods.

    Returns
    -------
    Am : ndarray, shape (N, N)
        ``A~^n``.
    Bm : ndarray, shape (N, n)
        ``[A~^(n-1) B~, ..., A~ B~, B~]``.
    """
    At = np.asarray(At, dtype=float)
    Bt = np.asarray(Bt, dtype=float).reshape(-1, 1)
    cols = [Bt[:, 0]]
    for _ in range(n - 1):
        cols.append(At @ cols[-1])
    return np.linalg.matrix_power(At, n), np.column_stack(cols[::-1])


def mpc_weights(Am, Bm, P):
    """Weights of the cost of Eq. 12 and of Delta V (Eq. 16).

    ``J(U) = 2 x' Y U + U' X U`` and ``Delta V(U) = J(U) + x' W x``.

    Returns
    -------
    X : ndarray, shape (n, n)
        ``Bm' P Bm``.
    Y : ndarray, shape (N, n)
        ``Am' P Bm``.
    W : ndarray, shape (N, N)
        ``Am' P Am - P``.
    """
    X = Bm.T @ P @ Bm
    return 0.5 * (X + X.T), Am.T @ P @ Bm, Am.T @ P @ Am - P


@dataclass(frozen=True)
class Design:
    """Everything the control laws need, computed once at initialization.

    Attributes
    ----------
    T_u : float
        Input period and period of the design model [s].
    n : int
        Input periods per measurement, ``T_y / T_u``.
    d : int
        Delay states in the augmented model, ``(L + extra_delay) / T_u``.
    A, B : ndarray
        ZOH model of the plant at ``T_u`` (4 x 4, 4 x 1).
    At, Bt : ndarray
        Delay-augmented model (Eq. 3-4).
    F : ndarray, shape (1, 4 + d)
        LQ gain, ``u = -F x~``.
    P : ndarray
        Lyapunov matrix of Eq. 10.
    Am, Bm : ndarray
        Lifted model (Eq. 8).
    X, Y, W : ndarray
        Cost weights (:func:`mpc_weights`).
    riccati_residual, lyapunov_residual : float
        Scaled residuals of the two solves.
    """

    T_u: float
    n: int
    d: int
    A: np.ndarray
    B: np.ndarray
    At: np.ndarray
    Bt: np.ndarray
    F: np.ndarray
    P: np.ndarray
    Am: np.ndarray
    Bm: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    W: np.ndarray
    riccati_residual: float
    lyapunov_residual: float


def design(coeffs=DEFAULT_COEFFICIENTS, T_u=0.005, n=4, L=0.02, extra_delay=0.0, q=None, R=1.0,
           Q_L=None):
    """Design the controller of Sec. 4-5 from the design model.

    Parameters
    ----------
    coeffs : PlantCoefficients
        The controller's design model.
    T_u : float
        Input period [s] (T_s of the conventional method).
    n : int
        Input periods per measurement period, ``T_y / T_u``.
    L : float
        Transport delay of the design model [s], an integer multiple of ``T_u``.
    extra_delay : float
        Delay the co-simulation master adds between the controller output and
        the plant input [s], an integer multiple of ``T_u``; folded into the
        delay states.
    q : sequence of float
        Diagonal of Q, at least ``4 + d`` entries (extra entries are ignored);
        default: Eq. 21 with every delay state weighted 1e7.
    R : float
        Input weight, > 0.
    Q_L : array_like, optional
        Right-hand side of Eq. 10; default the identity.

    Returns
    -------
    Design
    """
    d_plant = delay_steps(L, T_u)
    try:
        d_extra = delay_steps(extra_delay, T_u)
    except ValueError as exc:
        raise ValueError(f"extra_delay: {exc}") from None
    d = d_plant + d_extra
    if d < 1:
        raise ValueError("the augmented model needs a delay of at least one input period "
                         f"(L + extra_delay = {L + extra_delay!r} s, T_u = {T_u!r} s)")
    if int(n) != n or n < 1:
        raise ValueError(f"n = T_y / T_u must be a positive integer, got {n!r}")
    n = int(n)
    q = paper_weights(21, d) if q is None else tuple(float(v) for v in q)
    if len(q) < 4 + d:
        raise ValueError(f"q needs {4 + d} entries (4 states + {d} delay states), got {len(q)}")
    q = q[:4 + d]
    for j, v in enumerate(q):
        if not (np.isfinite(v) and v >= 0):
            raise ValueError(f"q[{j + 1}] = {v!r} must be finite and >= 0 (Q positive semidefinite)")
    if not (np.isfinite(R) and R > 0):
        raise ValueError(f"R = {R!r} must be > 0")
    A_c, B_c, _ = continuous_matrices(coeffs)
    A, B = c2d_zoh(A_c, B_c, T_u)
    At, Bt = augment_delay(A, B, d)
    F, _, ric = lq_gain(At, Bt, np.diag(q), R)
    P, lyap = lyapunov_matrix(At - Bt @ F, Q_L)
    Am, Bm = lift(At, Bt, n)
    X, Y, W = mpc_weights(Am, Bm, P)
    for name, res in (("Riccati", ric), ("Lyapunov", lyap)):
        if not res < RESIDUAL_TOLERANCE:
            raise ValueError(f"the {name} solution is inaccurate (scaled residual {res:.3g})")
    return Design(T_u=float(T_u), n=n, d=d, A=A, B=B, At=At, Bt=Bt, F=F, P=P, Am=Am, Bm=Bm,
                  X=X, Y=Y, W=W, riccati_residual=ric, lyapunov_residual=lyap)
