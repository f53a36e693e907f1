"""Kalman filter of Sec. 6.2 (Eq. 22-26) for a multirate loop.

The filter's model is the plant at the input period ``T_u`` (``A_2`` at 5 ms
for the proposed method, ``A_1`` at 20 ms for the conventional one), with
process noise covariance ``R_v`` per model step. Measurements arrive every
``n`` model steps (``T_y = n T_u``): between them the filter predicts through
the ``n`` known, delayed inputs, and it corrects once per measurement.

The steady-state gain therefore comes from the Riccati equation (Eq. 24) of
the measurement-period system: ``A_n = A^n`` and the process noise summed over
the ``n`` steps, ``Q_n = sum_j A^j R_v A^j'``. For ``n = 1`` this is Eq. 24
itself. ``K = P C' (C P C' + R_e)^-1`` (Eq. 23) with ``C = I`` and P the
prior (predicted) covariance, so that Eq. 22 gives the filtered estimate.

The solution of ``scipy.linalg.solve_discrete_are`` (or, if Newton's method
cannot make it acceptable, of the doubling algorithm) is refined by Newton
steps and judged by its relative residual, as the controller's design is
(:mod:`controller_fmu.accuracy`); the Newton correction of the filter equation
solves ``A_f E A_f' - E + Res = 0`` with the filter's closed loop
``A_f = A_n (I - K)``.

Two readings of the paper are selectable (see ``docs/interpretations.md``):
the gain of Eq. 24 taken literally, with ``A = A_2`` and ``R_v`` once,
although the correction happens only every ``n`` steps, is ``kalman_gain(A,
R_v, R_e, n=1)``; and the filter may start without a prior
(``KalmanFilter(..., x0=None)``), taking the first finite measurement as its
estimate instead of predicting from the equilibrium.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are

from .accuracy import (PBH_RTOL, check_accuracy, doubling_dare, lyapunov_correction,
                       refined_solution, relative_residual, residual_bound,
                       unit_circle_modes_unseen, unseen_mode_text)

__all__ = ["kalman_gain", "KalmanFilter", "R_V_PAPER"]

#: The paper's process noise covariance per model step (Eq. 26).
R_V_PAPER = (1e-13, 1e-7, 0.5, 1.0)


def kalman_gain(A, R_v, R_e, n=1):
    """Steady-state gain of a filter that corrects every ``n`` steps of ``A``.

    Parameters
    ----------
    A : array_like, shape (4, 4)
        Model at the input period.
    R_v : array_like, shape (4, 4)
        Process noise covariance per step of ``A``.
    R_e : array_like, shape (4, 4)
        Measurement noise covariance (C = I).
    n : int
        Model steps per measurement.

    Returns
    -------
    K : ndarray, shape (4, 4)
        Gain of the correction ``x+ = x- + K (y - x-)``.
    P : ndarray, shape (4, 4)
        Steady-state prior covariance.
    residual : float
        Relative residual of the Riccati equation
        (:func:`controller_fmu.accuracy.relative_residual`), at most
        :func:`controller_fmu.accuracy.residual_bound` of 4.

    Raises
    ------
    ValueError
        If R_e is not positive definite, or the refined solution is
        inaccurate; when the process noise does not excite a mode on the unit
        circle (then there is no stabilizing gain), the message says so and
        names the R_v that would excite it.
    """
    A = np.asarray(A, dtype=float)
    R_v = np.asarray(R_v, dtype=float)
    R_e = np.asarray(R_e, dtype=float)
    An = np.eye(A.shape[0])
    Qn = np.zeros_like(A)
    for _ in range(int(n)):
        Qn = Qn + An @ R_v @ An.T
        An = A @ An
    # Work in units of the measurement noise: x = S xs with S = sqrt(diag(R_e)).
    s = np.sqrt(np.diag(R_e))
    if not np.all(s > 0):
        raise ValueError("the measurement noise covariance R_e must be positive definite")
    As = An / s[:, None] * s
    Qs = Qn / np.outer(s, s)
    Rs = R_e / np.outer(s, s)
    I = np.eye(len(s))

    def terms(P):
        # the prior covariance P, its gain and the residual A_n post A_n' + Q_n - P
        K = np.linalg.solve(P + Rs, P).T          # P (P + R)^-1, both symmetric
        post = P - K @ P
        res = As @ post @ As.T + Qs - P
        aA, aP = np.abs(As), np.abs(P)
        M = aA @ (aP + np.abs(K) @ aP) @ aA.T + np.abs(Qs) + aP
        return res, M, K

    def step(P):
        res, M, K = terms(P)
        return relative_residual(res, M), lyapunov_correction(As @ (I - K), res)

    Av = A / s[:, None] * s
    wv = np.sqrt(np.abs(np.diag(R_v))) / s

    def unexcited(rtol, head, mid, tail):
        # The dual PBH test on A and R_v: a mode of A_n = A^n on the circle is one of A,
        # and Q_n sees it iff R_v does.
        for lam, fixes in unit_circle_modes_unseen(Av.T, wv, rtol):
            return ValueError(unseen_mode_text(head, lam, mid, "R_v", fixes,
                                               "(the states whose noise reaches it)", tail,
                                               "R_v must excite a state it moves"))
        return None

    # The noise must excite every mode on the unit circle (else no stabilizing gain).
    problem = unexcited(residual_bound(len(s)), "the Kalman filter has no stabilizing gain: the "
                        "process noise R_v does not excite", "", "must be > 0")
    if problem:
        raise problem
    too_little = ("the Kalman filter has no accurate stabilizing gain: the process noise R_v "
                  "excites", "must be larger")
    def good(P, rho):
        return rho <= residual_bound(len(s)) and bool(
            np.abs(np.linalg.eigvals(As @ (I - terms(P)[2]))).max() < 1)

    # scipy's solver for the dual (filter) equation; the doubling algorithm if Newton's
    # method cannot make its solution a good one.
    found, exc = refined_solution(
        (lambda: solve_discrete_are(As.T, I, Qs, Rs),
         lambda: doubling_dare(As.T, np.linalg.inv(Rs), Qs)), step, good)
    if found is None:
        raise (unexcited(PBH_RTOL, too_little[0], " too little", too_little[1])
               or ValueError(f"the Kalman filter's Riccati equation has no solution for R_v "
                             f"and R_e ({exc})")) from exc
    Ps, residual = found
    if not residual <= residual_bound(len(s)):
        problem = unexcited(PBH_RTOL, too_little[0], f" too little (relative residual "
                            f"{residual:.3g} after Newton refinement)", too_little[1])
        if problem:
            raise problem
    P = Ps * np.outer(s, s)
    P = 0.5 * (P + P.T)
    K = P @ np.linalg.inv(P + R_e)
    check_accuracy("the Kalman filter's Riccati solution for R_v, R_e and the design model "
                   "(k_m, c_m, Ae_m, k_pz, g_a, g_b, b_u)", residual, len(s))
    return K, P, residual


class KalmanFilter:
    """Predict through known delayed inputs, correct once per measurement.

    Parameters
    ----------
    A, B : ndarray
        Model at the input period (4 x 4, 4 x 1).
    K : ndarray, shape (4, 4)
        Gain from :func:`kalman_gain`.
    x0 : array_like, shape (4,), or None
        Prior estimate before the first measurement; the plant is assumed to
        start at rest, so the default is 0. None: no prior, the first finite
        measurement becomes the estimate.

    Attributes
    ----------
    x : ndarray, shape (4,)
        Estimate at the last measurement instant; all NaN while the filter
        has no prior yet (``x0 = None`` and no finite measurement so far), so
        that this state survives saving and restoring as a plain vector.
    """

    def __init__(self, A, B, K, x0=(0.0, 0.0, 0.0, 0.0)):
        self.A = np.asarray(A, dtype=float)
        self.B = np.asarray(B, dtype=float).reshape(-1)
        self.K = np.asarray(K, dtype=float)
        self.x = np.full(self.A.shape[0], np.nan) if x0 is None else np.array(x0, dtype=float)

    @property
    def has_prior(self):
        """Whether the filter has an estimate to predict from."""
        return bool(np.all(np.isfinite(self.x)))

    def predict(self, u_acting):
        """Prior estimate after the model steps with the given acting inputs [kg/s]."""
        x = self.x
        for u in u_acting:
            x = self.A @ x + self.B * u
        return x

    def update(self, u_acting, y):
        """Advance to the next measurement instant and correct with ``y``.

        Parameters
        ----------
        u_acting : sequence of float
            Flow acting on the plant in each model step since the last
            measurement (the commands, delayed).
        y : array_like, shape (4,) or None
            Measurement; None (or non-finite) predicts without correcting.

        Returns
        -------
        ndarray, shape (4,)
            The new estimate (all NaN while there is no prior and no finite
            measurement yet).
        """
        measured = y is not None and bool(np.all(np.isfinite(y)))
        if not self.has_prior:
            # No prior: the first finite measurement is the estimate.
            if measured:
                self.x = np.array(y, dtype=float)
            return self.x.copy()
        prior = self.predict(u_acting)
        if not measured:
            self.x = prior
        else:
            self.x = prior + self.K @ (np.asarray(y, dtype=float) - prior)
        return self.x.copy()
