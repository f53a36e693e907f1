"""ZOH discretization, delay augmentation, and the paper's LQ gains from the model."""

import math

import control
import numpy as np
import pytest
from scipy.signal import cont2discrete

from plant_fmu import augment_delay, c2d_zoh, continuous_matrices, delay_steps

# The paper's published gains (Sec. 5.1.1 and 5.1.2) and their weights.
F1 = [-5.36e-1, 6.59e-3, 1.39e-8, 2.96e-7, 8.03e-1]
Q17 = [1e3, 4e5, 9.5e-6, 9.5e-6, 1e7]
F2 = [-1.53, 6.14e-2, 4.79e-8, 7.02e-7, 6.51e-1, 6.32e-1, 6.13e-1, 5.81e-1]
Q21 = [1e9, 1e7, 5e-5, 5e-5, 1e7, 1e7, 1e7, 1e7]


def test_scalar_zoh_is_analytic():
    a, b, T = -3.0, 2.0, 0.1
    Ad, Bd = c2d_zoh([[a]], [[b]], T)
    assert Ad[0, 0] == pytest.approx(math.exp(a * T), rel=1e-14)
    assert Bd[0, 0] == pytest.approx(b / a * (math.exp(a * T) - 1), rel=1e-13)


@pytest.mark.parametrize("T", [0.001, 0.005, 0.02, 0.1])
def test_zoh_agrees_with_scipy(T):
    A, B, _ = continuous_matrices()
    Ad, Bd = c2d_zoh(A, B, T)
    Ad2, Bd2, *_ = cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), T, method="zoh")
    assert np.allclose(Ad, Ad2, rtol=1e-10, atol=1e-12 * abs(Ad).max())
    assert np.allclose(Bd, Bd2, rtol=1e-10, atol=1e-12 * abs(Bd).max())


def test_zoh_composes():
    A, B, _ = continuous_matrices()
    A1, B1 = c2d_zoh(A, B, 0.003)
    A2, B2 = c2d_zoh(A, B, 0.002)
    A12, B12 = c2d_zoh(A, B, 0.005)
    assert np.allclose(A2 @ A1, A12, rtol=1e-11, atol=1e-13 * abs(A12).max())
    assert np.allclose(A2 @ B1 + B2, B12, rtol=1e-11, atol=1e-13 * abs(B12).max())


@pytest.mark.parametrize("d", [0, 1, 4])
def test_augmented_model_delays_the_input_by_d_steps(d):
    A, B, _ = continuous_matrices()
    Ad, Bd = c2d_zoh(A, B, 0.005)
    At, Bt = augment_delay(Ad, Bd, d)
    rng = np.random.default_rng(1)
    u = rng.choice([-1e-4, 0.0, 2e-4], size=40)
    xt = np.zeros(4 + d)
    x = np.zeros(4)
    for k in range(40):
        delayed = u[k - d] if k >= d else 0.0          # brute force: index the past
        x = Ad @ x + Bd[:, 0] * delayed
        xt = At @ xt + Bt[:, 0] * u[k]
        assert np.allclose(xt[:4], x, rtol=1e-12, atol=1e-18)


def test_delay_steps():
    assert delay_steps(0.02, 0.005) == 4
    assert delay_steps(0.02, 0.02) == 1
    assert delay_steps(0.0, 0.005) == 0
    with pytest.raises(ValueError, match="L = 0.021"):
        delay_steps(0.021, 0.005)
    with pytest.raises(ValueError, match="period"):
        delay_steps(0.02, 0.0)


@pytest.mark.parametrize("T, d, Q, F_paper", [(0.020, 1, Q17, F1), (0.005, 4, Q21, F2)],
                         ids=["F1 (Eq. 17, 20 ms, d=1)", "F2 (Eq. 21, 5 ms, d=4)"])
def test_dlqr_reproduces_the_papers_gains(T, d, Q, F_paper):
    A, B, _ = continuous_matrices()
    At, Bt = augment_delay(*c2d_zoh(A, B, T), d)
    K, S, E = control.dlqr(At, Bt, np.diag(Q), 1.0)
    rel = np.abs(K[0] / np.array(F_paper) - 1)
    assert rel.max() < 0.01, f"worst entry off by {rel.max():.2%}"
    assert np.abs(np.linalg.eigvals(At - Bt @ K)).max() < 1          # Schur stable
    # The Riccati equation holds (relative residual).
    R = np.array([[1.0]])
    G = Bt.T @ S @ At
    res = At.T @ S @ At - S - G.T @ np.linalg.solve(R + Bt.T @ S @ Bt, G) + np.diag(Q)
    assert abs(res).max() < 1e-8 * abs(S).max()
