"""The continuous model: structure, eigenvalues, conserved air, inferred mass."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import null_space

from table_model.model import (BALL_DROP_IMPULSE, DEFAULT_COEFFICIENTS, PlantCoefficients,
                               conserved_air_weights, continuous_matrices, infer_mass,
                               steady_state_per_air_mass)


def test_eigenvalues_integrator_5_4_hz_pair_and_fast_pole():
    A, _, _ = continuous_matrices()
    lam = np.linalg.eigvals(A)
    integrator = lam[np.argmin(abs(lam))]
    assert abs(integrator) < 1e-9
    oscillatory = lam[lam.imag > 0][0]
    assert abs(oscillatory.imag / (2 * math.pi) - 5.4) < 0.1          # near 5.4 Hz
    assert -oscillatory.real / abs(oscillatory) < 0.1                  # lightly damped
    fast = lam[np.argmin(lam.real)]
    assert abs(fast.real + 816) < 1 and fast.imag == 0


def test_conserved_air_is_the_left_null_space():
    A, B, E = continuous_matrices()
    w = conserved_air_weights()
    ns = null_space(A.T)[:, 0]                      # independent: SVD of A^T
    assert np.allclose(w / w[2], ns / ns[2], rtol=1e-9)
    assert w @ B[:, 0] == pytest.approx(DEFAULT_COEFFICIENTS.b_u)
    assert w @ E[:, 0] == 0                         # a force moves no air


@pytest.mark.parametrize("k_m", [DEFAULT_COEFFICIENTS.k_m, 0.0])
def test_steady_state_per_air_mass_is_an_equilibrium(k_m):
    # k_m = 0 (the declared min): no mechanical spring, the air spring alone holds the table.
    c = replace(DEFAULT_COEFFICIENTS, k_m=k_m)
    A, B, _ = continuous_matrices(c)
    x = steady_state_per_air_mass(c)
    # At rest, and carrying exactly b_u per kg in the conserved quantity.
    assert np.allclose(A @ x, 0, atol=1e-9 * abs(A).max() * abs(x).max())
    w = null_space(A.T)[:, 0]
    assert (w @ x) / (w @ B[:, 0]) == pytest.approx(1.0, rel=1e-12)
    if k_m == 0:                                    # no pressure left at rest: z = b_u / k_pz
        assert x[2] == 0 and x[0] == pytest.approx(c.b_u / c.k_pz, rel=1e-15)


def test_mass_follows_from_the_coefficients():
    c = DEFAULT_COEFFICIENTS
    assert infer_mass(c.Ae_m, c.k_pz, c.b_u) == pytest.approx(7.07, rel=5e-3)


def test_ball_drop_impulse():
    assert BALL_DROP_IMPULSE == pytest.approx(0.757, rel=1e-3)


@pytest.mark.parametrize("name, value", [("k_m", float("nan")), ("g_a", -1.0), ("m", 0.0),
                                         ("b_u", float("inf"))])
def test_bad_coefficients_are_named(name, value):
    with pytest.raises(ValueError, match=name):
        PlantCoefficients(**{name: value})


def test_rest_position_from_the_state_is_where_the_exact_plant_comes_to_rest():
    from plant_fmu.simulator import PlantSimulator
    from table_model.model import VALVE_FLOW_PLUS, rest_position
    rng = np.random.default_rng(5)
    for _ in range(5):
        x0 = rng.normal(0.0, [1e-4, 1e-3, 300.0, 100.0])
        # Commands still in the 20 ms delay line: a G+ quantum that has not acted yet.
        sim = PlantSimulator(impulse=0.0, x0=x0)
        sim.advance(0.005, VALVE_FLOW_PLUS, 0.0)
        pending = VALVE_FLOW_PLUS * 0.005           # acts over [20, 25) ms
        predicted = rest_position(sim.x, pending)
        for k in range(2, 16001):                   # 80 s: the oscillation is gone
            sim.advance(0.005 * k, 0.0, 0.0)
        assert abs(sim.x[1]) < 1e-12
        assert predicted == pytest.approx(sim.x[0], rel=1e-9, abs=1e-15)
