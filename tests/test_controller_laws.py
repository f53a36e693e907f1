"""The control laws against brute force, and the gradient search against the exact one."""

from itertools import product

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller_fmu.controller import ControllerSettings, MultirateController
from controller_fmu.laws import (conventional_decision, exact_search, gradient_search,
                                 mpc_decision, quantize)

G_PLUS, G_MINUS = 2.70e-4, -2.57e-4
LEVELS = (G_MINUS, 0.0, G_PLUS)


@pytest.fixture(scope="module")
def mpc():
    return MultirateController(ControllerSettings(method=3))


def states(n_delay=4):
    """Augmented states of the size seen in closed loop (m, m/s, Pa, Pa, then past flows)."""
    scale = st.floats(-1.0, 1.0, allow_nan=False)
    return st.tuples(scale, scale, scale, scale,
                     st.tuples(*[st.sampled_from(LEVELS)] * n_delay)).map(
        lambda t: np.array([t[0] * 5e-4, t[1] * 5e-2, t[2] * 800, t[3] * 300, *t[4]]))


def test_quantizer_thresholds_are_half_the_levels():
    sigma = np.array([-1e-3, G_MINUS / 2, G_MINUS / 2 + 1e-12, 0.0, G_PLUS / 2 - 1e-12,
                      G_PLUS / 2, 1e-3])
    assert list(quantize(sigma, G_PLUS, G_MINUS)) == [G_MINUS, G_MINUS, 0, 0, 0, G_PLUS, G_PLUS]


def brute_force(controller, x):
    """Minimise V[i+1] over every sequence, stepping the augmented model one step at a time."""
    D = controller.design
    best, best_U = np.inf, None
    for U in product(LEVELS, repeat=controller.n):
        xn = x.copy()
        for u in U:
            xn = D.At @ xn + D.Bt[:, 0] * u
        V = xn @ D.P @ xn
        if V < best:
            best, best_U = V, np.array(U)
    return best_U, best


@given(states())
def test_exact_search_equals_brute_force(mpc, x):
    U = exact_search(mpc.problem, x)
    U_bf, V_bf = brute_force(mpc, x)
    D = mpc.design
    xn = D.Am @ x + D.Bm @ U
    # Same sequence, or (on an exact tie) one just as good.
    assert np.array_equal(U, U_bf) or xn @ D.P @ xn == pytest.approx(V_bf, rel=1e-12)


def cost(controller, x, U):
    """J of Eq. 12 from V[i+1] - (x' A_m' P A_m x), stepping the augmented model (no X, Y)."""
    D = controller.design
    free, forced = x.copy(), x.copy()
    for u in U:
        free = D.At @ free
        forced = D.At @ forced + D.Bt[:, 0] * u
    return forced @ D.P @ forced - free @ D.P @ free


@given(states())
def test_gradient_search_never_beats_the_exact_one(mpc, x):
    lin = mpc.problem.linear_term(x)
    Ug, _ = gradient_search(mpc.problem, x)
    Ue = exact_search(mpc.problem, x)
    assert set(Ug) <= set(LEVELS)
    J = lambda U: mpc.problem.cost(np.asarray(U, dtype=float), lin)
    assert J(Ug) >= J(Ue) - 1e-12 * abs(J(Ue))
    # Step 4 ends in a local minimum: no single element moved by one level lowers J
    # (a search that returns zeros, or stops before Step 4, fails here).
    index = [LEVELS.index(u) for u in Ug]
    for j in range(len(Ug)):
        for step in (-1, 1):
            if 0 <= index[j] + step <= 2:
                shifted = list(Ug)
                shifted[j] = LEVELS[index[j] + step]
                assert J(shifted) >= J(Ug) - 1e-12 * abs(J(Ue)), (j, step)


def test_gradient_search_finds_a_known_optimum(mpc):
    """States whose unconstrained minimiser -X^-1 Y' x is a grid point U*: the discrete optimum
    is U* itself (J is convex), and the paper's search must return it."""
    D = mpc.design
    X, Y = D.X, D.Y
    scale = np.array([5e-4, 5e-2, 800, 300, 3e-4, 3e-4, 3e-4, 3e-4])
    M = Y.T * scale                                   # Y' x = M x_s with x = scale * x_s
    null = np.linalg.svd(M)[2][M.shape[0]:].T         # directions that leave Y' x unchanged
    rng = np.random.default_rng(9)
    for U_star in product(LEVELS, repeat=4):
        U_star = np.array(U_star)
        for _ in range(5):
            xs = np.linalg.lstsq(M, -X @ U_star, rcond=None)[0] + null @ rng.normal(0, 1, 4)
            x = scale * xs
            # U* is the optimum: brute force over the grid, by the stepped cost
            costs = {U: cost(mpc, x, U) for U in product(LEVELS, repeat=4)}
            assert min(costs, key=costs.get) == tuple(U_star)
            assert np.array_equal(gradient_search(mpc.problem, x)[0], U_star), (U_star, x)


def test_gradient_search_shortfall_distribution(mpc, record_property):
    # Many random states: how often the paper's search finds the optimum, and how far off it is.
    rng = np.random.default_rng(0)
    N = 4000
    xs = np.column_stack([rng.normal(0, 3e-4, N), rng.normal(0, 2e-2, N), rng.normal(0, 300, N),
                          rng.normal(0, 100, N), rng.choice(LEVELS, (N, 4))])
    shortfall = []
    for x in xs:
        lin = mpc.problem.linear_term(x)
        Jg = mpc.problem.cost(gradient_search(mpc.problem, x)[0], lin)
        Je = mpc.problem.cost(exact_search(mpc.problem, x), lin)
        shortfall.append((Jg - Je) / abs(Je) if Je else 0.0)
    shortfall = np.array(shortfall)
    optimal = float(np.mean(shortfall <= 1e-12))
    record_property("gradient_optimal_fraction", optimal)
    record_property("gradient_median_shortfall_when_not_optimal",
                    float(np.median(shortfall[shortfall > 1e-12])))
    assert np.all(shortfall >= -1e-12)              # never better than the optimum
    assert optimal > 0.9                            # the paper's search is a good heuristic here
    assert shortfall.max() <= 1.0 + 1e-12           # J(U_grad) <= 0 = J(0): never worse than no action


def test_branch_condition_failing_gives_zeros(mpc):
    rng = np.random.default_rng(4)
    found = 0
    for _ in range(5000):
        # Sparse states (some physical entries zero) often have Delta V >= 0 for every U.
        physical = rng.normal(0, [3e-4, 2e-2, 300, 100]) * rng.choice([0, 1], 4)
        x = np.concatenate([physical, rng.choice(LEVELS, 4)])
        d = mpc_decision(mpc.problem, x, mpc.design.P, "exact", 0.0)
        if np.any(d.U_opt) and not d.dV < 0:
            found += 1
            assert not d.branch and np.all(d.U == 0)
        if d.branch:
            assert d.J <= 0 and d.dV < 0 and np.array_equal(d.U, d.U_opt)
    assert found > 0, "no state with a failing branch condition was sampled"
    # A threshold no Delta V can beat: never act.
    x = np.array([3e-4, 0, 0, 0, 0, 0, 0, 0])
    assert np.any(mpc_decision(mpc.problem, x, mpc.design.P, "exact", 0.0).U)
    assert not np.any(mpc_decision(mpc.problem, x, mpc.design.P, "exact", -1e300).U)


def test_conventional_law_is_eq_19_20():
    c = MultirateController(ControllerSettings(method=1, T_y=0.02, T_u=0.02))
    D = c.design
    rng = np.random.default_rng(5)
    for _ in range(300):
        x = np.concatenate([rng.normal(0, [3e-4, 2e-2, 300, 100]), rng.choice(LEVELS, 1)])
        sigma = -(D.F @ x)[0]
        u = G_PLUS if sigma >= G_PLUS / 2 else (G_MINUS if sigma <= G_MINUS / 2 else 0.0)
        xn = D.At @ x + D.Bt[:, 0] * u
        dVc = xn @ D.P @ xn - x @ D.P @ x
        d = conventional_decision(x, D.F, D.P, D.At, D.Bt, G_PLUS, G_MINUS)
        assert d.dV == pytest.approx(dVc, rel=1e-9, abs=1e-9 * abs(x @ D.P @ x))
        assert d.U[0] == (u if dVc < 0 else 0.0)


def test_continuous_actuator_uses_the_unquantized_optimum():
    c = MultirateController(ControllerSettings(method=3, continuous_actuator=True))
    x = np.array([2e-4, -1e-2, 50, 20, 0, 0, 0, 0])
    d = c._law(x)
    grad = 2 * c.design.Y.T @ x + 2 * c.design.X @ d.U_opt        # Eq. 13 at the optimum
    assert np.abs(grad).max() < 1e-9 * np.abs(2 * c.design.Y.T @ x).max()
    conv = MultirateController(ControllerSettings(method=1, T_y=0.02, T_u=0.02,
                                                  continuous_actuator=True))
    xc = x[:5]
    assert conv._law(xc).U_opt[0] == pytest.approx(-(conv.design.F @ xc)[0], rel=1e-15)
