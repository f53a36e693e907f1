"""Controller design: the paper's gains, P, the lifted model, the Kalman gain, bad settings."""

import numpy as np
import pytest

from controller_fmu.controller import ControllerSettings, MultirateController
from controller_fmu.design import design, lift, paper_weights
from controller_fmu.estimator import kalman_gain
from table_model.model import PlantCoefficients

F1 = [-5.36e-1, 6.59e-3, 1.39e-8, 2.96e-7, 8.03e-1]
F2 = [-1.53, 6.14e-2, 4.79e-8, 7.02e-7, 6.51e-1, 6.32e-1, 6.13e-1, 5.81e-1]


@pytest.mark.parametrize("T_u, n, eq, F_paper", [(0.020, 1, 17, F1), (0.005, 4, 21, F2)],
                         ids=["F1", "F2"])
def test_design_reproduces_the_papers_gains(T_u, n, eq, F_paper):
    D = design(T_u=T_u, n=n, q=paper_weights(eq, 16))
    assert np.abs(D.F[0] / np.array(F_paper) - 1).max() < 0.01
    assert np.abs(np.linalg.eigvals(D.At - D.Bt @ D.F)).max() < 1
    # P > 0 and Eq. 10 holds, entry by entry relative to the diagonal of P.
    d = 1 / np.sqrt(np.diag(D.P))
    assert np.linalg.eigvalsh(D.P * np.outer(d, d)).min() > 0
    Acl = D.At - D.Bt @ D.F
    res = Acl.T @ D.P @ Acl - D.P + np.eye(len(D.P))
    assert np.abs(res * np.outer(d, d)).max() < 1e-10
    assert D.riccati_residual < 1e-8 and D.lyapunov_residual < 1e-8


def test_lifted_model_is_n_steps_of_the_augmented_model():
    D = design()
    rng = np.random.default_rng(2)
    x = rng.normal(size=8) * [1e-4, 1e-2, 1e2, 1e2, 1e-4, 1e-4, 1e-4, 1e-4]
    U = rng.choice([-2.57e-4, 0, 2.7e-4], size=4)
    stepped = x.copy()
    for u in U:                                       # brute force: one step at a time
        stepped = D.At @ stepped + D.Bt[:, 0] * u
    Am, Bm = lift(D.At, D.Bt, 4)
    assert np.allclose(Am @ x + Bm @ U, stepped, rtol=1e-12, atol=1e-18)
    # J of Eq. 12 is V[i+1] minus its input-free part.
    V_next = stepped @ D.P @ stepped
    J = 2 * x @ D.Y @ U + U @ D.X @ U
    assert J == pytest.approx(V_next - x @ Am.T @ D.P @ Am @ x, rel=1e-9, abs=1e-9 * V_next)
    # Delta V = J + x' W x.
    assert J + x @ D.W @ x == pytest.approx(V_next - x @ D.P @ x, rel=1e-9)


@pytest.mark.parametrize("n", [1, 4])
def test_kalman_gain_is_the_limit_of_the_covariance_recursion(n):
    D = design(T_u=0.005, n=4)
    Rv, Re = np.diag([1e-13, 1e-7, 0.5, 1.0]), np.diag([3.86e-11, 1.91e-5, 5.43e4, 5.09e4])
    K, P, residual = kalman_gain(D.A, Rv, Re, n)
    # Second method: run the filter's covariance recursion (predict n steps, correct) to convergence.
    Pk = np.diag([1e-8, 1e-4, 1e4, 1e4])
    for _ in range(20000):
        for _ in range(n):
            Pk = D.A @ Pk @ D.A.T + Rv
        Kk = Pk @ np.linalg.inv(Pk + Re)
        Pk = Pk - Kk @ Pk
    assert np.allclose(K, Kk, rtol=1e-6, atol=1e-9)
    assert residual < 1e-8


def test_extra_delay_adds_delay_states():
    assert design(extra_delay=0.025).d == 9
    assert design(T_u=0.02, n=1, extra_delay=0.02, q=paper_weights(17, 2)).d == 2


@pytest.mark.parametrize("changes, name", [
    (dict(T_y=0.0225), r"T_y = 0.0225 s must be a positive integer multiple of T_u"),  # 4.5 T_u
    (dict(T_y=0.03), r"T_y / T_u = 6 exceeds the n = 4"),     # a multiple, but too many outputs
    (dict(T_y=0.04), r"T_y / T_u = 8 exceeds the n = 4"),
    (dict(T_y=0.015), r"T_y / T_u = 3 must divide the built n = 4"),
    (dict(T_y=0.0025), r"T_y = 0.0025 s must be a positive integer multiple"),  # T_u / 2
    (dict(step4_range=3), r"step4_range = 3 must be 1 \("),
    (dict(kalman_gain=0), r"kalman_gain = 0 must be 1 \("),
    (dict(kalman_init=2.5), r"kalman_init = 2.5 must be 1 \("),
    (dict(L=0.0213), "L"),
    (dict(extra_delay=0.007), "extra_delay"),
    (dict(q=(1e9, -1.0) + (1e7,) * 18), r"q\[2\]"),
    (dict(R=0.0), "R"),
    (dict(G_minus=0.0), "G_minus"),
    (dict(G_plus=-1e-4), "G_plus"),
    (dict(method=4), "method"),
    (dict(method=1), "T_u"),                      # conventional needs T_y = T_u
    (dict(R_e=(0.0, 1.0, 1.0, 1.0)), r"R_e\[1\]"),
    (dict(coeffs=PlantCoefficients(b_u=0.0)), "stabilizable"),
])
def test_invalid_settings_are_named(changes, name):
    with pytest.raises(ValueError, match=name):
        MultirateController(ControllerSettings(n_max=4).with_values(**changes))
