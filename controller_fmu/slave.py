"""FMI glue of the MultirateMPCController FMU: variables and calls into the core.

The numerics live in :mod:`controller_fmu.controller` and below; this class
maps FMI variables onto :class:`ControllerSettings`, decides once per ``T_y``
(stepped every ``T_y``, or every ``T_step``) and publishes the decision and its
diagnostics.
"""

from __future__ import annotations

import math

import numpy as np
from pythonfmu.enums import Fmi2Status

from fmu_support.slave import (FmuUsageError, GuardedSlave, ResultNotFinite, StepRefused,
                               check_state_value, time_tolerance)
from fmu_support.variables import (Variable, check_finite, check_nonnegative, check_positive,
                                   real_input, real_output, real_parameter)
from plant_fmu.discretization import delay_steps

from .build_options import N_BUILT
from .controller import METHODS, MultirateController, on_output_grid
from .interpretations import INTERPRETATIONS, check_interpretation
from .laws import Decision
from .parameters import DEFAULT_PARAMETERS, N_Q, settings_from_parameters

__all__ = ["MultirateMPCController", "N_BUILT"]

_P = DEFAULT_PARAMETERS
_MEAS = (("z", "m", "table displacement"), ("dz", "m/s", "table velocity"),
         ("p_a", "Pa", "air-spring pressure deviation"),
         ("p_b", "Pa", "buffer-tank pressure deviation"))
#: Physical bound of each measurement [m, m/s, Pa, Pa]: a measurement beyond it is
#: treated like a non-finite one (valves closed for that period, a warning).
MEAS_BOUND = {"z": 1.0, "dz": 100.0, "p_a": 1e7, "p_b": 1e7}
_COEFFS = (("k_m", "1/s2", "Stiffness over mass"), ("c_m", "1/s", "Damping over mass"),
           ("Ae_m", "m2/kg", "Effective spring area over mass"),
           ("k_pz", "Pa/m", "Spring pressure change per displacement"),
           ("g_a", "1/s", "Spring-to-tank conductance, spring side"),
           ("g_b", "1/s", "Spring-to-tank conductance, tank side"),
           ("b_u", "Pa/kg", "Spring pressure rise per kilogram of air"))


def _check_method(value):
    return None if value in METHODS else f"must be one of {sorted(METHODS)}"


def _discrete(name, unit, description):
    return real_output(name, unit, description, variability="discrete")


VARIABLES = (
    *(real_input(f"{name}_meas", unit, f"Measured {text}, read at each doStep (NaN, inf or "
                 f"|value| > {MEAS_BOUND[name]:g} {unit}: valves closed for that period)",
                 allow_nonfinite=True, bound=MEAS_BOUND[name])
      for name, unit, text in _MEAS),
    *(_discrete(f"U[{j}]", "kg/s", f"Valve flow command over the {j}-th of {N_BUILT} equal parts "
                f"of the controller period that starts at the last doStep")
      for j in range(1, N_BUILT + 1)),
    _discrete("u", "kg/s", "The command over the communication step that starts at the last "
              "doStep: U[1] when stepped every T_y, the current command when T_step is set"),
    _discrete("J", "1", "Cost J(U_opt) of the search result (Eq. 12), before the branch"),
    _discrete("V", "1", "Lyapunov function V = x~' P x~ at the last measurement (Eq. 9)"),
    _discrete("dV", "1", "Delta V of the search result (Eq. 16; Eq. 20 for method 1)"),
    Variable("branch", "Boolean", "output", "discrete",
             "Whether the branch condition held and U = U_opt (Eq. 15 / 19)"),
    Variable("iterations", "Integer", "output", "discrete",
             "Iterations of the gradient search (Step 2) in the last decision"),
    Variable("measurement_ok", "Boolean", "output", "discrete",
             "Whether the last measurement was finite (else valves closed)"),
    *(_discrete(f"{name}_hat", unit, f"Estimated {text} (Kalman filter, or the measurement)")
      for name, unit, text in _MEAS),
    Variable("method", "Integer", "parameter", "fixed",
             "1 conventional switching law (Eq. 19-20), 2 multirate MPC with the paper's gradient "
             "search (Steps 1-5), 3 multirate MPC with exact search", start=_P["method"],
             check=_check_method),
    real_parameter("T_y", _P["T_y"], "s", "Measurement period = communication step size of "
                   "this FMU", check=check_positive, bound=10.0),
    real_parameter("T_u", _P["T_u"], "s", "Input (valve switching) period; T_y must be a "
                   "multiple of it, equal to it for method 1", check=check_positive, bound=10.0),
    real_parameter("L", _P["L"], "s", "Transport delay of the design model, a multiple of T_u",
                   check=check_nonnegative, bound=10.0),
    real_parameter("extra_delay", _P["extra_delay"], "s", "Delay the co-simulation master adds between this "
                   "FMU's output and the plant's input, a multiple of T_u: 0 for a controller-first "
                   "master, T_y for a Jacobi master, T_y + T_u with a rate-transition FMU",
                   check=check_nonnegative, bound=10.0),
    *(real_parameter(f"q[{j}]", _P[f"q[{j}]"], "1",
                     "Diagonal of Q: " + ("weight of state " + _MEAS[j - 1][0] if j <= 4 else
                                          f"weight of delay state {j - 4} (used if "
                                          f"(L + extra_delay) / T_u >= {j - 4})"),
                     check=check_nonnegative, bound=1e15) for j in range(1, N_Q + 1)),
    real_parameter("R", _P["R"], "1", "Input weight of the LQ design", check=check_positive,
                   bound=1e15),
    real_parameter("G_plus", _P["G_plus"], "kg/s", "Valve flow when opened to supply (G1+)",
                   check=check_positive, bound=1.0),
    real_parameter("G_minus", _P["G_minus"], "kg/s", "Valve flow when opened to exhaust "
                   "(G1-, negative)", check=lambda v: None if v < 0 else "must be < 0",
                   bound=1.0),
    real_parameter("dV_threshold", _P["dV_threshold"], "1", "Branch threshold: act only if Delta V is below it "
                   "(0 in Eq. 15, -1.5e5 in the experiments of Sec. 6.3); tunable: takes effect "
                   "at the next measurement", check=check_finite, variability="tunable"),
    Variable("kalman", "Boolean", "parameter", "fixed",
             "Estimate the state with the Kalman filter (Eq. 22-26)", start=_P["kalman"]),
    real_parameter("T_step", _P["T_step"], "s", "Communication step size the master uses for "
                   "this FMU: 0 means T_y (one measurement and decision per step); a divisor of "
                   "T_u (e.g. 0.005 s) makes it measure on every (T_y / T_step)-th step and "
                   "output the current command as u, for masters that step all FMUs alike",
                   check=check_nonnegative, bound=10.0),
    Variable("continuous_actuator", "Boolean", "parameter", "fixed",
             "Do not quantize: phi(sigma) = sigma (the paper's continuous-actuator curves)",
             start=_P["continuous_actuator"]),
    # The paper's open points (controller_fmu/interpretations.py): 1 = default reading.
    *(Variable(name, "Integer", "parameter", "fixed",
               f"{question}: " + "; ".join(f"{k} = {v}" for k, v in readings.items()),
               start=_P[name], check=check_interpretation(name))
      for name, (question, readings) in INTERPRETATIONS.items()),
    *(real_parameter(name, _P[name], unit, f"Design model: {text}",
                     check=check_nonnegative, bound=1e12) for name, unit, text in _COEFFS),
    *(real_parameter(f"R_e[{j}]", _P[f"R_e[{j}]"], unit,
                     f"Measurement noise variance of {_MEAS[j - 1][0]} (Eq. 25)", check=check_positive,
                     bound=1e15)
      for j, unit in zip(range(1, 5), ("m2", "m2/s2", "Pa2", "Pa2"))),
    *(real_parameter(f"R_v[{j}]", _P[f"R_v[{j}]"], unit,
                     f"Process noise variance of {_MEAS[j - 1][0]} per T_u step (Eq. 26)",
                     check=check_nonnegative, bound=1e15)
      for j, unit in zip(range(1, 5), ("m2", "m2/s2", "Pa2", "Pa2"))),
)


class MultirateMPCController(GuardedSlave):
    """Multirate discrete-valued MPC of the pneumatic isolation table (paper Sec. 4-6)."""

    VARIABLES = VARIABLES
    MODEL_DESCRIPTION = (
        "Multirate discrete-valued model predictive controller: measures every T_y, commands "
        f"the valve flow in {{G1-, 0, G1+}} for each T_u (outputs U[1]..U[{N_BUILT}]), by the "
        "paper's gradient search, an exact search, or the conventional single-rate switching "
        "law; optional Kalman filter. Outputs after doStep(t, T_y) are for [t, t + T_y).")
    DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 5.0, "stepSize": 0.02}

    CAN_GET_AND_SET_STATE = True
    VARIABLE_STEP_SIZE = False       # only T_y (or T_step when set)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = self.MODEL_DESCRIPTION
        self.controller = None
        self.substep = 0          # communication steps since the start

    def setup(self):
        params = self.parameters()
        settings = settings_from_parameters({name: params[name] for name in _P}, N_BUILT)
        d_total = round((settings.L + settings.extra_delay) / settings.T_u) if settings.T_u > 0 else 0
        if 4 + d_total > N_Q:
            raise ValueError(f"(L + extra_delay) / T_u = {d_total} delay states, but q has "
                             f"entries for at most {N_Q - 4}")
        T_step = params["T_step"] or settings.T_y
        try:
            per_period = delay_steps(settings.T_y, T_step)
            if params["T_step"]:
                delay_steps(settings.T_u, T_step)
        except ValueError:
            raise ValueError(f"T_step = {params['T_step']!r} s must divide T_u = {settings.T_u!r} s "
                             f"(and so T_y), or be 0 to step every T_y") from None
        self.controller = MultirateController(settings)
        self.step_size, self.steps_per_period = T_step, per_period
        self.substep = 0
        D = self.controller.design
        radius = float(np.abs(np.linalg.eigvals(D.At - D.Bt @ D.F)).max())
        self.log(f"design: {METHODS[settings.method]}; n = {self.controller.n}, d = {D.d}; "
                 f"F = {np.array2string(D.F[0], precision=3, max_line_width=10**4)}; "
                 f"closed-loop spectral radius {radius:.6f}; scaled residuals: "
                 f"Riccati {D.riccati_residual:.1e}, Lyapunov {D.lyapunov_residual:.1e}",
                 Fmi2Status.ok)
        self._publish()

    def check_experiment(self):
        # A stop time off the step grid cannot be reached: say so now, not at the end.
        stop, h = self.stop_time, self.step_size
        if stop is None:
            return
        steps = (stop - self.start_time) / h
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            last = self.start_time + math.floor(steps) * h
            self.log(f"stopTime = {stop!r} s is not startTime + a multiple of the step size "
                     f"{h!r} s (this FMU accepts no other step size): the last step that can be "
                     f"made ends at {last:.6g} s, a step to stopTime will be refused",
                     Fmi2Status.warning)

    def on_set(self, names):
        if "dV_threshold" in names and self.controller is not None:
            self.controller.settings = self.controller.settings.with_values(
                dV_threshold=self._v[_VR["dV_threshold"]])

    def step(self, current_time, step_size):
        h = self.step_size
        if abs(step_size - h) > time_tolerance(h):
            name, why = (("T_step", "T_step is set") if self.steps_per_period > 1 else
                         ("T_y", "this controller measures once per step"))
            raise StepRefused(f"communicationStepSize = {step_size!r} s must equal {name} = "
                              f"{h!r} s ({why})")
        c = self.controller
        if self.substep % self.steps_per_period == 0:
            v = self._v
            raw = [v[vr] for vr in _VR_MEAS]
            # Beyond its physical bound a measurement is as unusable as NaN.
            y = np.array([x if -b <= x <= b else math.nan for x, b in zip(raw, _MEAS_LIMITS)])
            c.decide(y)
            if not c.measurement_ok:
                bad = [f"{name}_meas = {raw[i]!r}" + (f" (beyond |{name}_meas| <= "
                                                       f"{MEAS_BOUND[name]:g} {unit})"
                                                       if math.isfinite(raw[i]) else "")
                       for i, (name, unit, _) in enumerate(_MEAS) if not math.isfinite(y[i])]
                self.log(f"t = {current_time:.6g} s: {', '.join(bad)}; valves closed until the "
                         f"next measurement, the estimator predicts without correcting",
                         Fmi2Status.warning)
        self._publish()
        self.substep += 1
        v = self._v
        for vr in _VR_REAL_OUT:
            if not math.isfinite(v[vr]):
                raise ResultNotFinite(f"{self.VARIABLES[vr].name} = {v[vr]!r} after the step to "
                                      f"t = {current_time + step_size!r} s")

    def core_state(self):
        c = self.controller
        d = c.last
        return {"commands": list(c.commands), "estimate": c.estimate.tolist(),
                "filter": None if c.filter is None else c.filter.x.tolist(),
                "decision": {"U": d.U.tolist(), "U_opt": d.U_opt.tolist(), "J": d.J, "V": d.V,
                             "dV": d.dV, "branch": d.branch, "iterations": d.iterations},
                "measurement_ok": c.measurement_ok, "substep": self.substep}

    def check_core_state(self, state):
        c = self.controller
        for key in ("commands", "estimate", "filter", "decision", "measurement_ok", "substep"):
            if key not in state:
                raise FmuUsageError(f"fmi2SetFMUstate: the controller state lacks {key}")
        check_state_value(state["commands"], "finites", "core.commands", len(c.commands))
        check_state_value(state["estimate"], "finites", "core.estimate", len(c.estimate))
        # Commands the valves can give, states the measurements can show: anything beyond
        # would make the next decision's cost overflow (J = -inf) instead of being refused.
        u_max = max(c.settings.G_plus, -c.settings.G_minus)
        for key in ("commands",):
            for u in state[key]:
                if abs(u) > u_max:
                    raise FmuUsageError(f"fmi2SetFMUstate: core.{key}: {u!r} kg/s is beyond "
                                        f"the valve flows G_minus ... G_plus "
                                        f"({c.settings.G_minus:g} ... {c.settings.G_plus:g})")
        for key in ("estimate",):
            for value, limit, (name, unit, _) in zip(state[key], _MEAS_LIMITS, _MEAS):
                if abs(value) > limit:
                    raise FmuUsageError(f"fmi2SetFMUstate: core.{key}: {name} = {value!r} "
                                        f"{unit} is beyond its bound {limit:g} {unit}")
        if c.filter is None:
            if state["filter"] is not None:
                raise FmuUsageError("fmi2SetFMUstate: core.filter must be None (no Kalman filter)")
        else:
            values = state["filter"]
            no_prior = (c.settings.kalman_init == 2 and isinstance(values, list)
                        and len(values) == len(c.filter.x)
                        and all(isinstance(v, float) and math.isnan(v) for v in values))
            if not no_prior:    # kalman_init = 2 before the first finite measurement: all NaN
                check_state_value(values, "finites", "core.filter", len(c.filter.x))
        d = state["decision"]
        if not isinstance(d, dict):
            raise FmuUsageError(f"fmi2SetFMUstate: core.decision = {d!r} is not a dict")
        for key in ("U", "U_opt", "J", "V", "dV", "branch", "iterations"):
            if key not in d:
                raise FmuUsageError(f"fmi2SetFMUstate: core.decision lacks {key}")
        for key in ("U", "U_opt"):
            check_state_value(d[key], "finites", f"core.decision.{key}", c.n)
            if any(abs(u) > u_max for u in d[key]):
                raise FmuUsageError(f"fmi2SetFMUstate: core.decision.{key} holds a command "
                                    f"beyond the valve flows G_minus ... G_plus")
        for key in ("J", "V", "dV"):
            check_state_value(d[key], "finite", f"core.decision.{key}")
        check_state_value(d["branch"], "bool", "core.decision.branch")
        check_state_value(d["iterations"], "int", "core.decision.iterations")
        check_state_value(state["measurement_ok"], "bool", "core.measurement_ok")
        check_state_value(state["substep"], "int", "core.substep")

    def restore_core_state(self, state):
        c = self.controller
        c.commands.clear()
        c.commands.extend(float(u) for u in state["commands"])
        c.estimate = np.array(state["estimate"], dtype=float)
        if c.filter is not None:
            c.filter.x = np.array(state["filter"], dtype=float)
        d = state["decision"]
        c.last = Decision(U=np.array(d["U"]), U_opt=np.array(d["U_opt"]), J=d["J"], V=d["V"],
                          dV=d["dV"], branch=d["branch"], iterations=d["iterations"])
        c.measurement_ok = bool(state["measurement_ok"])
        self.substep = int(state["substep"])

    def _publish(self):
        c, v = self.controller, self._v
        d = c.last
        U = d.U.tolist()
        # The command over the step that starts now: U sampled at T_step resolution.
        phase = self.substep % self.steps_per_period
        current = U[phase * c.n // self.steps_per_period]
        values = (on_output_grid(U, N_BUILT)
                  + [current, d.J, d.V, d.dV, d.branch, d.iterations, c.measurement_ok]
                  + c.estimate.tolist())
        for vr, value in zip(_VR_OUT, values):
            v[vr] = value


_VR = MultirateMPCController.VR
_VR_MEAS = [_VR[f"{name}_meas"] for name, _, _ in _MEAS]
_MEAS_LIMITS = [MEAS_BOUND[name] for name, _, _ in _MEAS]
_VR_REAL_OUT = MultirateMPCController._REAL_OUTPUTS
_VR_OUT = ([_VR[f"U[{j}]"] for j in range(1, N_BUILT + 1)]
           + [_VR[n] for n in ("u", "J", "V", "dV", "branch", "iterations", "measurement_ok")]
           + [_VR[f"{name}_hat"] for name, _, _ in _MEAS])
