"""The model identification of scripts/fit_model.py, reduced: one fit from a perturbed start."""

import importlib.util
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from controller_fmu.design import design, paper_weights
from table_model.model import DEFAULT_COEFFICIENTS

_SPEC = importlib.util.spec_from_file_location(
    "fit_model", Path(__file__).resolve().parents[1] / "scripts" / "fit_model.py")
fit_model = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(fit_model)

# As printed in the paper (Sec. 5.1.1 and 5.1.2).
F1_PAPER = [-5.36e-1, 6.59e-3, 1.39e-8, 2.96e-7, 8.03e-1]
F2_PAPER = [-1.53, 6.14e-2, 4.79e-8, 7.02e-7, 6.51e-1, 6.32e-1, 6.13e-1, 5.81e-1]
NAMES = ("k_m", "c_m", "Ae_m", "k_pz", "g_a", "g_b", "b_u")


def perturbed(signs):
    """table_model.model's coefficients, each moved by 20 % up (+1) or down (-1)."""
    return replace(DEFAULT_COEFFICIENTS, **{n: getattr(DEFAULT_COEFFICIENTS, n) * (1 + 0.2 * s)
                                            for n, s in zip(NAMES, signs)})


@pytest.fixture(scope="module")
def fitted():
    coeffs, errors = fit_model.fit(perturbed([1, -1, 1, -1, 1, -1, 1]))
    return coeffs, errors


def test_the_fit_returns_to_the_models_coefficients(fitted):
    coeffs, _ = fitted
    assert fit_model.FITTED == NAMES
    for n in NAMES:
        # table_model.model prints 6 digits; the fit's own convergence is near 1e-5.
        assert getattr(coeffs, n) == pytest.approx(getattr(DEFAULT_COEFFICIENTS, n), rel=5e-4), n
    assert coeffs.m == DEFAULT_COEFFICIENTS.m                 # not in the gains: left alone


def test_a_start_perturbed_the_other_way_returns_too():
    coeffs, _ = fit_model.fit(perturbed([-1, 1, -1, 1, -1, 1, -1]))
    for n in NAMES:
        assert getattr(coeffs, n) == pytest.approx(getattr(DEFAULT_COEFFICIENTS, n), rel=5e-4), n


def test_the_fitted_model_reproduces_the_published_gains_within_1_percent(fitted):
    coeffs, errors = fitted
    # A second route to the gains: the controller's own design function.
    for T_u, n, eq, paper in ((0.020, 1, 17, F1_PAPER), (0.005, 4, 21, F2_PAPER)):
        F = design(coeffs, T_u=T_u, n=n, q=paper_weights(eq, 16)).F[0]
        assert np.abs(F / np.array(paper) - 1).max() < 0.01, (T_u, F)
    assert np.allclose(errors, np.concatenate([
        design(coeffs, T_u=0.020, n=1, q=paper_weights(17, 16)).F[0] / F1_PAPER,
        design(coeffs, T_u=0.005, n=4, q=paper_weights(21, 16)).F[0] / F2_PAPER]) - 1,
        rtol=0, atol=1e-9)


def test_the_fit_is_a_local_minimum_and_identifies_every_coefficient(fitted):
    coeffs, errors = fitted
    cost = float(errors @ errors)

    def cost_at(factors):
        c = replace(coeffs, **{n: getattr(coeffs, n) * f for n, f in zip(NAMES, factors)})
        e = fit_model.relative_errors(c)
        return float(e @ e)
    # Brute force: moving any coefficient by +-1 % makes the fit worse...
    for j in range(7):
        for f in (0.99, 1.01):
            factors = np.ones(7)
            factors[j] = f
            assert cost_at(factors) > cost, (NAMES[j], f)
    # ... and no direction is flat: the Jacobian (in log coefficients) has full rank.
    h = 1e-4
    J = np.column_stack([
        (fit_model.relative_errors(replace(coeffs, **{n: getattr(coeffs, n) * math.exp(h)}))
         - fit_model.relative_errors(replace(coeffs, **{n: getattr(coeffs, n) * math.exp(-h)})))
        / (2 * h) for n in NAMES])
    sv = np.linalg.svd(J, compute_uv=False)
    assert sv.min() > 1e-3 * sv.max(), sv
    # The standard errors the script reports, from this Jacobian (QR, not the normal equations).
    R = np.linalg.qr(J, mode="r")
    Rinv = np.linalg.inv(R)
    expected = math.sqrt(cost / (13 - 7)) * np.linalg.norm(Rinv, axis=1)
    got = fit_model.standard_errors(coeffs)
    assert list(got) == list(NAMES)
    assert np.allclose(list(got.values()), expected, rtol=1e-6)


def test_the_physical_reading_satisfies_the_gas_relations():
    c = DEFAULT_COEFFICIENTS
    for n_poly in (1.0, 1.4):
        r = fit_model.physical_reading(c, n_poly)
        assert r["m"] == pytest.approx(7.07, rel=1e-3)
        assert (r["P0"] - 101325.0) * r["A_e"] == pytest.approx(r["m"] * 9.80665, rel=1e-12)
        assert n_poly * r["P0"] * r["A_e"] / r["V_a"] == pytest.approx(c.k_pz, rel=1e-9)
        assert n_poly * 287.05 * 293.0 / r["V_a"] == pytest.approx(c.b_u, rel=1e-12)
        assert r["V_b"] / r["V_a"] == pytest.approx(c.g_a / c.g_b, rel=1e-12)


def test_bad_starts_are_named():
    with pytest.raises(ValueError, match="missing.*c_m"):
        fit_model.fit({"k_m": 1000.0})
    with pytest.raises(ValueError, match="unknown.*k_x"):
        fit_model.fit({**{n: 1.0 for n in NAMES}, "k_x": 1.0})
    with pytest.raises(ValueError, match="b_u must be > 0"):
        fit_model.fit(replace(DEFAULT_COEFFICIENTS, b_u=0.0))
    with pytest.raises(ValueError, match="spread"):
        fit_model.random_starts(2, 0, spread=1.0)


def test_the_script_prints_the_comparison(capsys):
    assert fit_model.main(["--starts", "1", "--seed", "0"]) == 0
    out = capsys.readouterr().out
    assert "1 of 1 starts reach the lowest error" in out
    for label in ["k_m", "b_u", "F1[1]", "F2[8]", "eigenvalues"]:
        assert label in out
