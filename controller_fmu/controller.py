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

from plant_fmu.discretization import delay_steps
from plant_fmu.model import (DEFAULT_COEFFICIENTS, SENSOR_NOISE_VARIANCE, TRANSPORT_DELAY,
                             VALVE_FLOW_MINUS, VALVE_FLOW_PLUS, PlantCoefficients)

from .design import design, paper_weights
from .estimator import R_V_PAPER, KalmanFilter, kalman_gain
from .interpretations import (GAIN_EQ24, GAIN_LIFTED, INIT_MEASUREMENT, INIT_ZERO,
                              INTERPRETATIONS, STEP4_ALL, interpretation_error)
from .laws import Decision, MpcProblem, conventional_decision, mpc_decision

__all__ = ["ControllerSettings", "MultirateController", "METHODS", "CONVENTIONAL", "GRADIENT",
           "EXACT", "on_output_grid"]

CONVENTIONAL, GRADIENT, EXACT = 1, 2, 3
METHODS = {CONVENTIONAL: "conventional switching law (Eq. 19-20)",
           GRADIENT: "multirate MPC, the paper's gradient search (Steps 1-5)",
           EXACT: "multirate MPC, exact search over all 3^n sequences"}


def on_output_grid(U, n_outputs):
    """The decision sampled on ``n_outputs`` equal parts of the period.

    ``U`` has ``n = T_y / T_u`` entries and ``n`` divides ``n_outputs``; each
    command is repeated over the parts it covers (the FMU's ``U[1..n_outputs]``).

    Returns
    -------
    list of float
    """
    U = list(U)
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
    """

    method: int = GRADIENT
    T_y: float = 0.020
    T_u: float = 0.005
    L: float = TRANSPORT_DELAY
    extra_delay: float = 0.0
    q: tuple = field(default=paper_weights(21, 16))
    R: float = 1.0
    G_plus: float = VALVE_FLOW_PLUS
    G_minus: float = VALVE_FLOW_MINUS
    dV_threshold: float = 0.0
    kalman: bool = False
    continuous_actuator: bool = False
    coeffs: PlantCoefficients = DEFAULT_COEFFICIENTS
    R_e: tuple = SENSOR_NOISE_VARIANCE
    R_v: tuple = R_V_PAPER
    n_max: int | None = None
    step4_range: int = STEP4_ALL
    kalman_gain: int = GAIN_LIFTED
    kalman_init: int = INIT_ZERO

    def with_values(self, **changes):
        """A copy with some fields changed."""
        return replace(self, **changes)

    @property
    def n(self):
        """Input periods per measurement period, ``T_y / T_u``."""
        return delay_steps(self.T_y, self.T_u) if self.T_u > 0 else 0

    def validate(self):
        """Raise ValueError naming the first parameter that is wrong."""
        if self.method not in METHODS:
            raise ValueError(f"method = {self.method!r} must be one of "
                             + ", ".join(f"{k} ({v})" for k, v in METHODS.items()))
        for name in INTERPRETATIONS:
            error = interpretation_error(name, getattr(self, name))
            if error:
                raise ValueError(f"{name} = {getattr(self, name)!r} {error}")
        for name in ("T_y", "T_u"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} = {value!r} s must be > 0")
        try:
            n = delay_steps(self.T_y, self.T_u)
        except ValueError:
            raise ValueError(f"T_y = {self.T_y!r} s must be a positive integer multiple of "
                             f"T_u = {self.T_u!r} s") from None
        if n < 1:
            raise ValueError(f"T_y = {self.T_y!r} s must be >= T_u = {self.T_u!r} s")
        if self.n_max is not None and n > self.n_max:
            raise ValueError(f"T_y / T_u = {n} exceeds the n = {self.n_max} this FMU was built "
                             f"for (it has outputs U[1]..U[{self.n_max}])")
        if self.n_max is not None and self.n_max % n:
            raise ValueError(f"T_y / T_u = {n} must divide the built n = {self.n_max}")
        if self.method == CONVENTIONAL and n != 1:
            raise ValueError(f"the conventional law (method 1) is single rate: T_u = {self.T_u!r} s "
                             f"must equal T_y = {self.T_y!r} s")
        try:
            delay_steps(self.L, self.T_u)
        except ValueError as exc:
            raise ValueError(f"L: {exc} (T_u)") from None
        if not (self.G_plus > 0 and math.isfinite(self.G_plus)):
            raise ValueError(f"G_plus = {self.G_plus!r} kg/s must be > 0")
        if not (self.G_minus < 0 and math.isfinite(self.G_minus)):
            raise ValueError(f"G_minus = {self.G_minus!r} kg/s must be < 0")
        if not math.isfinite(self.dV_threshold):
            raise ValueError(f"dV_threshold = {self.dV_threshold!r} must be finite")
        for name in ("R_e", "R_v"):
            for j, v in enumerate(getattr(self, name)):
                if not (math.isfinite(v) and v >= 0) or (name == "R_e" and v == 0):
                    bound = "> 0" if name == "R_e" else ">= 0"
                    raise ValueError(f"{name}[{j + 1}] = {v!r} must be finite and {bound}")


class MultirateController:
    """One decision ``U[1..n]`` per measurement, per the chosen method.

    Parameters
    ----------
    settings : ControllerSettings
        Checked, then the design (gains, P, lifted model, Kalman gain) is
        computed here, once.

    Raises
    ------
    ValueError
        Naming the parameter, if the settings or the design are invalid.
    """

    def __init__(self, settings=ControllerSettings()):
        settings.validate()
        self.settings = s = settings
        self.n = s.n
        self.design = design(s.coeffs, T_u=s.T_u, n=self.n, L=s.L, extra_delay=s.extra_delay,
                             q=s.q, R=s.R)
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
        if not self.measurement_ok:
            x_tilde = self.augmented_state(self.estimate)
            decision = Decision(U=np.zeros(self.n), U_opt=np.zeros(self.n), J=0.0,
                                V=float(x_tilde @ self.design.P @ x_tilde), dV=0.0, branch=False)
        else:
            decision = self._law(self.augmented_state(self.estimate))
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
