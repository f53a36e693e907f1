"""ZOH discretization, delay augmentation, and the paper's LQ gains from the model."""

import math
from decimal import Decimal, localcontext

import control
import numpy as np
import pytest
from scipy.linalg import expm, matrix_balance
from scipy.signal import cont2discrete

from table_model.discretization import augment_delay, c2d_zoh, delay_steps, expm_balanced
from table_model.model import continuous_matrices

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


def decimal_expm(M, digits):
    """expm(M) in decimal arithmetic of ``digits`` digits, independent of scipy: scaling
    by 2^-k until the 1-norm is below 1e-3, a Taylor series to below the precision, then
    k squarings. The float entries of M are taken exactly."""
    n = len(M)
    with localcontext() as ctx:
        ctx.prec = digits
        X = [[Decimal(float(x)) for x in row] for row in M]
        norm, k = max(sum(abs(x) for x in row) for row in X), 0
        while norm > Decimal("1e-3"):
            norm /= 2
            k += 1
        X = [[x / Decimal(2) ** k for x in row] for row in X]
        E = [[Decimal(int(i == j)) for j in range(n)] for i in range(n)]
        term = [row[:] for row in E]
        for m in range(1, 100):
            term = [[sum(term[i][l] * X[l][j] for l in range(n)) / m for j in range(n)]
                    for i in range(n)]
            E = [[E[i][j] + term[i][j] for j in range(n)] for i in range(n)]
            if max(abs(x) for row in term for x in row) < Decimal(10) ** -(digits + 5):
                break
        for _ in range(k):
            E = [[sum(E[i][l] * E[l][j] for l in range(n)) for j in range(n)] for i in range(n)]
        return E


def plant_zoh_matrix(dt):
    """[[A, B, E], [0, 0, 0]] dt: the plant simulator's ZOH matrix (flow and force)."""
    A, B, E = continuous_matrices()
    M = np.zeros((6, 6))
    M[:4, :4] = A
    M[:4, 4:5] = B
    M[:4, 5:6] = E
    return M * dt


def zoh_errors(X, ref, M):
    """Errors of the first 4 rows of X (Ad and Bd) against the reference ``ref``.

    Returns ``(every, large, floor)``: the largest relative error over every nonzero
    entry; the largest relative error over the entries of the balanced exponential
    ``D^-1 E D`` that are at least 1e-3 of its largest; and its largest absolute
    error relative to its largest entry. The last two are what double arithmetic can
    deliver for the decayed modes of a long transition, whose tiny entries are sums
    of much larger cancelling terms. The balancing weights ``D`` are LAPACK's for M,
    not taken from the method under test.
    """
    nonzero = ref[:4] != 0
    every = np.max(np.abs(X[:4] - ref[:4])[nonzero] / np.abs(ref[:4])[nonzero])
    _, (s, _) = matrix_balance(M, permute=False, separate=True)
    Xs, Rs = X[:4] / s[:4, None] * s, ref[:4] / s[:4, None] * s
    big = np.abs(Rs) >= 1e-3 * np.abs(Rs).max()
    large = np.max(np.abs(Xs - Rs)[big] / np.abs(Rs)[big])
    floor = np.abs(Xs - Rs).max() / np.abs(Rs).max()
    return every, large, floor


def reference_zoh(dt):
    """The plant's ZOH matrix at dt and its exponential to 70 digits (as floats)."""
    M = plant_zoh_matrix(dt)
    ref50, ref70 = decimal_expm(M, 50), decimal_expm(M, 70)
    agree = max(abs((a - b) / b) for ra, rb in zip(ref50, ref70) for a, b in zip(ra, rb) if b)
    assert agree < 1e-20                                  # the reference is converged
    return M, np.array([[float(x) for x in row] for row in ref70])


def assert_accurate_zoh(got, ref, M, dt):
    """The accuracy the balanced exponential reaches (see zoh_errors)."""
    every, large, floor = zoh_errors(got, ref, M)
    if dt <= 0.02:
        assert every < 1e-13, every                       # every entry, to round-off
    assert large < 1e-12 and floor < 1e-13, (large, floor)


@pytest.mark.parametrize("dt", [0.001, 0.005, 0.02, 10.0])
def test_zoh_is_accurate_entry_by_entry_against_a_70_digit_reference(dt):
    M, ref = reference_zoh(dt)
    A, B, E = continuous_matrices()
    Ad, Gd = c2d_zoh(A, np.hstack([B, E]), dt)
    got = np.hstack([Ad, Gd])
    assert_accurate_zoh(got, ref, M, dt)
    assert np.array_equal(got, expm_balanced(M)[:4])        # c2d_zoh is the balanced expm
    if dt == 10.0:
        # The criterion sees what balancing removes: without it, the exponential of the
        # 10 s transition is off by about 1e-9 even in its large entries.
        _, large, floor = zoh_errors(expm(M), ref, M)
        assert large > 1e-10 and floor > 1e-11


def test_balanced_expm_refuses_non_finite_input():
    with pytest.raises(ValueError, match="finite"):
        expm_balanced([[0.0, math.nan], [0.0, 0.0]])
    with pytest.raises(ValueError, match="A and B must be finite"):
        c2d_zoh([[math.inf]], [[1.0]], 0.1)
    with pytest.raises(ValueError, match="overflows"):
        c2d_zoh([[1e300]], [[1.0]], 1e10)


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
