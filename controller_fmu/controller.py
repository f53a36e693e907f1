"""The multirate controller: settings, design at start-up, one decision per measurement.

:class:`ControllerSettings` holds every parameter (with its check);
:class:`MultirateController` designs once from them and then maps each
measurement to the decision ``U[1..n]`` for the next measurement period,
keeping the history of its own commands (the delay states of Eq. 4) and the
Kalman estimate.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from fmu_support.rules import check_rules
from table_model.discretization import delay_steps
from table_model.model import DEFAULT_COEFFICIENTS, PlantCoefficients

from .design import design
from .estimator import KalmanFilter, kalman_gain
from .interpretations import GAIN_EQ24, INIT_MEASUREMENT, INTERPRETATIONS
from .laws import Decision, MpcProblem, conventional_decision, mpc_decision
from .settling import Settler, Shield, settling_design
from .variables import (COEFFICIENT_NAMES, CONVENTIONAL, DEFAULT_PARAMETERS, EXACT, GRADIENT,
                        METHODS, N_Q, check_parameters, settings_rules)

#: The settling mode's parameters (beyond the paper).
SETTLE_NAMES = ("settle", "settle_wait", "settle_price", "settle_pulses", "settle_pulse")

__all__ = ["ControllerSettings", "MultirateController", "METHODS", "CONVENTIONAL", "GRADIENT",
           "EXACT", "on_output_grid"]

_D = DEFAULT_PARAMETERS


def on_output_grid(U, n_outputs):
    """The decision sampled on ``n_outputs`` equal parts of the period.

    ``U`` has ``n = T_y / T_u`` entries and ``n`` divides ``n_outputs``; each
    command is repeated over the parts it covers (the FMU's ``U[1..n_outputs]``).

    Returns
    -------
    list of float
    """
    U = list(U)
    if n_outputs % len(U):
        raise ValueError(f"{len(U)} commands cannot be spread over {n_outputs} outputs")
    repeat = n_outputs // len(U)
    return [float(U[j // repeat]) for j in range(n_outputs)]


@dataclass(frozen=True)
class ControllerSettings:
    """Every parameter of the controller.

    Attributes
    ----------
    method : int
        1 conventional (single rate, ``T_y = T_u``), 2 gradient MPC of the
        paper, 3 exact MPC.
    T_y : float
        Measurement period [s]; the controller is stepped at this period.
    T_u : float
        Input period [s]; ``T_y`` must be a positive integer multiple of it.
    L : float
        Transport delay of the design model [s], a multiple of ``T_u``.
    extra_delay : float
        Delay the co-simulation master adds between the controller's output
        and the plant's input [s], a multiple of ``T_u`` (0 for a
        controller-first master; ``T_y`` for a Jacobi master).
    q : tuple of float
        Diagonal of Q: 4 physical states, then one weight per delay state
        (at least ``4 + (L + extra_delay) / T_u`` entries; more are ignored).
    R : float
        Input weight, > 0.
    G_plus, G_minus : float
        Valve flows [kg/s], ``G_plus > 0 > G_minus``.
    dV_threshold : float
        Branch threshold on Delta V (0 in the paper's Eq. 15, -1.5e5 in Sec. 6.3).
    kalman : bool
        Estimate the state with the Kalman filter; otherwise the measurement
        is used as the state.
    continuous_actuator : bool
        ``phi(sigma) = sigma``: no quantization (the paper's comparison curves).
    coeffs : PlantCoefficients
        The design model.
    R_e : tuple of float
        Measurement noise variances (Eq. 25) [m^2, (m/s)^2, Pa^2, Pa^2].
    R_v : tuple of float
        Process noise variances per ``T_u`` step (Eq. 26).
    n_max : int or None
        Largest ``T_y / T_u`` the caller can output (the FMU's built n).
    step4_range : int
        Elements of U that Step 4 may shift: 1 all of them (default), 2 only
        ``u[k'+1] .. u[k'+n-1]`` (the paper's ``j = 1..n-1`` literally).
    kalman_gain : int
        1 the gain of the measurement-period (lifted) Riccati equation
        (default), 2 Eq. 24 solved with the ``T_u`` model as the paper writes it.
    kalman_init : int
        1 the filter starts from the prior ``x = 0`` (default), 2 from the first
        finite measurement. See :mod:`controller_fmu.interpretations`.
    settle : bool
        The settling mode (beyond the paper, :mod:`controller_fmu.settling`).
    settle_wait : float
        Quiet time of the law before the mode may act [s], > 0.
    settle_price : float
        Price of one pulse, a fraction in (0, 1) of the smaller pulse step squared.
    settle_pulses : int
        Most pulses in one plan, 1 ... 64.
    settle_pulse : float
        Duration of one pulse [s]: the shortest the valve and the master apply
        (the plant's input step). ``T_y / settle_pulse`` must be a multiple of
        ``T_y / T_u`` (and divide ``n_max``).
    """

    # The defaults are the FMU parameters' (controller_fmu.variables, the one table).
    method: int = _D["method"]
    T_y: float = _D["T_y"]
    T_u: float = _D["T_u"]
    L: float = _D["L"]
    extra_delay: float = _D["extra_delay"]
    q: tuple = field(default=tuple(_D[f"q[{j}]"] for j in range(1, N_Q + 1)))
    R: float = _D["R"]
    G_plus: float = _D["G_plus"]
    G_minus: float = _D["G_minus"]
    dV_threshold: float = _D["dV_threshold"]
    kalman: bool = _D["kalman"]
    continuous_actuator: bool = _D["continuous_actuator"]
    coeffs: PlantCoefficients = DEFAULT_COEFFICIENTS
    R_e: tuple = tuple(_D[f"R_e[{j}]"] for j in range(1, 5))
    R_v: tuple = tuple(_D[f"R_v[{j}]"] for j in range(1, 5))
    n_max: int | None = None
    step4_range: int = _D["step4_range"]
    kalman_gain: int = _D["kalman_gain"]
    kalman_init: int = _D["kalman_init"]
    settle: bool = _D["settle"]
    settle_wait: float = _D["settle_wait"]
    settle_price: float = _D["settle_price"]
    settle_pulses: int = _D["settle_pulses"]
    settle_pulse: float = _D["settle_pulse"]

    def with_values(self, **changes):
        """A copy with some fields changed."""
        return replace(self, **changes)

    @property
    def n(self):
        """Input periods per measurement period, ``T_y / T_u``."""
        return delay_steps(self.T_y, self.T_u) if self.T_u > 0 else 0

    def parameters(self):
        """The settings as the FMU's parameters, ``{name: value}`` (``q[1]``, ``k_m``, ...).

        ``q`` gives as many entries as it has (at most the FMU's N_Q are checked
        by name); ``n_max`` is not a parameter (it is the FMU's built n).
        """
        values = {name: getattr(self, name) for name in
                  ("method", "T_y", "T_u", "L", "extra_delay", "R", "G_plus", "G_minus",
                   "dV_threshold", "kalman", "continuous_actuator", *INTERPRETATIONS,
                   *SETTLE_NAMES)}
        values.update({f"q[{j}]": v for j, v in enumerate(self.q[:N_Q], start=1)})
        values.update({name: getattr(self.coeffs, name) for name in COEFFICIENT_NAMES})
        values.update({f"R_e[{j}]": v for j, v in enumerate(self.R_e, start=1)})
        values.update({f"R_v[{j}]": v for j, v in enumerate(self.R_v, start=1)})
        return values

    def pulse_slots(self):
        """Pulse slots per period of the settling mode, ``T_y / settle_pulse``.

        Raises
        ------
        ValueError
            Naming ``settle_pulse`` when it does not cut the period into a
            multiple of ``T_y / T_u`` slots (a whole number per input period),
            or into more slots than the outputs ``U[1..n_max]`` can say (the
            rules of ``settle_pulse`` in
            :func:`~controller_fmu.variables.settings_rules`).
        """
        check_rules([rule for rule in settings_rules(self.n_max) if "settle_pulse" in rule.names()],
                    {**self.parameters(), "settle": True})
        return self._slots()

    def _slots(self):
        return round(self.T_y / self.settle_pulse)

    def validate(self):
        """Raise ValueError naming the first parameter that is wrong.

        Each value is judged by its FMU parameter's entry in
        :data:`controller_fmu.variables.VARIABLES` (the checks the FMUs apply when
        it is set, with the same words); then the settings that depend on each
        other, by the joint rules of
        :func:`controller_fmu.variables.settings_rules` (the FMUs' rules, the
        same texts).
        """
        if len(self.R_e) != 4 or len(self.R_v) != 4:
            raise ValueError(f"R_e and R_v need 4 entries, got {len(self.R_e)} and {len(self.R_v)}")
        values = check_parameters(self.parameters())
        check_rules(settings_rules(self.n_max), {**DEFAULT_PARAMETERS, **values})


class MultirateController:
    """One decision ``U[1..n]`` per measurement, per the chosen method.

    Parameters
    ----------
    settings : ControllerSettings
        Checked (:meth:`ControllerSettings.validate`), then the design (gains,
        P, lifted model, Kalman gain) is computed here, once.
    validated : bool
        The settings were judged already, each value and the joint rules (the
        FMU, which judges each value when it is set and its rules at setup):
        they are not judged again.

    Raises
    ------
    ValueError
        Naming the parameter, if the settings or the design are invalid.
    """

    def __init__(self, settings=ControllerSettings(), validated=False):
        if not validated:
            settings.validate()
        self.settings = s = settings
        self.n = s.n
        self.design = design(s.coeffs, T_u=s.T_u, n=self.n, L=s.L, extra_delay=s.extra_delay,
                             q=s.q, R=s.R, check=False)
        D = self.design
        self.problem = MpcProblem(D.X, D.Y, D.W, s.G_plus, s.G_minus)
        if s.method == EXACT:
            self.problem.candidates  # noqa: B018 - build the 3^n table now, not in the loop
        self.kalman_gain = None
        self.filter = None
        if s.kalman:
            # Eq. 24 as written corrects as if every T_u step were measured (n = 1).
            steps = 1 if s.kalman_gain == GAIN_EQ24 else self.n
            self.kalman_gain, _, _ = kalman_gain(D.A, np.diag(s.R_v), np.diag(s.R_e), steps)
            self.filter = KalmanFilter(D.A, D.B, self.kalman_gain,
                                       None if s.kalman_init == INIT_MEASUREMENT else np.zeros(4))
        # Pulse slots of the outputs: the settling mode's pulse is T_y / slots.
        self.slots = s._slots() if s.settle else (s.n_max or self.n)
        self.settling_design = settling_design(
            s.coeffs, s.T_u, s.T_y, D.d, D.Am, s.R_e, s.G_plus, s.G_minus, s.settle_wait,
            s.settle_price, s.settle_pulses, self.slots, self.kalman_gain)
        self.settler = Settler(self.settling_design) if s.settle else None
        self.shield = Shield(self.settling_design) if s.settle else None
        self.rest = 0.0
        self.output = [0.0] * self.slots
        # The model's response of x~ to the settling mode's pulses (zero without the mode).
        self.feedforward = np.zeros(4 + D.d)
        # The rest shift of the mode's plans that are out [m]: the law regulates the rest
        # they reached (zero without the mode).
        self.banked = 0.0
        # Commands on the T_u grid, newest last: the d delay states plus the n
        # inputs that acted in the last period (for the filter's prediction).
        self.commands = deque([0.0] * (D.d + self.n), maxlen=D.d + self.n)
        self.estimate = np.zeros(4)
        self.last = Decision(U=np.zeros(self.n), U_opt=np.zeros(self.n), J=0.0, V=0.0, dV=0.0,
                             branch=False)
        self.measurement_ok = True

    def augmented_state(self, x):
        """``x~ = [x, u[k-d], ..., u[k-1]]`` from a state estimate and the command history."""
        d = self.design.d
        return np.concatenate([x, list(self.commands)[-d:]])

    def decide(self, y):
        """Decision for the period that starts now, from the measurement ``y``.

        Parameters
        ----------
        y : array_like, shape (4,)
            Measured ``[z, dz, p_a, p_b]`` [m, m/s, Pa, Pa]. A non-finite
            entry makes the controller command zeros for this period (valves
            closed); the estimator then predicts without correcting.

        Returns
        -------
        Decision
        """
        y = np.asarray(y, dtype=float)
        self.measurement_ok = all(map(math.isfinite, y.tolist()))
        if self.filter is not None:
            # The history runs from u[k'-d-n] to u[k'-1]; over the last period the
            # plant felt u[k-d] for k = k'-n .. k'-1, the oldest n commands.
            acting = list(self.commands)[:self.n]
            estimate = self.filter.update(acting, y if self.measurement_ok else None)
            if self.filter.has_prior:           # else: nothing measured yet, keep x = 0
                self.estimate = estimate
        elif self.measurement_ok:
            self.estimate = y.copy()
        x_tilde = self.augmented_state(self.estimate)
        # The law regulates what the settling mode's pulses did not cause: by linearity,
        # the state minus the model's response to them (zero without the mode), plus the
        # rest shift of the plans that are out: their transient is the mode's, the rest
        # they reached is the table's (docs/settling.md).
        if self.shield is not None:
            self.shield.measure(self.measurement_ok, self.feedforward)
        x_law = x_tilde - self.feedforward
        if self.banked:
            x_law = x_law + self.banked * self.settling_design.equilibrium
        if not self.measurement_ok:
            decision = Decision(U=np.zeros(self.n), U_opt=np.zeros(self.n), J=0.0,
                                V=float(x_law @ self.design.P @ x_law), dV=0.0, branch=False)
        else:
            decision = self._law(x_law)
            # A decision that a valve gain error within the tolerance explains answers the
            # mode's pulses, not a disturbance: it is held (settling.Shield).
            if (decision.U.any() and self.shield is not None
                    and self.shield.explains(lambda x: not self._law(x).U.any(), x_law)):
                decision = decision._replace(U=np.zeros(self.n))
        # Without the mode, z_rest is the rest predicted from this measurement (else the
        # estimate); the mode estimates it over the window since the last command.
        g = self.settling_design.gain
        pulses, rest = None, math.nan
        if self.settler is not None:
            s = self.settings
            delay = list(self.commands)[-self.design.d:]
            pulses = self.settler.decide(decision.U.tolist(), y if self.measurement_ok else None,
                                         delay, s.G_plus, s.G_minus)
            if self.settler.down and self.shield.active:
                # The mode stood down: its model of its own pulses is off beyond the
                # tolerance, so the law regulates the whole state again, unheld.
                self.feedforward = np.zeros_like(self.feedforward)
                self.banked = 0.0
                self.shield.reset()
            if pulses is not None:
                # The history holds one command per T_u: the pulses' mean flow over it
                # (the same air; for n = slots, the pulses themselves).
                r = self.slots // self.n
                decision = decision._replace(U=np.array(
                    [sum(pulses[k * r:(k + 1) * r]) / r for k in range(self.n)]))
                self.feedforward = self.design.Am @ self.feedforward + self.design.Bm @ decision.U
                self.shield.advance(pulses)
                if not self.settler.pending:       # the plan is out: its rest is the law's
                    self.banked = float(g @ self.feedforward)
            elif decision.U.any():
                # The law acting (a disturbance): from now on it regulates the whole state.
                self.feedforward = np.zeros_like(self.feedforward)
                self.banked = 0.0
                self.shield.reset()
            elif self.feedforward.any():
                self.feedforward = self.design.Am @ self.feedforward
                self.shield.advance(None)
            rest = self.settler.rest
        if math.isnan(rest):
            rest = (float(g @ self.augmented_state(y)) if self.measurement_ok
                    else float(g @ x_tilde))
        self.rest = rest
        self.output = pulses if pulses is not None else on_output_grid(decision.U, self.slots)
        self.commands.extend(decision.U)
        self.last = decision
        return decision

    def _law(self, x_tilde):
        s, D = self.settings, self.design
        if s.method == CONVENTIONAL:
            return conventional_decision(x_tilde, D.F, D.P, D.At, D.Bt, s.G_plus, s.G_minus,
                                         s.dV_threshold, s.continuous_actuator)
        search = "continuous" if s.continuous_actuator else ("exact" if s.method == EXACT
                                                             else "gradient")
        return mpc_decision(self.problem, x_tilde, D.P, search, s.dV_threshold, s.step4_range)
