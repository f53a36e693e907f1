"""Controller design: LQ gain, Lyapunov matrix, lifted multirate model (Eq. 3-12).

Each function is usable alone (like python-control's ``dare`` -> ``dlqr``):

- :func:`lq_gain` - F by ``control.dlqr`` (``u = -F x~``), in a balanced basis,
  refined by Newton steps;
- :func:`lyapunov_matrix` - P of Eq. 10 for a Schur-stable closed loop;
- :func:`lift` - ``A_m = A~^n`` and ``B_m`` of Eq. 8;
- :func:`mpc_weights` - X and Y of Eq. 12, and W for Delta V;
- :func:`design` - all of it from the design model, the rates and the weights.

The states mix metres and pascals (and kg/s in the delay states), so every
solve is done in a basis balanced by ``scipy.linalg.matrix_balance`` (powers
of two, hence exact). Every solution is refined by Newton steps and judged by its relative
residual (:mod:`controller_fmu.accuracy`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import matrix_balance, solve_discrete_lyapunov

from fmu_support.rules import AtLeast, WholeMultiple, check_rules, round_, var
from fmu_support.variables import refusal
from table_model.discretization import augment_delay, c2d_zoh, delay_steps
from table_model.model import DEFAULT_COEFFICIENTS, continuous_matrices

from .accuracy import (PBH_RTOL, UNIT_CIRCLE_TOL, check_accuracy, doubling_dare,
                       lyapunov_correction, lyapunov_residual, mode_text, newton_refine,
                       refined_solution, relative_residual, residual_bound, riccati_residual,
                       schur_stable, sym, unit_circle_modes_unseen, unseen_mode_text)
# The paper's weights live apart (no numpy, no scipy), for callers that only declare
# runs with them (cosim.paper.scenarios); re-exported here.
from .weights import PAPER_WEIGHTS, paper_weights

__all__ = ["Design", "lq_gain", "lyapunov_matrix", "lift", "mpc_weights", "design",
           "DELAY_RULES", "PAPER_WEIGHTS", "paper_weights"]

_L, _EXTRA, _T_U = var("L"), var("extra_delay"), var("T_u")
#: The joint rules of the delays (:mod:`fmu_support.rules`): :func:`design` applies them to
#: its arguments, and they are rules of the controller's parameters too
#: (:func:`controller_fmu.variables.settings_rules`, the FMUs' tables).
DELAY_RULES = (
    WholeMultiple("extra_delay_multiple_of_T_u", _EXTRA, _T_U,
                  "extra_delay: delay L = %r s is not an integer multiple of the period %r s "
                  "(L / period = %g)", (_EXTRA, _T_U, _EXTRA / _T_U)),
    AtLeast("some_delay", round_(_L / _T_U) + round_(_EXTRA / _T_U), 1,
            "the augmented model needs a delay of at least one input period "
            "(L + extra_delay = %r s, T_u = %r s)", (_L + _EXTRA, _T_U)),
)


def _balance(A):
    """Diagonal scaling s (powers of two) such that ``A / s[:, None] * s`` is balanced."""
    _, (scale, _) = matrix_balance(A, permute=False, separate=True)
    return scale


def lq_gain(At, Bt, Q, R):
    """Discrete LQ gain, ``u = -F x~`` (``control.dlqr`` in a balanced basis, refined).

    The solution of ``control.dlqr`` is refined by Newton steps
    (:func:`newton_refine`) in the balanced basis, and if that does not give
    an acceptable solution, the one of :func:`doubling_dare`; see the
    module's docstring for the rule the residual is judged by.

    Parameters
    ----------
    At : array_like, shape (n, n)
    Bt : array_like, shape (n, 1)
    Q : array_like, shape (n, n)
        State weight, diagonal, positive semidefinite.
    R : float
        Input weight, > 0.

    Returns
    -------
    F : ndarray, shape (1, n)
    S : ndarray, shape (n, n)
        Solution of the Riccati equation.
    residual : float
        Relative residual of the Riccati equation (:func:`relative_residual`).

    Raises
    ------
    ValueError
        If the pair is not stabilizable; if Q does not weight a mode on the
        unit circle at all (no stabilizing solution; the message names the q
        that would weight it); if the solve fails (an exception, a residual
        above :func:`residual_bound` or an unstable closed loop) and Q weights
        such a mode too little for an accurate solution (the message names
        them and the residual); or if the closed loop is not Schur stable. A
        residual above the bound alone is left to the caller
        (:func:`check_accuracy`).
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
        if abs(lam) >= 1 - UNIT_CIRCLE_TOL:
            sv = np.linalg.svd(np.hstack([Ah - lam * np.eye(len(Ah)), Bh]), compute_uv=False)
            if sv[-1] < PBH_RTOL * scale:
                raise ValueError(f"the design model is not stabilizable: the mode at "
                                 f"{mode_text(lam)} cannot be reached by the input (check b_u, and "
                                 f"k_m, c_m, Ae_m, k_pz, g_a, g_b, which carry it)")
    r = float(R)
    n = len(Ah)
    w = np.sqrt(np.abs(np.diag(Qh)))

    def unseen(rtol, head, mid, tail):
        for lam, fixes in unit_circle_modes_unseen(Ah, w, rtol):
            return ValueError(unseen_mode_text(head, lam, mid, "q", fixes, "(the states it moves)",
                                               tail, "q must weight a state it moves"))
        return None

    # Q must see every mode on the unit circle. With a zero weight on every state such a
    # mode moves there is no stabilizing solution, although the numerics may find one:
    # the air's integrator, which rounding puts just inside the circle, gives S = 0.
    problem = unseen(residual_bound(n), "the LQ design has no stabilizing solution: Q does not "
                     "weight", "", "must be > 0")
    if problem:
        raise problem
    # A weight too small for an accurate solution is named when the solve fails.
    too_little = ("the LQ design has no accurate stabilizing solution: Q weights", "must be larger")

    def step(S):
        res, M, F = riccati_residual(Ah, Bh, S, Qh, r)
        return relative_residual(res, M), lyapunov_correction((Ah - Bh @ F).T, res)

    def good(S, rho):
        return rho <= residual_bound(n) and schur_stable(Ah - Bh @ riccati_residual(
            Ah, Bh, S, Qh, r)[2])

    # python-control is imported here, not at the top: it takes about 2 s to import, which
    # every start of the command line (and every study worker) paid for no design at all.
    import control

    # control.dlqr; if Newton's method cannot make its solution a good one, the doubling
    # algorithm of the native build (which finds the stabilizing solution of some
    # nearly undetectable problems where dlqr fails).
    found, exc = refined_solution(
        (lambda: control.dlqr(Ah, Bh, Qh, Rm)[1], lambda: doubling_dare(Ah, Bh @ Bh.T / r, Qh)),
        step, good)
    if found is None:
        raise (unseen(PBH_RTOL, too_little[0], " too little", too_little[1])
               or ValueError(f"the design model is not stabilizable with this Q and R "
                             f"({exc})")) from exc
    Sh, rho = found
    _, _, Fh = riccati_residual(Ah, Bh, Sh, Qh, r)
    F = Fh / s
    S = Sh / np.outer(s, s)
    eig = np.abs(np.linalg.eigvals(At - Bt @ F)).max()
    if not (eig < 1 and rho <= residual_bound(n)):
        problem = unseen(PBH_RTOL, too_little[0],
                         f" too little (relative residual {rho:.3g} after Newton refinement, "
                         f"closed-loop spectral radius {eig:.6g})", too_little[1])
        if problem:
            raise problem
    if not eig < 1:
        raise ValueError(f"the LQ closed loop is not Schur stable (spectral radius {eig:.6g})")
    return F, S, rho


def lyapunov_matrix(Acl, Q_L=None):
    """P of Eq. 10: ``Acl' P Acl - P = -Q_L`` for a Schur-stable ``Acl``.

    Solved in the balanced basis by ``scipy.linalg.solve_discrete_lyapunov``,
    then refined while the residual decreases (at most :data:`NEWTON_STEPS`
    steps, each the same equation for the correction with the residual as the
    right-hand side).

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
        Relative residual of the Lyapunov equation (:func:`relative_residual`).
    """
    Acl = np.asarray(Acl, dtype=float)
    n = Acl.shape[0]
    Q_L = np.eye(n) if Q_L is None else np.asarray(Q_L, dtype=float)
    s = _balance(Acl)
    Ah = Acl / s[:, None] * s
    Qh = Q_L * np.outer(s, s)

    def step(P):
        res, M = lyapunov_residual(Ah, P, Qh)
        return relative_residual(res, M), lyapunov_correction(Ah.T, res)

    Ph, rho, _ = newton_refine(sym(solve_discrete_lyapunov(Ah.T, Qh)), step)
    P = sym(Ph / np.outer(s, s))
    d = 1.0 / np.sqrt(np.abs(np.diag(P)))
    if np.linalg.eigvalsh(P * np.outer(d, d)).min() <= 0:
        raise ValueError("the Lyapunov matrix P is not positive definite")
    return P, rho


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
    S : ndarray, shape (4 + d, 4 + d)
        Solution of the LQ design's Riccati equation (F is its gain).
    P : ndarray
        Lyapunov matrix of Eq. 10.
    Am, Bm : ndarray
        Lifted model (Eq. 8).
    X, Y, W : ndarray
        Cost weights (:func:`mpc_weights`).
    riccati_residual, lyapunov_residual : float
        Relative residuals of the two solves (:func:`relative_residual`), each
        at most :func:`residual_bound` of ``4 + d``.
    """

    T_u: float
    n: int
    d: int
    A: np.ndarray
    B: np.ndarray
    At: np.ndarray
    Bt: np.ndarray
    F: np.ndarray
    S: np.ndarray
    P: np.ndarray
    Am: np.ndarray
    Bm: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    W: np.ndarray
    riccati_residual: float
    lyapunov_residual: float


def design(coeffs=DEFAULT_COEFFICIENTS, T_u=0.005, n=4, L=0.02, extra_delay=0.0, q=None, R=1.0,
           Q_L=None, check=True):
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
    check : bool
        Judge the delays (:data:`DELAY_RULES`), ``q`` and ``R``; False when they
        were judged already (:class:`~controller_fmu.controller.MultirateController`
        after :meth:`~controller_fmu.controller.ControllerSettings.validate`).

    Returns
    -------
    Design
    """
    d_plant = delay_steps(L, T_u)
    if check:
        check_rules(DELAY_RULES, {"L": L, "extra_delay": extra_delay, "T_u": T_u})
    d = d_plant + delay_steps(extra_delay, T_u)
    if int(n) != n or n < 1:
        raise ValueError(f"n = T_y / T_u must be a positive integer, got {n!r}")
    n = int(n)
    q = paper_weights(21, d) if q is None else tuple(float(v) for v in q)
    if len(q) < 4 + d:
        raise ValueError(f"q needs {4 + d} entries (4 states + {d} delay states), got {len(q)}")
    q = q[:4 + d]
    if check:
        # Each q[j] by its check of the controller's variable table, the FMUs' words
        # (imported here: the table imports this module); beyond the table's N_Q entries,
        # by its last entry's.
        from .variables import N_Q, PARAMETERS
        for j, v in enumerate(q, start=1):
            entry = PARAMETERS[f"q[{min(j, N_Q)}]"]
            problem = refusal(f"q[{j}]", v, entry.unit, entry.check, entry.bound)
            if problem:
                raise ValueError(problem)
    if check and not (np.isfinite(R) and R > 0):
        raise ValueError(f"R = {R!r} must be > 0")
    A_c, B_c, _ = continuous_matrices(coeffs)
    A, B = c2d_zoh(A_c, B_c, T_u)
    At, Bt = augment_delay(A, B, d)
    F, S, ric = lq_gain(At, Bt, np.diag(q), R)
    P, lyap = lyapunov_matrix(At - Bt @ F, Q_L)
    Am, Bm = lift(At, Bt, n)
    X, Y, W = mpc_weights(Am, Bm, P)
    N = 4 + d
    data = (f"q[1..{N}], R and the design model (k_m, c_m, Ae_m, k_pz, g_a, g_b, b_u) at "
            f"T_u = {T_u!r} s with {d} delay states")
    check_accuracy(f"the Riccati solution of the LQ design (F) for {data}", ric, N)
    check_accuracy(f"the Lyapunov matrix P (Eq. 10) for {data}", lyap, N)
    return Design(T_u=float(T_u), n=n, d=d, A=A, B=B, At=At, Bt=Bt, F=F, S=S, P=P, Am=Am,
                  Bm=Bm, X=X, Y=Y, W=W, riccati_residual=ric, lyapunov_residual=lyap)
