"""FMI glue of the MultirateMPCController FMU: variables and calls into the core.

The numerics live in :mod:`controller_fmu.controller` and below; this class
maps FMI variables onto :class:`ControllerSettings`, steps the controller once
per ``T_y`` and publishes the decision and its diagnostics.
"""

from __future__ import annotations

import math

import numpy as np
from pythonfmu.enums import Fmi2Status

from fmu_support.slave import GuardedSlave, StepRefused, time_tolerance
from fmu_support.variables import (Variable, check_finite, check_nonnegative, check_positive,
                                   real_input, real_output, real_parameter)

from .build_options import N_BUILT
from .controller import METHODS, MultirateController
from .parameters import COEFFICIENT_NAMES, DEFAULT_PARAMETERS, N_Q, settings_from_parameters

__all__ = ["MultirateMPCController", "N_BUILT"]

_P = DEFAULT_PARAMETERS
_MEAS = (("z", "m", "table displacement"), ("dz", "m/s", "table velocity"),
         ("p_a", "Pa", "air-spring pressure deviation"),
         ("p_b", "Pa", "buffer-tank pressure deviation"))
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
    *(real_input(f"{name}_meas", unit, f"Measured {text}, read at each doStep (NaN or inf: "
                 f"valves closed for that period)", allow_nonfinite=True)
      for name, unit, text in _MEAS),
    *(_discrete(f"U[{j}]", "kg/s", f"Valve flow command over the {j}-th of {N_BUILT} equal parts "
                f"of the controller period that starts at the last doStep")
      for j in range(1, N_BUILT + 1)),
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
                   "this FMU", check=check_positive),
    real_parameter("T_u", _P["T_u"], "s", "Input (valve switching) period; T_y must be a "
                   "multiple of it, equal to it for method 1", check=check_positive),
    real_parameter("L", _P["L"], "s", "Transport delay of the design model, a multiple of T_u",
                   check=check_nonnegative),
    real_parameter("extra_delay", _P["extra_delay"], "s", "Delay the co-simulation master adds between this "
                   "FMU's output and the plant's input, a multiple of T_u: 0 for a controller-first "
                   "master, T_y for a Jacobi master, T_y + T_u with a rate-transition FMU",
                   check=check_nonnegative),
    *(real_parameter(f"q[{j}]", _P[f"q[{j}]"], "1",
                     "Diagonal of Q: " + ("weight of state " + _MEAS[j - 1][0] if j <= 4 else
                                          f"weight of delay state {j - 4} (used if "
                                          f"(L + extra_delay) / T_u >= {j - 4})"),
                     check=check_nonnegative) for j in range(1, N_Q + 1)),
    real_parameter("R", _P["R"], "1", "Input weight of the LQ design", check=check_positive),
    real_parameter("G_plus", _P["G_plus"], "kg/s", "Valve flow when opened to supply (G1+)",
                   check=check_positive),
    real_parameter("G_minus", _P["G_minus"], "kg/s", "Valve flow when opened to exhaust "
                   "(G1-, negative)", check=lambda v: None if v < 0 else "must be < 0"),
    real_parameter("dV_threshold", _P["dV_threshold"], "1", "Branch threshold: act only if Delta V is below it "
                   "(0 in Eq. 15, -1.5e5 in the experiments of Sec. 6.3)", check=check_finite),
    Variable("kalman", "Boolean", "parameter", "fixed",
             "Estimate the state with the Kalman filter (Eq. 22-26)", start=_P["kalman"]),
    Variable("continuous_actuator", "Boolean", "parameter", "fixed",
             "Do not quantize: phi(sigma) = sigma (the paper's continuous-actuator curves)",
             start=_P["continuous_actuator"]),
    *(real_parameter(name, _P[name], unit, f"Design model: {text}",
                     check=check_nonnegative) for name, unit, text in _COEFFS),
    *(real_parameter(f"R_e[{j}]", _P[f"R_e[{j}]"], unit,
                     f"Measurement noise variance of {_MEAS[j - 1][0]} (Eq. 25)", check=check_positive)
      for j, unit in zip(range(1, 5), ("m2", "m2/s2", "Pa2", "Pa2"))),
    *(real_parameter(f"R_v[{j}]", _P[f"R_v[{j}]"], unit,
                     f"Process noise variance of {_MEAS[j - 1][0]} per T_u step (Eq. 26)",
                     check=check_nonnegative)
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

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = self.MODEL_DESCRIPTION
        self.controller = None

    def setup(self):
        params = self.parameters()
        settings = settings_from_parameters({name: params[name] for name in _P}, N_BUILT)
        d_total = round((settings.L + settings.extra_delay) / settings.T_u) if settings.T_u > 0 else 0
        if 4 + d_total > N_Q:
            raise ValueError(f"(L + extra_delay) / T_u = {d_total} delay states, but q has "
                             f"entries for at most {N_Q - 4}")
        self.controller = MultirateController(settings)
        self._publish()

    def step(self, current_time, step_size):
        T_y = self.controller.settings.T_y
        if abs(step_size - T_y) > time_tolerance(T_y):
            raise StepRefused(f"communicationStepSize = {step_size!r} s must equal T_y = {T_y!r} s "
                              f"(this controller measures once per step)")
        v = self._v
        y = np.array([v[vr] for vr in _VR_MEAS])
        self.controller.decide(y)
        if not self.controller.measurement_ok:
            bad = [f"{name}_meas = {float(y[i])!r}" for i, (name, _, _) in enumerate(_MEAS)
                   if not math.isfinite(y[i])]
            self.log(f"t = {current_time:.6g} s: {', '.join(bad)}; valves closed until the next "
                     f"measurement, the estimator predicts without correcting", Fmi2Status.warning)
        self._publish()

    def _publish(self):
        c, v = self.controller, self._v
        d = c.last
        # U[j] samples the command on a grid of T_y / N_BUILT (n divides N_BUILT).
        repeat = N_BUILT // c.n
        U = d.U.tolist()
        values = ([U[j // repeat] for j in range(N_BUILT)]
                  + [d.J, d.V, d.dV, d.branch, d.iterations, c.measurement_ok]
                  + c.estimate.tolist())
        for vr, value in zip(_VR_OUT, values):
            v[vr] = value


_VR = MultirateMPCController.VR
_VR_MEAS = [_VR[f"{name}_meas"] for name, _, _ in _MEAS]
_VR_OUT = ([_VR[f"U[{j}]"] for j in range(1, N_BUILT + 1)]
           + [_VR[n] for n in ("J", "V", "dV", "branch", "iterations", "measurement_ok")]
           + [_VR[f"{name}_hat"] for name, _, _ in _MEAS])
