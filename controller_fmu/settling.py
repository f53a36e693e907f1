"""The settling mode (beyond the paper): bring the table's rest position onto the valve's lattice.

Both of the paper's laws stop acting while the table still rests off zero: a
persistent offset below one pulse costs the MPC's terminal term ``x~' P x~``
almost nothing (it assumes a continuous input would remove it later), and the
conventional law's quantizer has a dead band of its own. The valve can do much
better, because the table's air content is an integrator: with the valves
closed the table comes to rest at a position fixed by the air it holds, and
each pulse moves that rest position by a known step.

The mode is a supervisor on top of any law (conventional, gradient or exact
MPC, with or without the Kalman filter), active only while the law is quiet:

1. The rest position is ``r = rest_gain @ x~`` (:func:`rest_gain`): constant
   while the valves stay closed, whatever the ball does. Over the *window*
   since the last command the mode estimates the state at the window's start,
   ``x_0``, by weighted least squares from every measurement of the window and
   the design model's free response (:class:`RestEstimator`: the commands still
   in the delay line are known), and ``r`` from it. The weights are the
   controller's measurement noise ``R_e``; the standard error of ``r`` is the
   least squares' own, scaled by the window's residuals (so it also grows when
   the model does not fit). Once the table has come to rest the estimate is,
   in effect, the mean of the measured positions.
2. After the law has commanded nothing for ``settle_wait``, the planner
   (:func:`plan_pulses`) chooses the pulse combination, ``i`` G+ and ``j`` G-
   pulses of ``T_y / N`` with ``i + j <= settle_pulses``, that minimises the
   worst case over the confidence interval ``[r - z sigma, r + z sigma]`` of
   the square of the rest offset, plus a price per pulse::

       c(s) = (r + s)^2 + 2 z sigma |s| + price (i + j),   s = i s+ + j s-

   ``c(0) = r^2``: doing nothing wins unless the plan pays for itself even if
   the estimate is ``z`` standard errors off. The price is ``settle_price *
   min(s+, |s-|)^2``: a single pulse is fired once ``|r| > (1 + settle_price)
   / 2`` of a pulse step (with no uncertainty); pairs of G+ and G- pulses,
   whose steps differ by ``s+ + s-``, place the rest on a finer lattice.
3. The plan's pulses go out (up to ``N`` per period; :func:`pulse_sequence`
   orders them so that its pairs do not ring the table), the law keeping
   priority: a nonzero decision of the law cancels the plan. The law itself
   regulates the deviation from the model's response to the mode's pulses (the
   controller's ``feedforward``), so that it does not answer them as if they
   were a disturbance; once a plan is out, the rest it moved the table to is
   the law's again (the controller's ``banked`` shift). Each command starts a
   new window.
4. The valve's gain may be off the design's by up to :data:`GAIN_TOLERANCE`
   (a pulse then moves the table by ``(1 + e)`` times the model's step,
   ``|e| <= GAIN_TOLERANCE``). The feedforward then cancels only part of the
   pulses' response, and the law would answer the rest as a disturbance (with
   the conventional law and the Kalman filter a 30 % stronger valve makes the
   law's own loop unstable, and its first answer runs away). So a decision of
   the law is *held* (the valves stay as the mode has them) when a gain error
   within the tolerance explains it: the law is quiet on its state minus the
   response to the mode's pulses that the design model misses at ``e = -tol,
   0, +tol`` (:class:`Shield`: the design plant at pulse resolution, through
   the controller's own filter). A decision no such error explains is a
   disturbance: the law acts.
5. Each plan's outcome is checked: when the next window finds the rest further
   from where the plan should have put it than the noise and the gain tolerance
   allow (:func:`outcome_surprises`), the model is wrong beyond what the mode
   was built for and it stands down until the law next acts; the law then
   regulates the whole state again, unheld (the controller resets the
   feedforward, the banked shift and the shield).

Each action lowers ``r^2`` by more than the price, so with an exact estimate
the mode acts finitely often and the valves then stay closed; with a gain error
within the tolerance the law never answers the mode's pulses, and beyond it the
mode stops after the plan that shows it and leaves the table to the law: no
limit cycle of the mode and the law. The derivation, the mechanism measured
without these rules and the alternatives are in ``docs/settling.md``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dposv
from table_model.discretization import c2d_zoh
from table_model.model import (conserved_air_weights, continuous_matrices,
                               steady_state_per_air_mass)

__all__ = ["Z_CONFIDENCE", "GAIN_TOLERANCE", "SettlingDesign", "Settler", "RestEstimator",
           "Shield", "rest_gain", "settling_design", "plan_pulses", "pulse_sequence",
           "plan_cost", "outcome_surprises"]

#: Standard errors by which the plan must pay for itself (two-sided ~95 %).
Z_CONFIDENCE = 2.0
#: Relative error of the valve's gain the mode is built for (the robustness study's
#: range of ``b_u``, 0.7 ... 1.3 of the design's): within it the law's decisions that
#: the error explains are held, beyond it (an outcome further off) the mode stands down.
GAIN_TOLERANCE = 0.3


def rest_gain(coeffs, T_u, d):
    """Row ``g`` with ``g @ x~`` the rest position [m] of the augmented state.

    Parameters
    ----------
    coeffs : PlantCoefficients
        The design model (Eq. 1).
    T_u : float
        Input period [s]: each delay state is a command held for ``T_u``.
    d : int
        Delay states of ``x~ = [z, dz, p_a, p_b, u[k-d], ..., u[k-1]]``.

    Returns
    -------
    ndarray, shape (4 + d,)
        [m per unit of each state]: the conserved air content of the physical
        states (:func:`table_model.model.rest_position`), then ``T_u`` kilograms
        per kg/s of every command still in the delay line.
    """
    per_kg = float(steady_state_per_air_mass(coeffs)[0])          # [m/kg]
    physical = per_kg / coeffs.b_u * conserved_air_weights(coeffs)
    return np.concatenate([physical, np.full(int(d), per_kg * T_u)])


def plan_cost(r, sigma, s, pulses, price, z=Z_CONFIDENCE):
    """Cost ``c(s)`` of moving the rest by ``s`` [m] with ``pulses`` pulses (module docstring)."""
    return (r + s) ** 2 + 2.0 * z * sigma * abs(s) + price * pulses


def outcome_surprises(before, sigma_before, shift, after, sigma_after, z=Z_CONFIDENCE,
                      tolerance=GAIN_TOLERANCE):
    """Whether a plan's outcome says the valve's gain is off by more than the tolerance.

    The plan moved the rest, estimated at ``before``, by ``shift`` on the design
    model; the next window estimates it at ``after``. With the gain off by
    ``e``, ``after - before = (1 + e) shift`` plus the two estimates' errors.

    Parameters
    ----------
    before, after : float
        The rest estimates before and after the plan [m].
    sigma_before, sigma_after : float
        Their standard errors [m] (finite).
    shift : float
        The plan's rest shift on the design model [m].
    z : float
        Standard errors of the difference the noise may explain.
    tolerance : float
        Relative gain error the mode accepts.

    Returns
    -------
    bool
        ``|after - before - shift| > z hypot(sigma_before, sigma_after) +
        tolerance |shift|``.
    """
    miss = abs(after - before - shift)
    return miss > z * math.hypot(sigma_before, sigma_after) + tolerance * abs(shift)


def plan_pulses(r, sigma, shift_plus, shift_minus, price, max_pulses, z=Z_CONFIDENCE,
                max_net=None):
    """The pulse combination that brings the rest position closest to zero, at a price.

    Parameters
    ----------
    r : float
        Predicted rest position [m].
    sigma : float
        Its standard error [m].
    shift_plus, shift_minus : float
        Rest shift of one G+ and one G- pulse [m] (``> 0``, ``< 0``).
    price : float
        Price of one pulse [m^2].
    max_pulses : int
        Most pulses in one plan.
    z : float
        Standard errors of the confidence interval.
    max_net : int, optional
        Most unpaired pulses, ``|n_plus - n_minus|`` (default: ``max_pulses``).
        The mode passes one period's slots: a plan moves the rest by at most a
        period of pulses and the next window checks where it went, so that a
        valve gain the model gets wrong is corrected in steps instead of
        overshot at once.

    Returns
    -------
    n_plus, n_minus : int
        Pulses of each sign; ``(0, 0)`` unless a plan costs less than
        doing nothing. Among equal costs the first in the order (total
        pulses, then ``n_plus``) ascending wins, as in a search over all
        combinations.

    Notes
    -----
    ``c`` is strictly convex in ``s``, so for ``t`` pulses, where ``s = j s- +
    i (s+ - s-)`` is affine in ``i``, the best ``i`` is one of the two integers
    around the continuous minimiser ``s*``: ``2 M`` costs, not ``M^2 / 2``.
    """
    if sigma == math.inf:
        return 0, 0
    # The continuous minimiser of (r + s)^2 + 2 z sigma |s|.
    lean = z * sigma
    s_star = -r - lean if -r - lean > 0 else (-r + lean if -r + lean < 0 else 0.0)
    step = shift_plus - shift_minus
    # The candidates in the order (total, n_plus): argmin's first minimum is the loop's.
    totals, t = _totals(int(max_pulses))
    net = int(max_pulses if max_net is None else max_net)
    # The n_plus that keep |n_plus - n_minus| <= net; the best is the continuous one clipped.
    low = np.maximum(np.ceil((totals - net) / 2), 0)
    high = np.minimum(np.floor((totals + net) / 2), totals)
    best = np.floor((s_star - totals * shift_minus) / step)
    i = np.empty(2 * len(totals))
    i[0::2], i[1::2] = np.clip(best, low, high), np.clip(best + 1, low, high)
    s = i * shift_plus + (t - i) * shift_minus
    cost = (r + s) ** 2 + 2.0 * z * sigma * np.abs(s) + price * t
    k = int(np.argmin(cost))
    if not cost[k] < r * r:
        return 0, 0
    return int(i[k]), int(t[k] - i[k])


@functools.lru_cache(maxsize=8)
def _totals(max_pulses):
    """``1 .. max_pulses`` and each twice (the candidates' totals), as floats."""
    totals = np.arange(1.0, max_pulses + 1.0)
    return totals, np.repeat(totals, 2)


def pulse_sequence(n_plus, n_minus):
    """The plan as commands in pulse units (+1 G+, -1 G-), in the order they go out.

    The unpaired pulses first, then the G+/G- pairs as ``+- -+ +- -+ ...``: a pair
    fired as ``+-`` excites the table's lightly damped mode like a doublet (the
    derivative of a pulse, times one slot), and a train of them adds up; the
    reversed pair cancels it, so the pairs move the rest by their small net step
    without ringing the table (docs/settling.md).
    """
    pairs = min(n_plus, n_minus)
    sign = 1 if n_plus > n_minus else -1
    out = [sign] * (max(n_plus, n_minus) - pairs)
    for k in range(pairs):
        out += [1, -1] if k % 2 == 0 else [-1, 1]
    return out


@dataclass(frozen=True)
class SettlingDesign:
    """What the settling mode needs, computed once at start-up.

    Attributes
    ----------
    gain : ndarray, shape (4 + d,)
        ``gain @ x~`` is the rest position [m].
    period : ndarray, shape (4 + d, 4 + d)
        Free response of ``x~`` over one measurement period ``T_y`` (the
        design's ``Am``: inputs zero).
    noise : ndarray, shape (4,)
        Standard deviation of each measurement (``sqrt(R_e)``) [m, m/s, Pa, Pa].
    shift_plus, shift_minus : float
        Rest shift of one G+ / G- pulse [m].
    price : float
        Price of one pulse [m^2].
    max_pulses : int
    wait : int
        Quiet decisions before the mode may act (``ceil(settle_wait / T_y)``, >= 2).
    slots : int
        Pulse slots per period: a pulse lasts ``T_y / slots``, the finest the
        controller's outputs can say (the FMU's ``U[1..N]``), so also 5 ms for
        the single-rate conventional law at 20 ms.
    equilibrium : ndarray, shape (4 + d,)
        The design model at rest with its rest position at 1 m, the delay line
        empty (``gain @ equilibrium = 1``): the state a rest shift adds.
    pulse_A, pulse_B : ndarray, shape (4, 4), (4,)
        The design plant over one pulse slot (ZOH, per kg/s).
    pulse_delay : int
        The delay line of the design model in slots, ``d slots / n``.
    filter_gain : ndarray, shape (4, 4)
        The controller's Kalman gain, or the identity without the filter (the
        estimate is then the measurement).
    """

    gain: np.ndarray
    period: np.ndarray
    noise: np.ndarray
    shift_plus: float
    shift_minus: float
    price: float
    max_pulses: int
    wait: int
    slots: int
    equilibrium: np.ndarray
    pulse_A: np.ndarray
    pulse_B: np.ndarray
    pulse_delay: int
    filter_gain: np.ndarray


def settling_design(coeffs, T_u, T_y, d, period, R_e, G_plus, G_minus, wait, price, max_pulses,
                    slots, kalman_gain=None):
    """The :class:`SettlingDesign` of a controller.

    Parameters
    ----------
    coeffs : PlantCoefficients
        The design model.
    T_u, T_y : float
        Input and measurement periods [s].
    d : int
        Delay states.
    period : array_like, shape (4 + d, 4 + d)
        The augmented model's transition over ``T_y`` (``Design.Am``).
    R_e : sequence of float, length 4
        Measurement noise variances [m^2, (m/s)^2, Pa^2, Pa^2], all > 0.
    G_plus, G_minus : float
        Valve flows [kg/s].
    wait : float
        ``settle_wait`` [s].
    price : float
        ``settle_price``: price of a pulse as a fraction of the square of the
        smaller pulse step.
    max_pulses : int
        ``settle_pulses``.
    slots : int
        Pulse slots per period, a multiple of ``T_y / T_u``.
    kalman_gain : array_like, shape (4, 4), optional
        The controller's Kalman gain (None: no filter).
    """
    g = rest_gain(coeffs, T_u, d)
    per_kg = float(steady_state_per_air_mass(coeffs)[0])          # [m/kg]
    pulse = T_y / slots                        # [s]
    plus, minus = per_kg * G_plus * pulse, per_kg * G_minus * pulse
    # Two samples at least: the standard error needs a residual.
    steps = max(2, int(np.ceil(wait / T_y - 1e-9)))
    noise = np.sqrt(np.asarray(R_e, dtype=float))
    equilibrium = np.zeros(4 + int(d))
    equilibrium[:4] = steady_state_per_air_mass(coeffs) / per_kg
    A_c, B_c, _ = continuous_matrices(coeffs)
    A_p, B_p = c2d_zoh(A_c, B_c, pulse)
    n = int(round(T_y / T_u))
    K = np.eye(4) if kalman_gain is None else np.array(kalman_gain, dtype=float)
    return SettlingDesign(gain=g, period=np.array(period, dtype=float), noise=noise,
                          shift_plus=plus, shift_minus=minus,
                          price=price * min(plus, -minus) ** 2, max_pulses=int(max_pulses),
                          wait=steps, slots=int(slots), equilibrium=equilibrium,
                          pulse_A=A_p, pulse_B=B_p[:, 0], pulse_delay=int(d) * (int(slots) // n),
                          filter_gain=K)


class RestEstimator:
    """The rest position from one window's measurements, by weighted least squares.

    In units of the measurement noise (``x = S x'``, ``S = diag(noise)``) the
    ``k``-th measurement of the window is ``y'_k = Phi'_k x'_0 + xi'_k + e_k``
    with unit white ``e_k``, where ``[Phi_k | xi_k]`` is the free response over
    ``k`` periods of ``[I; 0 | 0; u_delay]`` (the window start's unknown state
    and its known delay line). The estimator accumulates the normal equations
    ``Lambda = sum Phi'^T Phi'``, ``eta = sum Phi'^T (y' - xi')`` and the sum of
    squares ``ss = sum |y' - xi'|^2``.

    Attributes
    ----------
    response : ndarray, shape (4 + d, 5) or None
        ``[Phi_k | xi_k]`` at the last measurement; None before the window starts.
    rest_delay : float
        Rest shift of the commands in the delay line at the window's start [m].
    normal : ndarray, shape (5, 5)
        ``[[Lambda, eta], [eta', ss]]`` (:attr:`info`, :attr:`vector`, :attr:`squares`).
    count : int
        Measurements accumulated.
    """

    def __init__(self, design):
        self.design = design
        self._h = design.gain[:4] * design.noise            # the rest row, in noise units
        # [Phi_k | xi_k] to [Phi'_k | y'_k - xi'_k]: columns j < 4 times noise[j] / noise[i],
        # the last one over noise[i].
        s = design.noise
        self._units = np.column_stack([s[None, :] / s[:, None], 1.0 / s])
        self.clear()

    def clear(self):
        """Forget the window."""
        self.response = None
        self.rest_delay = 0.0
        # [[Lambda, eta], [eta', ss]]: the normal equations and the sum of squares together.
        self.normal = np.zeros((5, 5))
        self.count = 0

    @property
    def info(self):
        """``Lambda`` (4 x 4)."""
        return self.normal[:4, :4]

    @property
    def vector(self):
        """``eta`` (4,)."""
        return self.normal[:4, 4]

    @property
    def squares(self):
        """``ss``."""
        return float(self.normal[4, 4])

    def add(self, y, delay):
        """Advance one period and take the measurement ``y``.

        Parameters
        ----------
        y : array_like, shape (4,), or None
            ``[z, dz, p_a, p_b]``; None when it was unusable (the window then
            only advances).
        delay : sequence of float, length d
            Commands in the delay line now [kg/s]; used at the window's start.
        """
        D = self.design
        if self.response is None:
            d = len(delay)
            self.response = np.zeros((4 + d, 5))
            self.response[:4, :4] = np.eye(4)
            self.response[4:, 4] = delay
            self.rest_delay = float(D.gain[4:] @ np.asarray(delay, dtype=float))
        else:
            self.response = D.period @ self.response
        if y is None:
            return
        row = self.response[:4].copy()
        row[:, 4] = y - row[:, 4]
        row *= self._units
        self.normal += row.T @ row
        self.count += 1

    def estimate(self):
        """The rest position and its standard error.

        Returns
        -------
        rest : float
            [m]; NaN before the first measurement.
        sigma : float
            [m]; inf below two measurements (no residual yet).
        """
        if self.count == 0:
            return float("nan"), float("inf")
        h = self._h
        rhs = np.empty((4, 2))
        rhs[:, 0], rhs[:, 1] = self.normal[:4, 4], h
        # Lambda is positive definite from the first measurement on (Phi'_0 = I): Cholesky
        # (LAPACK's dposv, as the C twin), one solve for both right-hand sides.
        _, solution, info = dposv(self.normal[:4, :4], rhs)
        if info != 0:
            raise ValueError("the settling window's normal equations are not positive definite")
        x0, w = solution.T
        rest = float(h @ x0) + self.rest_delay
        if self.count < 2:
            return rest, float("inf")
        # The residual's variance per measurement, 4 count - 4 degrees of freedom.
        scale = max(float(self.normal[4, 4]) - float(self.normal[:4, 4] @ x0), 0.0) / (
            4 * self.count - 4)
        return rest, float(np.sqrt(scale * float(h @ w)))


class Shield:
    """What the law sees of the mode's pulses when the valve's gain is off the model's.

    The law regulates ``x~ - feedforward``: the feedforward is the design
    model's response to the mode's pulses at the law's period. The law's
    estimate, though, follows the real plant: with the valve's gain ``(1 + e)``
    times the design's, and with pulses shorter than the law's input period
    (the conventional law's 20 ms model sees a 5 ms pulse as its mean flow),
    the estimate minus the feedforward keeps a part of the pulses' response,
    ``offset + e per_gain``, which the law would answer as a disturbance. By
    linearity that part is the controller's filter driven by the difference
    between the plant's response to the pulses and the feedforward:

    - ``truth``: the design plant at pulse resolution (:attr:`SettlingDesign.
      pulse_A`, ``pulse_B``, the delay line ``line`` of ``pulse_delay`` slots)
      driven by the mode's pulses since the law last acted, the state at this
      measurement;
    - at each measurement, as the filter corrects its estimate (``K`` its gain;
      the identity without the filter, whose estimate is the measurement)::

          offset   <- (I - K) A^n offset   + K (truth - feedforward[:4])
          per_gain <- (I - K) A^n per_gain + K truth

      and without a usable measurement only the prediction ``A^n``.

    Its scope is the feedforward's: from the mode's first pulse after the law
    acted until the law acts again.

    Attributes
    ----------
    active : bool
        The mode has fired since the law last acted.
    truth : ndarray, shape (4,)
    line : ndarray, shape (pulse_delay,)
        Pulse flows still in the delay line [kg/s], oldest first.
    offset, per_gain : ndarray, shape (4,)
    """

    def __init__(self, design):
        self.design = design
        self.reset()

    def reset(self):
        """The law acted: the pulses before are part of the state it regulates."""
        self.active = False
        self.truth = np.zeros(4)
        self.line = np.zeros(self.design.pulse_delay)
        self.offset = np.zeros(4)
        self.per_gain = np.zeros(4)

    def measure(self, ok, feedforward):
        """Follow the controller's estimate at a measurement (before the law decides).

        Parameters
        ----------
        ok : bool
            The measurement was usable (the filter corrects).
        feedforward : ndarray, shape (4 + d,)
            The controller's feedforward now.
        """
        if not self.active:
            return
        D = self.design
        A = D.period[:4, :4]                   # A^n: the filter's prediction over T_y
        self.offset = A @ self.offset
        self.per_gain = A @ self.per_gain
        if ok:
            K = D.filter_gain
            self.offset = self.offset + K @ (self.truth - feedforward[:4] - self.offset)
            self.per_gain = self.per_gain + K @ (self.truth - self.per_gain)

    def advance(self, pulses):
        """The design plant over the period that starts, with the mode's pulses.

        Parameters
        ----------
        pulses : sequence of float or None
            The ``slots`` pulse flows [kg/s]; None for none (the valves closed).
        """
        D = self.design
        if pulses is not None:
            self.active = True
        if not self.active:
            return
        for k in range(D.slots):
            u = 0.0 if pulses is None else float(pulses[k])
            if D.pulse_delay:
                acting = self.line[0]
                self.line[:-1] = self.line[1:]
                self.line[-1] = u
            else:
                acting = u
            self.truth = D.pulse_A @ self.truth + D.pulse_B * acting

    def deviation(self, error):
        """The pulses' response in the law's estimate at a relative gain error ``error``."""
        return self.offset + error * self.per_gain

    def explains(self, quiet, x_law, tolerance=GAIN_TOLERANCE):
        """Whether a gain error within the tolerance explains the law's decision.

        Parameters
        ----------
        quiet : callable
            ``quiet(x)``: whether the law commands nothing at the state ``x``.
        x_law : ndarray, shape (4 + d,)
            The state the law decided on.
        tolerance : float
            The gain errors tried are ``-tolerance, 0, +tolerance``.

        Returns
        -------
        bool
            The law is quiet on ``x_law`` minus the deviation at one of them.
        """
        if not self.active:
            return False
        for error in (-tolerance, 0.0, tolerance):
            x = np.array(x_law, dtype=float)
            x[:4] -= self.deviation(error)
            if quiet(x):
                return True
        return False

    def state(self):
        """The shield's state as plain lists (for a saved FMU state)."""
        return {"active": self.active, "truth": self.truth.tolist(), "line": self.line.tolist(),
                "offset": self.offset.tolist(), "per_gain": self.per_gain.tolist()}

    def load_state(self, state):
        """Take a :meth:`state` back (checked by the caller)."""
        self.active = bool(state["active"])
        for key in ("truth", "line", "offset", "per_gain"):
            setattr(self, key, np.array(state[key], dtype=float))


class Settler:
    """The settling mode's state between decisions.

    Attributes
    ----------
    quiet : int
        Decisions since the last nonzero command (law or mode).
    window : RestEstimator
        The rest estimate over those decisions.
    pending : list of int
        Pulses of the plan still to go out, in pulse units (+1 G+, -1 G-).
    acting : bool
        Whether the last decision's commands were the mode's.
    check : tuple of float or None
        ``(rest, sigma, shift)`` of the last plan until its outcome is checked:
        the rest estimate it was made from, its standard error, its rest shift
        on the design model [m].
    down : bool
        The mode has stood down (an outcome beyond the gain tolerance): no plan
        until the law next acts.
    """

    def __init__(self, design):
        self.design = design
        self.window = RestEstimator(design)
        self.acting = False
        self.check, self.down = None, False
        self._restart()

    @property
    def rest(self):
        """The window's rest estimate [m] (NaN before its first measurement)."""
        return self._estimate[0]

    def decide(self, U_law, y, delay, G_plus, G_minus):
        """The mode's pulses for the next period, or None for the law's decision.

        Parameters
        ----------
        U_law : sequence of float
            The law's decision [kg/s].
        y : array_like, shape (4,), or None
            This measurement ``[z, dz, p_a, p_b]``; None when it was unusable
            (no pulse then: the valves stay closed).
        delay : sequence of float
            The ``d`` commands in the delay line [kg/s], oldest first.
        G_plus, G_minus : float
            Valve flows [kg/s].

        Returns
        -------
        list of float or None
            ``slots`` commands [kg/s], one per pulse slot of the period.
        """
        D = self.design
        n = D.slots
        self.acting = False
        if any(u != 0.0 for u in U_law):       # the law has priority
            self._restart()
            self.check, self.down = None, False    # a new disturbance
            return None
        self.quiet += 1
        self.window.add(y, delay)
        if y is None:
            return None
        self._estimate = self.window.estimate()
        if not self.pending and self.quiet >= D.wait and not self.down:
            rest, sigma = self._estimate
            if self.check is not None and math.isfinite(sigma):
                before, sigma_before, shift = self.check
                self.check = None
                self.down = outcome_surprises(before, sigma_before, shift, rest, sigma)
            if not self.down:
                i, j = plan_pulses(rest, sigma, D.shift_plus, D.shift_minus, D.price,
                                   D.max_pulses, max_net=D.slots)
                self.pending = pulse_sequence(i, j)
                if self.pending:
                    self.check = (rest, sigma, i * D.shift_plus + j * D.shift_minus)
        if not self.pending:
            return None
        out, pending = self.pending[:n], self.pending[n:]
        U = [G_plus if p > 0 else G_minus for p in out] + [0.0] * (n - len(out))
        self._restart()                        # a new window from this command on
        self.pending = pending
        self.acting = True
        return U

    def state(self):
        """The mode's state as plain lists and numbers (for a saved FMU state)."""
        w = self.window
        return {"quiet": self.quiet, "pending": list(self.pending), "acting": self.acting,
                "check": None if self.check is None else list(self.check), "down": self.down,
                "window": {"count": w.count, "rest_delay": w.rest_delay, "squares": w.squares,
                           "vector": w.vector.tolist(), "info": w.info.ravel().tolist(),
                           "response": None if w.response is None
                           else w.response.ravel().tolist()}}

    def load_state(self, state):
        """Take a :meth:`state` back (checked by the caller)."""
        w, t = self.window, state["window"]
        self.quiet, self.acting = int(state["quiet"]), bool(state["acting"])
        self.pending = [int(p) for p in state["pending"]]
        self.check = None if state["check"] is None else tuple(float(v) for v in state["check"])
        self.down = bool(state["down"])
        w.count, w.rest_delay = int(t["count"]), float(t["rest_delay"])
        w.normal = np.zeros((5, 5))
        w.normal[:4, :4] = np.reshape(np.array(t["info"], dtype=float), (4, 4))
        w.normal[:4, 4] = w.normal[4, :4] = t["vector"]
        w.normal[4, 4] = float(t["squares"])
        w.response = (None if t["response"] is None
                      else np.reshape(np.array(t["response"], dtype=float), (-1, 5)))
        self._estimate = w.estimate()

    def _restart(self):
        self.quiet, self.pending = 0, []
        self.window.clear()
        self._estimate = (float("nan"), float("inf"))
