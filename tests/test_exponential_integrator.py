"""The exponential Rosenbrock integrator: phi functions, exactness, order, step control."""

import math

import numpy as np
import pytest
from scipy.linalg import expm

from plant_fmu.nonlinear.exponential import (OutsideDomain, StepSizeTooSmall, exprb32_step,
                                             integrate, phi_times)


def phi_series(A, v, k, terms=60):
    """sum_j A^j v / (j + k)!, summed directly (A of small norm)."""
    out = np.zeros_like(v)
    term = v.copy()
    for j in range(terms):
        out += term / math.factorial(j + k)
        term = A @ term
    return out


@pytest.mark.parametrize("k", [1, 2, 3])
def test_phi_times_equals_its_series(k):
    rng = np.random.default_rng(k)
    A = rng.standard_normal((6, 6)) * 0.7
    v = rng.standard_normal(6)
    np.testing.assert_allclose(phi_times(A, v, k), phi_series(A, v, k), rtol=1e-12, atol=1e-14)


def test_phi_1_solves_the_forced_linear_system():
    # y' = A y + c from y(0) = 0: y(h) = h phi_1(hA) c.
    rng = np.random.default_rng(3)
    A = rng.standard_normal((4, 4)) - 3 * np.eye(4)
    c = rng.standard_normal(4)
    h = 0.8
    big = np.zeros((5, 5))
    big[:4, :4], big[:4, 4] = A, c
    exact = expm(big * h)[:4, 4]
    np.testing.assert_allclose(phi_times(h * A, h * c, 1), exact, rtol=1e-12)


def test_one_step_is_exact_for_a_stiff_linear_system_of_any_step():
    A = np.array([[0.0, 1.0], [-4.0e4, -816.0]])       # a pole pair far left
    c = np.array([0.0, 3.0])
    f = lambda y: A @ y + c
    y0 = np.array([1e-3, 0.0])
    for h in (1e-4, 5e-3, 1.0):
        y1, err = exprb32_step(f, y0, f(y0), A, h)
        exact = expm(A * h) @ y0 + phi_times(h * A, h * c, 1)
        np.testing.assert_allclose(y1, exact, rtol=1e-10, atol=1e-15)
        assert np.abs(err).max() <= 1e-12 * np.abs(exact).max()


def logistic():
    # y' = y (1 - y), y(0) = 0.1: y(t) = 1 / (1 + 9 exp(-t)).
    f = lambda y: y * (1.0 - y)
    jac = lambda y: (f(y), np.array([[1.0 - 2.0 * y[0]]]))
    exact = lambda t: 1.0 / (1.0 + 9.0 * math.exp(-t))
    return f, jac, exact


def test_global_error_falls_with_the_third_power_of_the_step():
    f, jac, exact = logistic()
    errors = []
    for n in (8, 16, 32, 64):
        h, y = 2.0 / n, np.array([0.1])
        for _ in range(n):
            F, J = jac(y)
            y, _ = exprb32_step(f, y, F, J, h)
        errors.append(abs(y[0] - exact(2.0)))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 3.0) < 0.3), orders


def test_error_estimate_falls_with_the_third_power_of_the_step():
    # The estimate is the order-2 solution's local error: O(h^3).
    f, jac, _ = logistic()
    y = np.array([0.1])
    F, J = jac(y)
    ests = [abs(exprb32_step(f, y, F, J, h)[1][0]) for h in (0.2, 0.1, 0.05)]
    orders = np.log2(np.array(ests[:-1]) / np.array(ests[1:]))
    assert np.all(np.abs(orders - 3.0) < 0.3), orders


@pytest.mark.parametrize("rtol", [1e-5, 1e-8])
def test_adaptive_run_meets_the_tolerance(rtol):
    f, jac, exact = logistic()
    y, h_next, steps = integrate(f, jac, np.array([0.1]), (0.0, 5.0), rtol, np.array([1e-12]),
                                 h0=1.0)
    assert abs(y[0] - exact(5.0)) <= 10 * rtol * exact(5.0)
    assert h_next > 0 and steps > 1
    # A tighter tolerance takes more steps (the controller works).
    _, _, more = integrate(f, jac, np.array([0.1]), (0.0, 5.0), rtol / 100, np.array([1e-14]),
                           h0=1.0)
    assert more > steps


def test_a_blow_up_gives_step_size_too_small_at_its_time():
    # y' = y^2, y(0) = 1 blows up at t = 1.
    f = lambda y: y * y
    jac = lambda y: (f(y), np.array([[2.0 * y[0]]]))
    with pytest.raises(StepSizeTooSmall) as err:
        integrate(f, jac, np.array([1.0]), (0.0, 2.0), 1e-6, np.array([1e-9]), h0=0.1,
                  max_steps=20_000)
    assert err.value.t == pytest.approx(1.0, abs=1e-2)
    assert err.value.reason in ("tolerance", "non-finite") and err.value.y[0] > 1e2


def test_an_undefined_region_shortens_the_step_and_is_never_entered():
    # y' = -1 from y = 1, defined only for y > 0: the end time past the boundary fails, an
    # earlier one passes in steps that stayed inside.
    def f(y):
        if y[0] <= 0:
            raise OutsideDomain("y <= 0")
        return np.array([-1.0])
    jac = lambda y: (f(y), np.zeros((1, 1)))
    y, _, _ = integrate(f, jac, np.array([1.0]), (0.0, 0.9), 1e-8, np.array([1e-12]), h0=5.0)
    assert y[0] == pytest.approx(0.1, abs=1e-12)
    with pytest.raises(StepSizeTooSmall) as err:
        integrate(f, jac, np.array([1.0]), (0.0, 1.5), 1e-8, np.array([1e-12]), h0=5.0)
    assert err.value.t == pytest.approx(1.0, abs=1e-9) and err.value.reason == "domain"


def test_an_equilibrium_costs_no_step_and_stays_put():
    f, jac, _ = logistic()
    y, h, steps = integrate(f, jac, np.array([1.0]), (0.0, 5.0), 1e-8, np.array([1e-12]), h0=0.3)
    assert y.tolist() == [1.0] and steps == 0 and h == 0.3
