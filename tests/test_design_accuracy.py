"""The design's accuracy rule (controller_fmu.accuracy) over a grid of settings, in both builds.

The grid: every method (conventional, proposed, exact) with each of the paper's weight sets
that belongs to it (Eq. 17 and 27 conventional, Eq. 21 and 28 proposed and exact), T_y in
{5, 10, 20, 40} ms (T_u = T_y for the conventional law, 5 ms else), L in {10, 20, 30, 40}
ms (a multiple of T_u), extra_delay in {0, 1, 2, 3} x T_u, the Kalman filter off and on.
With the installed scipy every design must be accepted, and each residual the design
reports is checked against an independent measure: the same relative residual computed
in exact rational arithmetic from the stored double-precision matrices (no rounding at
all), which must be within the bound too. Each test prints its table (``pytest -rA``
shows it) and records the largest residuals as properties.

Then the native build on the same grid (its C design through the test harness of
tests/test_native_controller.py: a second solver, structure-preserving doubling, and its own
Newton steps), both FMUs on a subset (same gains: same decisions and values to round-off),
and the refusals of designs that cannot be solved.
"""

import re
from fractions import Fraction

import numpy as np
import pytest

from controller_fmu.accuracy import NEWTON_STEPS, RESIDUAL_ULPS, residual_bound
from controller_fmu.controller import ControllerSettings, MultirateController
from controller_fmu.design import design, paper_weights
from controller_fmu.estimator import kalman_gain
from cosim.host.fmi import ExtractedFmu, FmuInstance
from helpers import CONTROLLER, PLANT, refusal_at_instantiation
from table_model.model import DEFAULT_COEFFICIENTS
from test_native_controller import c_design, closed_loop, entrywise, harness  # noqa: F401

EPS = np.finfo(float).eps
METHODS = {1: "conventional", 2: "proposed", 3: "exact"}
#: The paper's weight sets of each method.
EQUATIONS = {1: (17, 27), 2: (21, 28), 3: (21, 28)}


def grid(method):
    """``(T_y, T_u, L, extra_delay)`` of the grid for one method."""
    for T_y in (0.005, 0.010, 0.020, 0.040):
        T_u = T_y if method == 1 else 0.005
        for L in (0.010, 0.020, 0.030, 0.040):
            if abs(L / T_u - round(L / T_u)) > 1e-9:
                continue                          # L must be a multiple of T_u
            for k in range(4):
                yield T_y, T_u, L, k * T_u


# -- exact arithmetic ---------------------------------------------------------------------

class Exact:
    """A matrix of doubles held exactly: integer entries times ``2**exp``."""

    def __init__(self, ints, exp):
        self.ints, self.exp = ints, exp

    @classmethod
    def of(cls, X):
        X = np.atleast_2d(np.asarray(X, dtype=float))
        mant, e = np.frexp(X)                     # X = mant 2^e, 53-bit mantissas: exact
        m = (mant * 2.0 ** 53).astype(np.int64)
        e = e.astype(np.int64) - 53
        base = int(e[m != 0].min()) if np.any(m != 0) else 0
        ints = np.empty(X.shape, dtype=object)
        for idx in np.ndindex(X.shape):
            ints[idx] = int(m[idx]) << int(e[idx] - base) if m[idx] else 0
        return cls(ints, base)

    def _aligned(self, other):
        e = min(self.exp, other.exp)
        return self.ints * (1 << (self.exp - e)), other.ints * (1 << (other.exp - e)), e

    def __add__(self, other):
        a, b, e = self._aligned(other)
        return Exact(a + b, e)

    def __sub__(self, other):
        a, b, e = self._aligned(other)
        return Exact(a - b, e)

    def __matmul__(self, other):
        return Exact(np.dot(self.ints, other.ints), self.exp + other.exp)

    @property
    def T(self):
        return Exact(self.ints.T, self.exp)

    def over(self, den):
        """Entries divided by the 1 x 1 ``den``, as floats (correctly rounded)."""
        scale = Fraction(2) ** (self.exp - den.exp)
        d = den.ints[0, 0]
        return np.vectorize(lambda x: float(Fraction(x, d) * scale))(self.ints)

    def fractions(self):
        """The entries as exact fractions."""
        return self.ints * (Fraction(2) ** self.exp)

    def floats(self):
        """The entries as floats (correctly rounded)."""
        return np.vectorize(float)(self.fractions())


def ratio(residual, magnitude):
    """max |Res| / M with Res exact (as floats) and M the terms' magnitude."""
    residual = np.abs(residual)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(residual == 0, 0.0, residual / magnitude)
    return float(np.nan_to_num(r, nan=np.inf).max())


def exact_riccati(At, Bt, S, q, R):
    """Relative residual of the stored S in exact arithmetic (no rounding in the residual)."""
    A, B, Sx, Q, Rx = (Exact.of(x) for x in (At, Bt, S, np.diag(q), R))
    SA = Sx @ A
    G = B.T @ SA                                  # 1 x N
    den = Rx + B.T @ Sx @ B
    # Res den = (A' S A - S + Q) den - G' G, then divided by den exactly
    core = A.T @ SA - Sx + Q
    scaled = Exact(core.ints * den.ints[0, 0], core.exp + den.exp) - G.T @ G
    res = scaled.over(den)
    aA, aS, aB = np.abs(At), np.abs(S), np.abs(Bt)
    aG = aB.T @ aS @ aA
    M = aA.T @ aS @ aA + aS + aG.T @ aG / abs(R + (Bt.T @ S @ Bt)[0, 0]) + np.diag(np.abs(q))
    return ratio(res, M)


def exact_lyapunov(At, Bt, F, P):
    """Relative residual of Eq. 10 for the stored P, with A~ - B~ F exactly."""
    Acl = Exact.of(At) - Exact.of(Bt) @ Exact.of(F)
    Px = Exact.of(P)
    res = (Acl.T @ Px @ Acl - Px + Exact.of(np.eye(len(P)))).floats()
    aA, aP = np.abs(Acl.floats()), np.abs(P)
    return ratio(res, aA.T @ aP @ aA + aP + np.eye(len(P)))


def exact_kalman(A, R_v, R_e, n, P):
    """Relative residual of the filter's Riccati equation for the stored prior P, exactly.

    ``Res = A_n (P - P (P + R_e)^-1 P) A_n' + Q_n - P`` with A_n and Q_n exact from A and
    R_v, the inverse by Gauss-Jordan elimination in fractions.
    """
    Ax, Rv = Exact.of(A), Exact.of(np.diag(R_v))
    An, Qn = Exact.of(np.eye(4)), Exact.of(np.zeros((4, 4)))
    for _ in range(n):
        Qn = Qn + An @ Rv @ An.T
        An = Ax @ An
    Pf, Anf, Qnf = Exact.of(P).fractions(), An.fractions(), Qn.fractions()
    M = [list(row) + [Fraction(int(i == j)) for j in range(4)]
         for i, row in enumerate((Exact.of(P) + Exact.of(np.diag(R_e))).fractions())]
    for c in range(4):
        p = next(r for r in range(c, 4) if M[r][c] != 0)
        M[c], M[p] = M[p], M[c]
        M[c] = [v / M[c][c] for v in M[c]]
        for r in range(4):
            if r != c and M[r][c] != 0:
                M[r] = [a - M[r][c] * b for a, b in zip(M[r], M[c])]
    inv = np.array([row[4:] for row in M], dtype=object)
    post = Pf - Pf.dot(inv).dot(Pf)
    res = np.vectorize(float)(Anf.dot(post).dot(Anf.T) + Qnf - Pf)
    aA, aP = np.abs(np.vectorize(float)(Anf)), np.abs(P)
    aK = np.abs(P @ np.linalg.inv(P + np.diag(R_e)))
    return ratio(res, aA @ (aP + aK @ aP) @ aA.T + np.abs(np.vectorize(float)(Qnf)) + aP)


_EXACT = {}


def exact_residuals(D, q, R):
    """(Riccati, Lyapunov) exact relative residuals of a design, computed once per design."""
    key = (D.T_u, D.n, D.d, tuple(q[:4 + D.d]), R)
    if key not in _EXACT:
        _EXACT[key] = (exact_riccati(D.At, D.Bt, D.S, np.array(q[:4 + D.d]), R),
                       exact_lyapunov(D.At, D.Bt, D.F, D.P))
    return _EXACT[key]


def test_the_exact_residual_agrees_with_the_reported_one_and_sees_a_perturbation():
    # The independent measure itself, on the issue's case (Eq. 28, L = 20 ms, extra_delay =
    # 5 ms): the refined S passes, the same S with one entry moved by 2^-20 of itself
    # (far below what the old 1e-8 check could see) does not.
    q = paper_weights(28, 5)
    D = design(L=0.02, extra_delay=0.005, q=q)
    good = exact_riccati(D.At, D.Bt, D.S, np.array(q), 1.0)
    assert good <= residual_bound(9)
    assert good == pytest.approx(D.riccati_residual, abs=residual_bound(9))
    # control.dlqr's own solution, before the Newton steps, is refused by the exact measure
    import control
    from controller_fmu.design import _balance
    s = _balance(D.At)
    _, Sh, _ = control.dlqr(D.At / s[:, None] * s, D.Bt / s[:, None], np.diag(q) * np.outer(s, s),
                            1.0)
    assert exact_riccati(D.At, D.Bt, Sh / np.outer(s, s), np.array(q), 1.0) > residual_bound(9)
    S = D.S.copy()
    S[2, 3] = S[3, 2] = S[2, 3] * (1 + 2.0 ** -20)
    assert exact_riccati(D.At, D.Bt, S, np.array(q), 1.0) > 1e3 * residual_bound(9)
    # and a P off by as much fails Eq. 10's exact check
    P = D.P.copy()
    P[0, 0] *= 1 + 2.0 ** -20
    assert exact_lyapunov(D.At, D.Bt, D.F, P) > 1e3 * residual_bound(9)


# -- the grid, Python build ---------------------------------------------------------------

# The exact MPC's cases (the proposed law's design with another search) in the full tier.
@pytest.mark.parametrize("method, equation", [
    pytest.param(m, e, id=f"{METHODS[m]}-Eq{e}", marks=[pytest.mark.slow] if m == 3 else [])
    for m in METHODS for e in EQUATIONS[m]])
def test_every_design_of_the_grid_is_accepted_to_the_accuracy_of_the_arithmetic(
        method, equation, record_property):
    rows, worst = [], {}
    for T_y, T_u, L, extra in grid(method):
        d = round((L + extra) / T_u)
        q = paper_weights(equation, d)
        for kalman in (False, True):
            settings = ControllerSettings(method=method, T_y=T_y, T_u=T_u, L=L, extra_delay=extra,
                                          q=q, kalman=kalman, n_max=8)
            c = MultirateController(settings)             # accepted, or the test fails here
            D, N = c.design, 4 + d
            bound = residual_bound(N)
            ric_x, lyap_x = exact_residuals(D, q, 1.0)
            checks = {"riccati": (D.riccati_residual, ric_x, bound),
                      "lyapunov": (D.lyapunov_residual, lyap_x, bound)}
            if kalman:
                K, P, kal = kalman_gain(D.A, np.diag(settings.R_v), np.diag(settings.R_e), c.n)
                assert np.array_equal(K, c.kalman_gain)     # the controller's own gain
                checks["kalman"] = (kal, exact_kalman(D.A, settings.R_v, settings.R_e, c.n, P),
                                    residual_bound(4))
            for name, (reported, exact, b) in checks.items():
                assert reported <= b and exact <= b, (name, T_y, L, extra, reported, exact)
                # the reported (double) residual is the exact one up to its own rounding
                assert abs(reported - exact) <= b, (name, T_y, L, extra, reported, exact)
                worst[name] = max(worst.get(name, 0.0), exact / (b / RESIDUAL_ULPS))
            assert np.abs(np.linalg.eigvals(D.At - D.Bt @ D.F)).max() < 1
            cells = []
            for name in ("riccati", "lyapunov", "kalman"):
                cells += ([f"{v:.1e}" for v in checks[name][:2]] if name in checks else ["-", "-"])
            rows.append((T_y, T_u, L, extra, kalman, N, *cells))
    print(f"\n{METHODS[method]} law, Eq. {equation}: {len(rows)} designs, all accepted "
          f"(bound {RESIDUAL_ULPS} N eps; <= {NEWTON_STEPS} Newton steps); relative residuals "
          f"as reported / exact")
    print(f"{'T_y':>6} {'T_u':>6} {'L':>6} {'extra':>6} {'KF':>3} {'N':>3}  "
          f"{'Riccati':>17}  {'Lyapunov':>17}  {'Kalman':>17}")
    for T_y, T_u, L, extra, kalman, N, *r in rows:
        print(f"{T_y:6.3f} {T_u:6.3f} {L:6.3f} {extra:6.3f} {'on' if kalman else 'off':>3} "
              f"{N:3d}  {r[0]:>8}/{r[1]:>8}  {r[2]:>8}/{r[3]:>8}  {r[4]:>8}/{r[5]:>8}")
    print("largest exact residual in units of N eps: "
          + ", ".join(f"{k} {v:.3f}" for k, v in worst.items()))
    for name, value in worst.items():
        record_property(f"largest_exact_{name}_residual_per_N_eps", round(value, 4))
    assert len(rows) == 2 * len(list(grid(method)))


# -- the grid, native build ---------------------------------------------------------------

def designs_of_the_grid():
    """Every distinct LQ design of the grid: ``(T_u, n, L, extra_delay, equation)``."""
    seen = []
    for method in (1, 2):                     # the exact law shares the proposed law's design
        for equation in EQUATIONS[method]:
            for T_y, T_u, L, extra in grid(method):
                seen.append((T_u, round(T_y / T_u), L, extra, equation))
    return seen


def test_the_native_design_of_the_grid_equals_the_python_design(harness, record_property):
    # The C design (its own solver, structure-preserving doubling, and its own Newton steps):
    # accepted everywhere, its residuals within the bound, its P and Kalman prior exact-checked,
    # and its F, P, K those of the Python design to round-off.
    from table_model.model import SENSOR_NOISE_VARIANCE
    from controller_fmu.estimator import R_V_PAPER
    worst = {"F": 0.0, "P": 0.0, "K": 0.0, "riccati": 0.0, "lyapunov": 0.0, "kalman": 0.0}
    count = 0
    for T_u, n, L, extra, equation in designs_of_the_grid():
        d = round((L + extra) / T_u)
        N, q = 4 + d, paper_weights(equation, d)
        D = design(T_u=T_u, n=n, L=L, extra_delay=extra, q=q)
        for steps in sorted({n, 1}):          # the lifted gain and Eq. 24 as written
            rc, why, C = c_design(harness, DEFAULT_COEFFICIENTS, T_u, n, d, q, kalman_steps=steps)
            assert rc == 0, (T_u, n, L, extra, equation, why)
            ric, lyap, kal, _ = C["residuals"]
            assert ric <= residual_bound(N) and lyap <= residual_bound(N)
            assert kal <= residual_bound(4)
            assert exact_lyapunov(D.At, D.Bt, C["F"][None, :N], C["P"][:N, :N]) <= residual_bound(N)
            assert exact_kalman(D.A, R_V_PAPER, SENSOR_NOISE_VARIANCE, steps,
                                C["kalman_P"]) <= residual_bound(4)
            K, _, _ = kalman_gain(D.A, np.diag(R_V_PAPER), np.diag(SENSOR_NOISE_VARIANCE), steps)
            for name, a, b in (("F", C["F"][:N], D.F[0]), ("P", C["P"][:N, :N], D.P),
                               ("K", C["K"], K)):
                worst[name] = max(worst[name], entrywise(a, b))
            for name, value, size in (("riccati", ric, N), ("lyapunov", lyap, N),
                                      ("kalman", kal, 4)):
                worst[name] = max(worst[name], value / (size * EPS))
            count += 1
    print(f"\nnative design, {count} designs of the grid: largest entrywise difference to the "
          f"Python design F {worst['F']:.2e}, P {worst['P']:.2e}, K {worst['K']:.2e}; largest "
          f"relative residuals in units of N eps: Riccati {worst['riccati']:.3f}, Lyapunov "
          f"{worst['lyapunov']:.3f}, Kalman {worst['kalman']:.3f}")
    for name, value in worst.items():
        record_property(f"native_largest_{name}", float(f"{value:.3e}"))
    assert worst["F"] < 1e-10 and worst["P"] < 1e-10 and worst["K"] < 1e-10


# -- both FMUs on a subset ----------------------------------------------------------------

#: The issue's case (``cosim run kalman --set extra_delay=0.005``), the designs the old
#: 1e-8 check refused the most (8.6e-8 and 2.3e-8), and the longest delay lines the built
#: FMU (n <= 4) takes, with every method and the Kalman filter on and off.
SUBSET = [
    (dict(method=2, T_y=0.02, T_u=0.005, L=0.02, extra_delay=0.005, kalman=True), 28),
    (dict(method=3, T_y=0.02, T_u=0.005, L=0.04, extra_delay=0.01, kalman=True), 28),
    (dict(method=1, T_y=0.02, T_u=0.02, L=0.04, extra_delay=0.06, kalman=True), 27),
    (dict(method=2, T_y=0.01, T_u=0.005, L=0.04, extra_delay=0.015, kalman=True,
          kalman_gain=2), 21),
    (dict(method=3, T_y=0.005, T_u=0.005, L=0.04, extra_delay=0.015), 28),
    (dict(method=1, T_y=0.005, T_u=0.005, L=0.04, extra_delay=0.015), 17),
]


def fmu_parameters(settings, equation):
    d = round((settings["L"] + settings["extra_delay"]) / settings["T_u"])
    return {**settings, **{f"q[{j}]": v for j, v in enumerate(paper_weights(equation, d), 1)}}


def logged_residuals(path, params):
    """The relative residuals an FMU logs for its design (instantiated with ``params``)."""
    import re
    fmu = ExtractedFmu(path)
    inst = FmuInstance(fmu, "design")
    try:
        inst.instantiate(parameters=params)
        line = next(m for m in inst.log if "design:" in m)
    finally:
        inst.free()
        fmu.cleanup()
    found = re.search(r"relative residuals: Riccati ([0-9.e+-]+), Lyapunov ([0-9.e+-]+)", line)
    return float(found.group(1)), float(found.group(2))


@pytest.mark.parametrize("settings, equation", SUBSET,
                         ids=[f"{METHODS[s['method']]}-Eq{e}-L{s['L']}-extra{s['extra_delay']}"
                              f"{'-KF' if s.get('kalman') else ''}" for s, e in SUBSET])
def test_both_fmus_accept_the_design_and_give_the_same_loop(fmus, native_fmus, settings,
                                                            equation):
    from cosim.host.fmus import run_cosim
    from cosim.host.schedule import Schedule
    params = fmu_parameters(settings, equation)
    N = 4 + round((settings["L"] + settings["extra_delay"]) / settings["T_u"])
    for build in (fmus, native_fmus):
        ric, lyap = logged_residuals(build[CONTROLLER], params)
        assert ric <= residual_bound(N) and lyap <= residual_bound(N)
    # The same gains: the closed loops (a master that adds the design's extra delay) agree to
    # round-off in every recorded signal, the valve commands exactly.
    schedule = Schedule(T_plant=0.005, T_y=settings["T_y"], stop_time=2.0,
                        master_delay=settings["extra_delay"])
    plant = {"impulse_time": 0.5, "sensor_noise": bool(settings.get("kalman")), "seed": 7}
    runs = []
    for build in (fmus, native_fmus):
        p, c = ExtractedFmu(build[PLANT]), ExtractedFmu(build[CONTROLLER])
        try:
            runs.append(run_cosim(schedule, p, c, plant, params))
        finally:
            p.cleanup()
            c.cleanup()
    ref, nat = runs
    assert nat.keys() == ref.keys()
    for name in ref:
        a, b = nat[name][:-1], ref[name][:-1]
        assert np.all(np.abs(a - b) <= 1e-9 * max(np.abs(b).max(), 1e-300)), name
    assert np.array_equal(nat["u"][:-1], ref["u"][:-1])
    assert np.count_nonzero(ref["u"][:-1]) > 5                  # the law acted


# -- designs that cannot be solved --------------------------------------------------------

ZERO_Q = {f"q[{j}]": 0.0 for j in range(1, 21)}
ZERO_R_V = {f"R_v[{j}]": 0.0 for j in range(1, 5)}
UNSOLVABLE = [
    (ZERO_Q, "the LQ design has no stabilizing solution: Q does not weight the mode at 1+0j "
             "(|z| = 1); one of q[1], q[3], q[4] (the states it moves) must be > 0"),
    ({"q[1]": 0.0, "q[2]": 1e9, "q[3]": 0.0, "q[4]": 0.0},
     "Q does not weight the mode at 1+0j (|z| = 1); one of q[1], q[3], q[4]"),
    ({"kalman": True, **ZERO_R_V},
     "the Kalman filter has no stabilizing gain: the process noise R_v does not excite the "
     "mode at 1+0j (|z| = 1); one of R_v[1], R_v[3], R_v[4] (the states whose noise reaches "
     "it) must be > 0"),
    ({"b_u": 0.0}, "the design model is not stabilizable: the mode at"),
]


def test_unsolvable_designs_are_refused_in_the_same_words_by_the_python_core():
    # The core the pythonfmu FMU runs (its FMU refusals: tests/test_controller_fmu.py).
    for changes, words in UNSOLVABLE:
        params = ControllerSettings(n_max=4).parameters()
        params.update(changes)
        from controller_fmu.parameters import settings_from_parameters
        with pytest.raises(ValueError, match=re.escape(words)):
            MultirateController(settings_from_parameters(params, 4))


@pytest.mark.parametrize("changes, words", UNSOLVABLE, ids=["q=0", "q_phys=0", "R_v=0", "b_u=0"])
def test_the_native_fmu_refuses_an_unsolvable_design_with_fmi2Error_and_stays_usable(
        native_fmus, changes, words):
    fmu = ExtractedFmu(native_fmus[CONTROLLER])
    try:
        error = refusal_at_instantiation(fmu, changes, "bad")
        assert error.status == 3                                 # fmi2Error, never fatal
        assert words in " ".join(error.log), error.log
        good = FmuInstance(fmu, "good")                          # other parameters: it works
        good.instantiate(parameters=fmu_parameters(SUBSET[0][0], SUBSET[0][1]))
        good.do_step(0.0, 0.02)
        good.free()
    finally:
        fmu.cleanup()
