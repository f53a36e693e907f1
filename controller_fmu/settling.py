"""The settling mode (beyond the paper): bring the table's rest position onto the valve's lattice.

Both of the paper's laws stop acting while the table still rests off zero: a
persistent offset below one pulse costs the MPC's terminal term ``x~' P x~``
almost nothing (it assumes a continuous input would remove it later), and the
conventional law's quantizer has a dead band of its own. The valve can do much
better, because the table's air content is an integrator: with the valves
closed the table comes to rest at a position fixed by the air it holds, and
each pulse of ``T_u`` moves that rest position by a known step.

The mode is a supervisor on top of any law (conventional, gradient or exact
MPC, with or without the Kalman filter), active only while the law is quiet:

1. The rest position ``r = rest_gain @ x~`` (:func:`rest_gain`) is predicted
   from each estimate and the commands still in the delay line: exact for the
   design model, whose other modes all decay.
2. After the law has commanded nothing for ``settle_wait``, the predictions
   since the last command are averaged; the variance of that mean follows
   from the controller's own noise model (:func:`mean_variance`: the Kalman
   filter's error covariance and its correlation over the window, or the
   measurement noise ``R_e`` without a filter).
3. The planner (:func:`plan_pulses`) chooses the pulse combination, ``i`` G+
   and ``j`` G- pulses of ``T_u`` with ``i + j <= settle_pulses``, that
   minimises the worst case over the confidence interval ``r in [r_mean -
   z sigma, r_mean + z sigma]`` of the rest offset's square, plus a price per
   pulse::

       c(s) = (r_mean + s)^2 + 2 z sigma |s| + price (i + j),   s = i s+ + j s-

   ``c(0) = r_mean^2``: doing nothing wins unless the plan pays for itself even
   if the estimate is ``z`` standard errors off. The price is
   ``settle_price * min(s+, |s-|)^2``: for a single pulse the mode acts once
   ``|r| > (1 + settle_price) / 2`` of a pulse step (with no uncertainty).
4. The plan's pulses go out (up to ``n`` per period, G+ and G- alternating),
   the law keeping priority: a nonzero decision of the law cancels the plan.

Each action lowers ``r^2`` by more than the price, so with an exact estimate
the mode acts finitely often and the valves then stay closed: no limit cycle.
The derivation and the measured alternatives are in ``docs/settling.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from table_model.model import conserved_air_weights, steady_state_per_air_mass

__all__ = ["Z_CONFIDENCE", "SettlingDesign", "Settler", "rest_gain", "settling_design",
           "plan_pulses", "pulse_sequence", "plan_cost"]

#: Standard errors by which the plan must pay for itself (two-sided ~95 %).
Z_CONFIDENCE = 2.0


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


def plan_pulses(r, sigma, shift_plus, shift_minus, price, max_pulses, z=Z_CONFIDENCE):
    """The pulse combination that brings the rest position closest to zero, at a price.

    Parameters
    ----------
    r : float
        Predicted rest position [m].
    sigma : float
        Its standard error [m].
    shift_plus, shift_minus : float
        Rest shift of one G+ and one G- pulse of ``T_u`` [m] (``> 0``, ``< 0``).
    price : float
        Price of one pulse [m^2].
    max_pulses : int
        Most pulses in one plan.
    z : float
        Standard errors of the confidence interval.

    Returns
    -------
    n_plus, n_minus : int
        Pulses of each sign; ``(0, 0)`` unless a plan costs less than
        doing nothing. Among equal costs the first in the order (total
        pulses, then ``n_plus``) ascending wins.
    """
    best, best_i, best_j = r * r, 0, 0
    for total in range(1, int(max_pulses) + 1):
        for i in range(total + 1):
            j = total - i
            c = plan_cost(r, sigma, i * shift_plus + j * shift_minus, total, price, z)
            if c < best:
                best, best_i, best_j = c, i, j
    return best_i, best_j


def pulse_sequence(n_plus, n_minus):
    """The plan as commands in pulse units: ``+1`` and ``-1`` alternating, the rest after."""
    out = []
    while n_plus or n_minus:
        if n_plus:
            out.append(1)
            n_plus -= 1
        if n_minus:
            out.append(-1)
            n_minus -= 1
    return out


@dataclass(frozen=True)
class SettlingDesign:
    """What the settling mode needs, computed once at start-up.

    Attributes
    ----------
    gain : ndarray, shape (4 + d,)
        ``gain @ [y, u[k-d], ..., u[k-1]]`` is the predicted rest position [m].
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
    """

    gain: np.ndarray
    shift_plus: float
    shift_minus: float
    price: float
    max_pulses: int
    wait: int
    slots: int


def settling_design(coeffs, T_u, T_y, d, G_plus, G_minus, wait, price, max_pulses, slots):
    """The :class:`SettlingDesign` of a controller.

    Parameters
    ----------
    coeffs : PlantCoefficients
        The design model.
    T_u, T_y : float
        Input and measurement periods [s].
    d : int
        Delay states.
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
    """
    g = rest_gain(coeffs, T_u, d)
    per_kg = float(steady_state_per_air_mass(coeffs)[0])          # [m/kg]
    pulse = T_y / slots                        # [s]
    plus, minus = per_kg * G_plus * pulse, per_kg * G_minus * pulse
    # Two samples at least: the standard error needs a sample variance.
    steps = max(2, int(np.ceil(wait / T_y - 1e-9)))
    return SettlingDesign(gain=g, shift_plus=plus, shift_minus=minus,
                          price=price * min(plus, -minus) ** 2, max_pulses=int(max_pulses),
                          wait=steps, slots=int(slots))


class Settler:
    """The settling mode's state between decisions.

    Attributes
    ----------
    quiet : int
        Decisions since the last nonzero command (law or mode).
    count : int
        Rest predictions averaged since then.
    mean : float
        Their mean [m] (Welford's running mean).
    m2 : float
        Sum of their squared deviations from the mean [m^2].
    pending : list of int
        Pulses of the plan still to go out, in pulse units (+1 G+, -1 G-).
    acting : bool
        Whether the last decision's commands were the mode's.
    """

    def __init__(self, design):
        self.design = design
        self.acting = False
        self._restart()

    @property
    def rest(self):
        """The averaged predicted rest position [m] (NaN before the first prediction)."""
        return self.mean if self.count else float("nan")

    def sigma(self):
        """Standard error of :attr:`rest` [m]: the sample deviation over the square root of
        the count (inf below two samples)."""
        if self.count < 2:
            return float("inf")
        return float(np.sqrt(self.m2 / (self.count - 1) / self.count))

    def decide(self, U_law, rest, G_plus, G_minus):
        """The mode's pulses for the next period, or None for the law's decision.

        Parameters
        ----------
        U_law : sequence of float
            The law's decision [kg/s].
        rest : float or None
            This measurement's rest prediction [m]; None when the measurement
            was unusable (no prediction, no pulse: the valves stay closed).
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
            return None
        self.quiet += 1
        if rest is None:
            return None
        self.count += 1
        delta = rest - self.mean
        self.mean += delta / self.count
        self.m2 += delta * (rest - self.mean)
        if not self.pending and self.quiet >= D.wait:
            i, j = plan_pulses(self.mean, self.sigma(), D.shift_plus, D.shift_minus, D.price,
                               D.max_pulses)
            self.pending = pulse_sequence(i, j)
        if not self.pending:
            return None
        out, pending = self.pending[:n], self.pending[n:]
        U = [G_plus if p > 0 else G_minus for p in out] + [0.0] * (n - len(out))
        self._restart()                        # a new window from this command on
        self.pending = pending
        self.acting = True
        return U

    def _restart(self):
        self.quiet, self.count, self.mean, self.m2, self.pending = 0, 0, 0.0, 0.0, []
