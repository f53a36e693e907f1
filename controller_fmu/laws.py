"""Control laws: the quantizer (Eq. 6), the conventional switching law (Eq. 19-20),
the paper's gradient-based multirate MPC (Steps 1-5, Eq. 15) and the exact MPC.

All laws take the augmented state ``x~`` (Eq. 4) and return the decision plus
diagnostics; they never see pythonfmu.

Reading of Step 2 (the paper cites Maruyama et al. 2013/2015 for the update)
-----------------------------------------------------------------------------
On the three-level grid ``{G-, 0, G+}^n`` the iterate moves, simultaneously in
every element, one level against the sign of the gradient of Eq. 13::

    g = dJ/dU (U^l) = 2 Y' x~ + 2 X U^l
    level(U^{l+1}_j) = clip(level(U^l_j) - sign(g_j), -1, +1)

This is the discrete analogue of a gradient step: each element moves to the
neighbouring level in the descent direction of its partial derivative. With
all elements moving at once the iterates overshoot and end in a cycle; the
paper's Step 2 stops at a 2-cycle ``U^{l+1} = U^{l-1}`` and Step 3 keeps the
better of ``U^l, U^{l+1}``. Two guards the paper does not need to state: a
fixed point (no element can move) also stops, with itself as the candidate,
and a longer cycle stops with its best member.

Step 4 then refines one element at a time: each element is shifted one level
in its descent direction (the only direction in which a one-level shift of a
convex quadratic can decrease J), the best of these shifts is taken while it
lowers J. The paper writes ``j in {1, ..., n-1}`` for the shifted element
``u[k'+j]`` of ``U = [u[k'], ..., u[k'+n-1]]`` (Eq. 7): literally, the first
command ``u[k']`` never shifts in Step 4. By default (``step4_range = 1``) we
let every element of U shift, reading the index range as a typo (element
``u[k']`` is as free as the others); ``step4_range = 2`` is the literal reading
(elements 2..n of U; for n = 1 Step 4 then does nothing).

The result is a local minimum under single-element shifts, not always the
global one: :func:`exact_search` is the yardstick.
"""

from __future__ import annotations

from itertools import product
from typing import NamedTuple

import numpy as np

from .interpretations import STEP4_ALL, STEP4_PAPER

__all__ = ["quantize", "MpcProblem", "Decision", "gradient_search", "exact_search",
           "continuous_search", "mpc_decision", "conventional_decision"]


def quantize(sigma, G_plus, G_minus):
    """Three-valued quantizer of Eq. 6 with thresholds ``G_plus / 2`` and ``G_minus / 2``.

    Parameters
    ----------
    sigma : float or array_like
        Continuous input [kg/s].
    G_plus, G_minus : float
        Valve flows [kg/s], ``G_plus > 0 > G_minus``.

    Returns
    -------
    ndarray
        ``G_plus`` where ``sigma >= G_plus / 2``, ``G_minus`` where
        ``sigma <= G_minus / 2``, 0 elsewhere.
    """
    sigma = np.asarray(sigma, dtype=float)
    return np.where(sigma >= 0.5 * G_plus, G_plus, np.where(sigma <= 0.5 * G_minus, G_minus, 0.0))


class MpcProblem:
    """The discrete problem ``min J(U) = 2 x' Y U + U' X U`` over ``{G-, 0, G+}^n``.

    Parameters
    ----------
    X : ndarray, shape (n, n)
    Y : ndarray, shape (N, n)
    W : ndarray, shape (N, N)
        ``Delta V(U) = J(U) + x' W x``.
    G_plus, G_minus : float
        Valve flows [kg/s].
    """

    def __init__(self, X, Y, W, G_plus, G_minus):
        self.X, self.Y, self.W = X, Y, W
        self.X_rows = X.tolist()
        self.n = X.shape[0]
        self.levels = np.array([G_minus, 0.0, G_plus])
        self._candidates = None
        self._quadratic = None

    def linear_term(self, x):
        """``2 Y' x``, shape (n,)."""
        return 2.0 * (self.Y.T @ x)

    def cost(self, U, lin):
        """J(U) given ``lin = 2 Y' x``."""
        return float(lin @ U + U @ self.X @ U)

    def delta_v(self, U, x, lin):
        """Delta V of Eq. 16 for the decision U."""
        return self.cost(U, lin) + float(x @ self.W @ x)

    @property
    def candidates(self):
        """All ``3^n`` input sequences, shape (3^n, n), the zero sequence first."""
        if self._candidates is None:
            order = np.array([0.0, self.levels[0], self.levels[2]])   # zero first: ties keep 0
            C = np.array(list(product(order, repeat=self.n)))
            self._candidates = C
            self._quadratic = np.einsum("ij,jk,ik->i", C, self.X, C)
        return self._candidates


class Decision(NamedTuple):
    """One decision of a control law.

    Attributes
    ----------
    U : ndarray, shape (n,)
        Inputs applied over the next n input periods [kg/s].
    U_opt : ndarray, shape (n,)
        The search result before the branch condition [kg/s].
    J : float
        Cost of ``U_opt`` (Eq. 12).
    V : float
        ``x~' P x~`` now (Eq. 9).
    dV : float
        Delta V of ``U_opt`` (Eq. 16 or 20).
    branch : bool
        Whether the branch condition held (``U = U_opt``).
    iterations : int
        Gradient iterations (0 for the other searches).
    """

    U: np.ndarray
    U_opt: np.ndarray
    J: float
    V: float
    dV: float
    branch: bool
    iterations: int = 0


def gradient_search(problem, x, max_iterations=None, lin=None, step4_range=STEP4_ALL):
    """The paper's Steps 1-4 (see the module docstring for the update rule).

    Parameters
    ----------
    problem : MpcProblem
    x : ndarray, shape (N,)
        Augmented state.
    max_iterations : int, optional
        Bound on Step 2's iterations; default ``3^n`` (the grid size), which a
        deterministic walk on the grid cannot exceed without repeating.
    lin : ndarray, optional
        ``2 Y' x`` if already computed.
    step4_range : {1, 2}
        Elements Step 4 may shift: 1 every element of U, 2 only
        ``u[k'+1] .. u[k'+n-1]`` (the paper's ``j = 1..n-1`` literally).

    Returns
    -------
    U : ndarray, shape (n,)
    iterations : int
        Step 2 iterations done.
    """
    if step4_range not in (STEP4_ALL, STEP4_PAPER):
        raise ValueError(f"step4_range = {step4_range!r} must be {STEP4_ALL} (every element) "
                         f"or {STEP4_PAPER} (j = 1..n-1)")
    # Plain Python on short lists: for n <= 8 this is several times faster than
    # numpy, whose per-call overhead dominates on 4-element vectors.
    lin = (problem.linear_term(x) if lin is None else lin).tolist()
    X = problem.X_rows                    # symmetric: row j is also column j
    levels = problem.levels.tolist()      # [G-, 0, G+]: level index i -> levels[i + 1]
    n = problem.n

    def gradient(idx):                    # Eq. 13: lin + 2 X U, skipping the zeros of U
        g = list(lin)
        for j, i in enumerate(idx):
            if i:
                u2 = 2.0 * levels[i + 1]
                g = [gr + u2 * xr for gr, xr in zip(g, X[j])]
        return g

    def cost(idx):                        # Eq. 12
        U = [levels[i + 1] for i in idx]
        return sum(u * (lin[r] + sum(xr * v for xr, v in zip(X[r], U)))
                   for r, u in enumerate(U) if u)

    idx = (0,) * n                        # Step 1: U^0 = 0 (level indices -1, 0, +1)
    seen = {idx: 0}
    path = [idx]
    limit = 3 ** n if max_iterations is None else max_iterations
    iterations = 0
    candidates = [idx]
    g = list(lin)
    while iterations < limit:             # Step 2
        nxt = tuple(i + (gj < 0) - (gj > 0) if -1 <= i + (gj < 0) - (gj > 0) <= 1 else i
                    for i, gj in zip(idx, g))
        iterations += 1
        if nxt == idx:                    # nothing can move
            break
        if len(path) >= 2 and nxt == path[-2]:
            candidates = [path[-1], nxt]  # the paper's oscillation U^{l+1} = U^{l-1}
            break
        if nxt in seen:                   # a longer cycle
            candidates = path[seen[nxt]:]
            break
        seen[nxt] = len(path)
        path.append(nxt)
        idx = nxt
        candidates = [idx]
        g = gradient(idx)
    # Step 3: the better candidate.
    idx = list(min(candidates, key=cost) if len(candidates) > 1 else candidates[0])
    # Step 4: shift single elements in their descent direction while J decreases.
    # Shifting element j by delta changes J by exactly delta * (g_j + X_jj delta).
    g = gradient(idx)
    shiftable = range(0 if step4_range == STEP4_ALL else 1, n)
    while True:
        best, best_j, best_delta = 0.0, -1, 0.0
        for j in shiftable:
            target = idx[j] + (g[j] < 0) - (g[j] > 0)
            if target == idx[j] or not -1 <= target <= 1:
                continue
            delta = levels[target + 1] - levels[idx[j] + 1]
            change = delta * (g[j] + X[j][j] * delta)
            if change < best:
                best, best_j, best_delta = change, j, delta
        if best_j < 0:
            break
        idx[best_j] += (best_delta > 0) - (best_delta < 0)
        g = [gr + 2.0 * best_delta * xr for gr, xr in zip(g, X[best_j])]
    return np.array([levels[i + 1] for i in idx]), iterations


def exact_search(problem, x, lin=None):
    """Global minimiser of J over all ``3^n`` sequences (vectorized).

    Returns
    -------
    U : ndarray, shape (n,)
        The first minimiser in :attr:`MpcProblem.candidates` order (zero first).
    """
    C = problem.candidates
    lin = problem.linear_term(x) if lin is None else lin
    costs = C @ lin + problem._quadratic
    return C[int(np.argmin(costs))].copy()


def continuous_search(problem, x, lin=None):
    """Unconstrained minimiser ``-X^-1 Y' x`` (the "continuous actuator")."""
    lin = problem.linear_term(x) if lin is None else lin
    return np.linalg.solve(problem.X, -0.5 * lin)


def mpc_decision(problem, x, P, method, dV_threshold=0.0, step4_range=STEP4_ALL):
    """Search, then the branch condition of Eq. 15.

    Parameters
    ----------
    problem : MpcProblem
    x : ndarray, shape (N,)
        Augmented state.
    P : ndarray
        Lyapunov matrix (for V).
    method : {"gradient", "exact", "continuous"}
    dV_threshold : float
        Branch threshold: ``U_opt`` is applied if ``J(U_opt) <= 0`` and
        ``Delta V < dV_threshold`` (0 in Eq. 15, -1.5e5 in Sec. 6.3).
    step4_range : {1, 2}
        Step 4's index range for the gradient search (see :func:`gradient_search`).

    Returns
    -------
    Decision
    """
    iterations = 0
    lin = problem.linear_term(x)
    if method == "gradient":
        U_opt, iterations = gradient_search(problem, x, lin=lin, step4_range=step4_range)
    elif method == "exact":
        U_opt = exact_search(problem, x, lin=lin)
    elif method == "continuous":
        U_opt = continuous_search(problem, x, lin=lin)
    else:
        raise ValueError(f"unknown MPC search {method!r}")
    J = problem.cost(U_opt, lin)
    dV = problem.delta_v(U_opt, x, lin)
    branch = J <= 0.0 and dV < dV_threshold
    U = U_opt if branch else np.zeros_like(U_opt)
    return Decision(U=U, U_opt=U_opt, J=J, V=float(x @ P @ x), dV=dV, branch=bool(branch),
                    iterations=iterations)


def conventional_decision(x, F, P, At, Bt, G_plus, G_minus, dV_threshold=0.0, continuous=False):
    """Single-rate switching law of Eq. 19-20.

    ``u = phi(-F x~)`` if ``Delta V_c < dV_threshold`` with that u, else 0.

    Parameters
    ----------
    x : ndarray, shape (N,)
        Augmented state.
    F : ndarray, shape (1, N)
        LQ gain.
    P : ndarray, shape (N, N)
        Lyapunov matrix of Eq. 18.
    At, Bt : ndarray
        Augmented model at the law's period.
    G_plus, G_minus : float
        Valve flows [kg/s].
    dV_threshold : float
    continuous : bool
        Use ``phi(sigma) = sigma`` (the paper's "continuous actuator").

    Returns
    -------
    Decision
        With ``U`` of length 1.
    """
    sigma = float(-(F @ x)[0])
    u = sigma if continuous else float(quantize(sigma, G_plus, G_minus))
    x_next = At @ x + Bt[:, 0] * u
    V = float(x @ P @ x)
    dV = float(x_next @ P @ x_next) - V
    J = dV - float(x @ (At.T @ P @ At - P) @ x)
    branch = dV < dV_threshold
    U_opt = np.array([u])
    return Decision(U=U_opt if branch else np.zeros(1), U_opt=U_opt, J=J, V=V, dV=dV,
                    branch=bool(branch))
