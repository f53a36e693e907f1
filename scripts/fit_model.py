"""Identify the table model's coefficients from the paper's two published LQ gains.

Usage: python scripts/fit_model.py [--starts N] [--seed S] [--spread F]

The paper gives the gains F1 (Sec. 5.1.1: T_s = 20 ms, d = 1, Q of Eq. 17)
and F2 (Sec. 5.1.2: T_s = 5 ms, d = 4, Q of Eq. 21), 13 entries in all, but
not the model. For the seven coefficients of Eq. 1 this script designs both
gains the way the controller does (exact ZOH discretization, delay
augmentation of Eq. 2-4, ``dlqr`` with R = 1) and fits the coefficients by
least squares on the relative errors of the 13 entries, from ``N`` seeded
starting points spread log-uniformly over a factor ``F`` around
``table_model.model``'s values. It prints every start's result, the best fit
next to ``table_model.model``'s coefficients with its standard errors, the
error of each gain entry, the physical reading of the coefficients and the
eigenvalues. See docs/model.md. The default 20 starts take about 1.5 min
on one core.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controller_fmu.design import lq_gain, paper_weights  # noqa: E402
from table_model.discretization import augment_delay, c2d_zoh, delay_steps  # noqa: E402
from table_model.model import (DEFAULT_COEFFICIENTS, TRANSPORT_DELAY,  # noqa: E402
                               PlantCoefficients, continuous_matrices, infer_mass)

#: The seven coefficients the gains determine (m only scales a force, it is not in the gains).
FITTED = ("k_m", "c_m", "Ae_m", "k_pz", "g_a", "g_b", "b_u")

#: The published gains: (name, T_s [s], equation of Q, entries), as printed in the paper.
PUBLISHED = (
    ("F1", 0.020, 17, (-5.36e-1, 6.59e-3, 1.39e-8, 2.96e-7, 8.03e-1)),
    ("F2", 0.005, 21, (-1.53, 6.14e-2, 4.79e-8, 7.02e-7, 6.51e-1, 6.32e-1, 6.13e-1, 5.81e-1)),
)

#: A relative error this large on some entry marks a failed design (not stabilizable).
_FAILED = 1e3

#: Air and surroundings of the physical reading [SI units].
R_AIR, THETA, P_ATM, G = 287.05, 293.0, 101325.0, 9.80665


def published_gains():
    """The 13 published gain entries, F1 then F2, as one array."""
    return np.concatenate([np.array(F, dtype=float) for _, _, _, F in PUBLISHED])


def entry_labels():
    """``["F1[1]", ..., "F2[8]"]``, in the order of :func:`published_gains`."""
    return [f"{name}[{j}]" for name, _, _, F in PUBLISHED for j in range(1, len(F) + 1)]


def model_gains(coeffs):
    """Both LQ gains of the design model ``coeffs``, F1 then F2, as one array.

    Parameters
    ----------
    coeffs : PlantCoefficients

    Returns
    -------
    ndarray, shape (13,)
        Gain entries [kg/s per unit of the state].
    """
    A_c, B_c, _ = continuous_matrices(coeffs)
    out = []
    for _, T_s, equation, _ in PUBLISHED:
        d = delay_steps(TRANSPORT_DELAY, T_s)
        A, B = c2d_zoh(A_c, B_c, T_s)
        At, Bt = augment_delay(A, B, d)
        F, _, _ = lq_gain(At, Bt, np.diag(paper_weights(equation, d)), 1.0)
        out.append(F[0])
    return np.concatenate(out)


def relative_errors(coeffs):
    """``model gain / published gain - 1`` for the 13 entries."""
    return model_gains(coeffs) / published_gains() - 1.0


def _coefficients(start):
    """``PlantCoefficients`` from a PlantCoefficients or a ``{name: value}`` of FITTED."""
    if isinstance(start, PlantCoefficients):
        return start
    if not hasattr(start, "keys"):
        raise TypeError(f"start must be PlantCoefficients or a dict of {FITTED}, "
                        f"got {type(start).__name__}")
    unknown = sorted(set(start) - set(FITTED))
    missing = [n for n in FITTED if n not in start]
    if unknown or missing:
        raise ValueError(f"start needs exactly the coefficients {FITTED}; "
                         f"missing {missing}, unknown {unknown}")
    return replace(DEFAULT_COEFFICIENTS, **{n: float(start[n]) for n in FITTED})


def fit(start, max_nfev=400):
    """Least-squares fit of the seven coefficients to the published gains.

    The unknowns are the logarithms of the coefficients (all positive, and
    spanning 13 decades); the residuals are the relative errors of the 13
    gain entries, so every printed digit counts alike.

    Parameters
    ----------
    start : PlantCoefficients or dict
        Starting point; every coefficient of :data:`FITTED` must be > 0.
    max_nfev : int
        Largest number of residual evaluations (each designs both gains).

    Returns
    -------
    coeffs : PlantCoefficients
        The fitted coefficients (``m`` as in ``start``).
    errors : ndarray, shape (13,)
        Relative errors of the gain entries at the fit.
    """
    start = _coefficients(start)
    x0 = []
    for n in FITTED:
        value = getattr(start, n)
        if not value > 0:
            raise ValueError(f"start coefficient {n} must be > 0 (the fit is in log scale), "
                             f"got {value!r}")
        x0.append(math.log(value))

    def residuals(x):
        try:
            return relative_errors(replace(start, **dict(zip(FITTED, np.exp(x)))))
        except (ValueError, np.linalg.LinAlgError):
            return np.full(len(published_gains()), _FAILED)   # not a usable design model

    sol = least_squares(residuals, np.array(x0), xtol=1e-12, ftol=1e-12, gtol=1e-12,
                        max_nfev=max_nfev)
    return replace(start, **dict(zip(FITTED, np.exp(sol.x)))), sol.fun


def standard_errors(coeffs, step=1e-4):
    """Relative standard error of each fitted coefficient, as in a nonlinear regression.

    ``s^2 (J' J)^-1`` in log coefficients, with ``J`` the Jacobian of the
    relative gain errors (central differences) and ``s^2`` the residual
    variance ``sum(e^2) / (13 - 7)``: how far each coefficient could move for
    gain errors of the size the fit leaves.

    Returns
    -------
    dict
        ``{name: relative standard error}`` for :data:`FITTED`.
    """
    e = relative_errors(coeffs)
    columns = []
    for n in FITTED:
        up = relative_errors(replace(coeffs, **{n: getattr(coeffs, n) * math.exp(step)}))
        down = relative_errors(replace(coeffs, **{n: getattr(coeffs, n) * math.exp(-step)}))
        columns.append((up - down) / (2 * step))
    J = np.column_stack(columns)
    s2 = float(e @ e) / (len(e) - len(FITTED))
    return dict(zip(FITTED, np.sqrt(s2 * np.diag(np.linalg.inv(J.T @ J)))))


def random_starts(n, seed, spread=3.0, around=DEFAULT_COEFFICIENTS):
    """``n`` starting points, each coefficient log-uniform in ``[c / spread, c * spread]``.

    Parameters
    ----------
    n : int
    seed : int
        Seed of numpy's default generator.
    spread : float
        Factor > 1 [-].
    around : PlantCoefficients
    """
    if not spread > 1:
        raise ValueError(f"spread must be a factor > 1, got {spread!r}")
    rng = np.random.default_rng(seed)
    return [replace(around, **{name: getattr(around, name) * spread ** rng.uniform(-1, 1)
                               for name in FITTED}) for _ in range(n)]


def physical_reading(c, n_poly=1.0):
    """Air-spring quantities implied by the coefficients (ideal gas, polytropic ``n_poly``).

    ``k_pz = n P0 A_e / V_a``, ``b_u = n R theta / V_a``, ``g_a / g_b = V_b / V_a``,
    ``A_e = Ae_m m`` with the weight carried at ``P0 = P_atm + m g / A_e``.

    Returns
    -------
    dict
        ``m`` [kg], ``A_e`` [m^2], ``P0`` [Pa], ``V_a``, ``V_b`` [m^3],
        ``stiffness`` ``k_m m`` [N/m], ``damping`` ``c_m m`` [N s/m],
        ``conductance`` ``g_a / b_u`` [kg/(s Pa)].
    """
    m = infer_mass(c.Ae_m, c.k_pz, c.b_u, theta=THETA, p_atm=P_ATM, g=G, R_air=R_AIR)
    V_a = n_poly * R_AIR * THETA / c.b_u
    return {"m": m, "A_e": c.Ae_m * m, "P0": P_ATM + G / c.Ae_m, "V_a": V_a,
            "V_b": V_a * c.g_a / c.g_b, "stiffness": c.k_m * m, "damping": c.c_m * m,
            "conductance": c.g_a / c.b_u}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=20, help="number of starting points")
    parser.add_argument("--seed", type=int, default=0, help="seed of the starting points")
    parser.add_argument("--spread", type=float, default=3.0,
                        help="starts lie within this factor of table_model.model's values")
    args = parser.parse_args(argv)
    if args.starts < 1:
        parser.error(f"--starts must be >= 1, got {args.starts}")

    print(f"{args.starts} starts, each coefficient log-uniform within a factor {args.spread:g} "
          f"of table_model.model's (seed {args.seed})\n")
    print(f"{'start':>5}  {'rms error':>9}  {'max error':>9}  {'max |c / c_model - 1|':>21}")
    results = []
    for k, start in enumerate(random_starts(args.starts, args.seed, args.spread)):
        coeffs, err = fit(start)
        dev = max(abs(getattr(coeffs, n) / getattr(DEFAULT_COEFFICIENTS, n) - 1) for n in FITTED)
        results.append((float(np.sqrt(np.mean(err ** 2))), coeffs, err))
        print(f"{k:5d}  {results[-1][0]:9.3%}  {np.abs(err).max():9.3%}  {dev:21.2e}")
    best_rms, best, best_err = min(results, key=lambda r: r[0])
    same = [c for rms, c, _ in results if rms <= best_rms * (1 + 1e-6) + 1e-12]
    spread = max(abs(getattr(c, n) / getattr(best, n) - 1) for c in same for n in FITTED)
    others = (" The others stop with larger errors, where a coefficient runs to 0 or off "
              "by orders of magnitude." if len(same) < len(results) else "")
    print(f"\n{len(same)} of {len(results)} starts reach the lowest error ({best_rms:.4%} rms); "
          f"their coefficients agree within {spread:.1e} (relative).{others}\n")

    se = standard_errors(best)
    print(f"{'coefficient':>11}  {'fitted':>13}  {'table_model.model':>15}  {'rel. diff':>9}  "
          f"{'std. error':>10}")
    for n in FITTED:
        a, b = getattr(best, n), getattr(DEFAULT_COEFFICIENTS, n)
        print(f"{n:>11}  {a:13.6g}  {b:15.6g}  {a / b - 1:9.1e}  {se[n]:10.2%}")

    print(f"\n{'entry':>6}  {'published':>10}  {'fitted model':>12}  {'rel. error':>10}")
    for label, pub, err in zip(entry_labels(), published_gains(), best_err):
        print(f"{label:>6}  {pub:10.3g}  {pub * (1 + err):12.5g}  {err:10.3%}")

    print("\nphysical reading (ideal gas, 293 K; volumes for n = 1 and n = 1.4):")
    p1, p14 = physical_reading(best, 1.0), physical_reading(best, 1.4)
    print(f"  m = {p1['m']:.3f} kg, A_e = {p1['A_e']:.3e} m^2, P0 = {p1['P0'] / 1e5:.4f} bar, "
          f"V_a = {p1['V_a'] * 1e6:.1f} to {p14['V_a'] * 1e6:.1f} cm^3, "
          f"V_b = {p1['V_b'] * 1e3:.2f} to {p14['V_b'] * 1e3:.2f} l")
    print(f"  k_m m = {p1['stiffness']:.4g} N/m, c_m m = {p1['damping']:.3g} N s/m, "
          f"orifice conductance g_a / b_u = {p1['conductance']:.3g} kg/(s Pa)")
    lam = np.linalg.eigvals(continuous_matrices(best)[0])
    osc = lam[np.argmax(lam.imag)]
    listed = ", ".join(f"{v:.4g}" for v in sorted(lam, key=lambda v: -v.real))
    print(f"  eigenvalues [1/s]: {listed}; the pair is {osc.imag / (2 * math.pi):.2f} Hz, "
          f"damping ratio {-osc.real / abs(osc):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
