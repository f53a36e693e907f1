"""FMI glue of the MultirateMPCController FMU: variables and calls into the core.

The numerics live in :mod:`controller_fmu.controller` and below, the variables
in :mod:`controller_fmu.variables`; this class maps FMI variables onto
:class:`ControllerSettings`, decides once per ``T_y``
(stepped every ``T_y``, or every ``T_step``) and publishes the decision and its
diagnostics.
"""

from __future__ import annotations

import math

import numpy as np
from pythonfmu.enums import Fmi2Status

from fmu_support.clocks import PeriodicInputClock
from fmu_support.fmi_states import FmuUsageError, ResultNotFinite, StepRefused, time_tolerance
from fmu_support.rules import check_rules
from fmu_support.saved_state import check_state_value
from fmu_support.slave import GuardedSlave
from table_model.timegrid import whole_multiple

from .controller import MultirateController, on_output_grid
from .laws import Decision
from .parameters import settings_from_parameters
from .variables import (ARRAY_DESCRIPTIONS, DEFAULT_PARAMETERS, FLOW_BOUND, MEAS_BOUND, MEASURED, METHODS, N_BUILT,
                        NATIVE_CONSTANTS, RULES, VARIABLES)

__all__ = ["MultirateMPCController", "N_BUILT"]

class MultirateMPCController(GuardedSlave):
    """Multirate discrete-valued MPC of the pneumatic isolation table (paper Sec. 4-6)."""

    VARIABLES = VARIABLES
    #: The descriptions of the FMI 3.0 arrays U and q (the FMI 3.0 build's description).
    ARRAY_DESCRIPTIONS = ARRAY_DESCRIPTIONS
    #: Facts of the core the native build's C code needs (generated into its config.h).
    NATIVE_CONSTANTS = NATIVE_CONSTANTS
    #: The joint rules of the parameters (generated into the native build's config.h too).
    RULES = RULES
    MODEL_DESCRIPTION = (
        "Multirate discrete-valued model predictive controller: measures every T_y, commands "
        f"the valve flow in {{G1-, 0, G1+}} for each T_u (outputs U[1]..U[{N_BUILT}]), by the "
        "paper's gradient search, an exact search, or the conventional single-rate switching "
        "law; optional Kalman filter. Outputs after doStep(t, T_y) are for [t, t + T_y).")
    DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 5.0, "stepSize": 0.02}

    CAN_GET_AND_SET_STATE = True
    VARIABLE_STEP_SIZE = False       # only T_y (or T_step when set)
    #: FMI 3.0 Scheduled Execution (the native FMI 3.0 build): one decision per activation
    #: of the clock ``decide``, every T_y.
    FMI3_CLOCKS = (PeriodicInputClock(
        "decide", interval="T_y", must_be_zero="T_step",
        description="Measurement instants: every T_y from startTime. Each activation reads "
                    "the measurements and makes one decision (U[1..N] and the diagnostics)"),)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = self.MODEL_DESCRIPTION
        self.controller = None
        self.substep = 0          # communication steps since the start

    def setup(self):
        params = self.parameters()
        # Each value was judged when it was set; the joint rules once here, all of them
        # (T_step's too: how the master steps this FMU, no setting of the core), in the
        # order of the native build.
        check_rules(RULES, params)
        settings = settings_from_parameters(
            {name: params[name] for name in DEFAULT_PARAMETERS if name != "T_step"}, N_BUILT)
        self.controller = MultirateController(settings, validated=True)
        T_step = params["T_step"] or settings.T_y
        self.step_size, self.steps_per_period = T_step, whole_multiple(settings.T_y, T_step)
        self.substep = 0
        D = self.controller.design
        radius = float(np.abs(np.linalg.eigvals(D.At - D.Bt @ D.F)).max())
        self.log(f"design: {METHODS[settings.method]}; n = {self.controller.n}, d = {D.d}; "
                 f"F = {np.array2string(D.F[0], precision=3, max_line_width=10**4)}; "
                 f"closed-loop spectral radius {radius:.6f}; relative residuals: "
                 f"Riccati {D.riccati_residual:.1e}, Lyapunov {D.lyapunov_residual:.1e}",
                 Fmi2Status.ok)
        self._publish()

    def check_experiment(self):
        # A stop time off the step grid cannot be reached: say so now, not at the end.
        stop, h = self.stop_time, self.step_size
        if stop is None:
            return
        if whole_multiple(stop - self.start_time, h) is None:
            last = self.start_time + math.floor((stop - self.start_time) / h) * h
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
                       for i, (name, unit, _) in enumerate(MEASURED) if not math.isfinite(y[i])]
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
                "measurement_ok": c.measurement_ok, "substep": self.substep,
                "output": list(c.output), "rest": c.rest,
                "feedforward": c.feedforward.tolist(), "banked": c.banked,
                "shield": None if c.shield is None else c.shield.state(),
                "settler": None if c.settler is None else c.settler.state()}

    def check_core_state(self, state):
        c = self.controller
        for key in ("commands", "estimate", "filter", "decision", "measurement_ok", "substep",
                    "output", "rest", "feedforward", "banked", "shield", "settler"):
            if key not in state:
                raise FmuUsageError(f"fmi2SetFMUstate: the controller state lacks {key}")
        check_state_value(state["commands"], "finites", "core.commands", len(c.commands))
        check_state_value(state["estimate"], "finites", "core.estimate", len(c.estimate))
        # Commands the valves can give, states the measurements can show: anything beyond
        # would make the next decision's cost overflow (J = -inf) instead of being refused.
        # A continuous actuator commands the unquantized optimum, any flow within the
        # physical bound (its saved states hold commands beyond G_minus ... G_plus).
        if c.settings.continuous_actuator:
            u_max, flows = FLOW_BOUND, f"the flow bound |u| <= {FLOW_BOUND:g} kg/s"
        else:
            u_max = max(c.settings.G_plus, -c.settings.G_minus)
            flows = (f"the valve flows G_minus ... G_plus ({c.settings.G_minus:g} ... "
                     f"{c.settings.G_plus:g})")
        for u in state["commands"]:
            if abs(u) > u_max:
                raise FmuUsageError(f"fmi2SetFMUstate: core.commands: {u!r} kg/s is beyond "
                                    f"{flows}")
        for key in ("estimate",):
            for value, limit, (name, unit, _) in zip(state[key], _MEAS_LIMITS, MEASURED):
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
                                    f"beyond {flows}")
        for key in ("J", "V", "dV"):
            check_state_value(d[key], "finite", f"core.decision.{key}")
        check_state_value(d["branch"], "bool", "core.decision.branch")
        check_state_value(d["iterations"], "int", "core.decision.iterations")
        check_state_value(state["measurement_ok"], "bool", "core.measurement_ok")
        check_state_value(state["substep"], "int", "core.substep")
        check_state_value(state["output"], "finites", "core.output", c.slots)
        if any(abs(u) > u_max for u in state["output"]):
            raise FmuUsageError(f"fmi2SetFMUstate: core.output holds a command beyond {flows}")
        check_state_value(state["rest"], "finite", "core.rest")
        check_state_value(state["feedforward"], "finites", "core.feedforward", len(c.feedforward))
        if c.settler is None and any(state["feedforward"]):
            raise FmuUsageError("fmi2SetFMUstate: core.feedforward must be zero (settle is off)")
        check_state_value(state["banked"], "finite", "core.banked")
        if c.settler is None and state["banked"] != 0.0:
            raise FmuUsageError("fmi2SetFMUstate: core.banked must be zero (settle is off)")
        self._check_shield(state["shield"], u_max, flows)
        self._check_settler(state["settler"])

    def _check_shield(self, shield, u_max, flows):
        c = self.controller
        if c.shield is None:
            if shield is not None:
                raise FmuUsageError("fmi2SetFMUstate: core.shield must be None (settle is off)")
            return
        if not isinstance(shield, dict):
            raise FmuUsageError(f"fmi2SetFMUstate: core.shield = {shield!r} is not a dict")
        for key, kind, length in (("active", "bool", None), ("truth", "finites", 4),
                                  ("line", "finites", c.settling_design.pulse_delay),
                                  ("offset", "finites", 4), ("per_gain", "finites", 4)):
            if key not in shield:
                raise FmuUsageError(f"fmi2SetFMUstate: core.shield lacks {key}")
            check_state_value(shield[key], kind, f"core.shield.{key}", length)
        if any(abs(u) > u_max for u in shield["line"]):
            raise FmuUsageError(f"fmi2SetFMUstate: core.shield.line holds a flow beyond {flows}")
        if not shield["active"] and any(any(shield[k]) for k in
                                        ("truth", "line", "offset", "per_gain")):
            raise FmuUsageError("fmi2SetFMUstate: core.shield is inactive but not zero")

    def _check_settler(self, settler):
        c = self.controller
        if c.settler is None:
            if settler is not None:
                raise FmuUsageError("fmi2SetFMUstate: core.settler must be None (settle is off)")
            return
        if not isinstance(settler, dict):
            raise FmuUsageError(f"fmi2SetFMUstate: core.settler = {settler!r} is not a dict")
        w = settler.get("window")
        if not isinstance(w, dict):
            raise FmuUsageError(f"fmi2SetFMUstate: core.settler.window = {w!r} is not a dict")
        rows = 4 + c.design.d
        for key, kind, length, where in (
                ("quiet", "int", None, settler), ("acting", "bool", None, settler),
                ("down", "bool", None, settler),
                ("count", "int", None, w), ("rest_delay", "finite", None, w),
                ("squares", "finite", None, w), ("vector", "finites", 4, w),
                ("info", "finites", 16, w), ("response", "finites", rows * 5, w)):
            if key not in where:
                raise FmuUsageError(f"fmi2SetFMUstate: core.settler lacks {key}")
            if key == "response" and where[key] is None:
                continue                        # the window has not started
            check_state_value(where[key], kind, f"core.settler.{key}", length)
        if (settler["quiet"] < 0 or not 0 <= w["count"] <= settler["quiet"] or w["squares"] < 0
                or (w["count"] > 0 and w["response"] is None)):
            raise FmuUsageError("fmi2SetFMUstate: core.settler's counts are not ones the "
                                "settling mode can produce")
        if w["count"] > 0:
            try:
                np.linalg.cholesky(np.reshape(w["info"], (4, 4)))
            except np.linalg.LinAlgError:
                raise FmuUsageError("fmi2SetFMUstate: core.settler.info is not positive "
                                    "definite") from None
        if "check" not in settler:
            raise FmuUsageError("fmi2SetFMUstate: core.settler lacks check")
        check = settler["check"]
        if check is not None:
            if not isinstance(check, list):
                raise FmuUsageError(f"fmi2SetFMUstate: core.settler.check = {check!r} is not "
                                    f"None or a list")
            check_state_value(check, "finites", "core.settler.check", 3)
            if check[1] < 0:
                raise FmuUsageError("fmi2SetFMUstate: core.settler.check has a negative "
                                    "standard error")
        pending = settler.get("pending")
        if (not isinstance(pending, list) or len(pending) > c.settings.settle_pulses
                or any(p not in (1, -1) or isinstance(p, bool) for p in pending)):
            raise FmuUsageError(f"fmi2SetFMUstate: core.settler.pending = {pending!r} is not a "
                                f"list of at most {c.settings.settle_pulses} pulses +1 / -1")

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
        c.output = [float(u) for u in state["output"]]
        c.rest = float(state["rest"])
        c.feedforward = np.array(state["feedforward"], dtype=float)
        c.banked = float(state["banked"])
        if c.shield is not None:
            c.shield.load_state(state["shield"])
        if c.settler is not None:
            c.settler.load_state(state["settler"])

    def _publish(self):
        c, v = self.controller, self._v
        d = c.last
        U = on_output_grid(c.output, N_BUILT)
        # The command over the step that starts now: U sampled at T_step resolution.
        phase = self.substep % self.steps_per_period
        current = U[phase * N_BUILT // self.steps_per_period]
        values = (U + [current, d.J, d.V, d.dV, d.branch, d.iterations, c.measurement_ok]
                  + c.estimate.tolist()
                  + [c.settler is not None and c.settler.acting, c.rest])
        for vr, value in zip(_VR_OUT, values):
            v[vr] = value


_VR = MultirateMPCController.VR
_VR_MEAS = [_VR[f"{name}_meas"] for name, _, _ in MEASURED]
_MEAS_LIMITS = [MEAS_BOUND[name] for name, _, _ in MEASURED]
_VR_REAL_OUT = MultirateMPCController._REAL_OUTPUTS
_VR_OUT = ([_VR[f"U[{j}]"] for j in range(1, N_BUILT + 1)]
           + [_VR[n] for n in ("u", "J", "V", "dV", "branch", "iterations", "measurement_ok")]
           + [_VR[f"{name}_hat"] for name, _, _ in MEASURED] + [_VR["settling"], _VR["z_rest"]])
