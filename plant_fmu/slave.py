"""FMI glue of the PneumaticIsolationTable FMU: variables and calls into the core.

All numerics live in :mod:`plant_fmu.simulator` and :mod:`plant_fmu.sensors`;
this class only maps FMI variables onto them.
"""

from __future__ import annotations

import numpy as np

from fmu_support.slave import GuardedSlave, StepRefused
from fmu_support.variables import (Variable, check_nonnegative, check_positive, real_input,
                                   real_output, real_parameter)

from .parameters import DEFAULT_PARAMETERS, build_plant

__all__ = ["PneumaticIsolationTable"]

_P = DEFAULT_PARAMETERS
_STATE = (("z", "m", "table displacement, positive up"),
          ("dz", "m/s", "table velocity"),
          ("p_a", "Pa", "air-spring pressure deviation from equilibrium"),
          ("p_b", "Pa", "buffer-tank pressure deviation from equilibrium"))
_IMPULSE_DEPS = ("impulse_time", "impulse", "m")


def _state_deps(name):
    return (f"{name}0",) + (_IMPULSE_DEPS if name == "dz" else ())


def _check_seed(value):
    return None if 0 <= value <= 2**31 - 1 else "must be in 0 ... 2147483647"


VARIABLES = (
    real_input("u", "kg/s", "Air mass flow commanded into the air spring, held over the step; "
               "acts after the transport delay L"),
    real_input("f_d", "N", "External force on the table, positive up, held over the step "
               "(not delayed)"),
    *(real_output(name, unit, f"True {text}", _state_deps(name)) for name, unit, text in _STATE),
    *(real_output(f"{name}_meas", unit, f"Measured {text}: true value plus Gaussian noise of "
                  f"std sigma_{name} when sensor_noise is on",
                  _state_deps(name) + ("sensor_noise", "seed", f"sigma_{name}"))
      for name, unit, text in _STATE),
    real_output("u_act", "kg/s", "Delayed flow acting on the spring now, u(t - L)"),
    real_parameter("L", _P["L"], "s", "Transport delay of the air flow (need not be a "
                   "multiple of the step size)", check=check_nonnegative),
    real_parameter("k_m", _P["k_m"], "1/s2", "Stiffness over mass", check=check_nonnegative),
    real_parameter("c_m", _P["c_m"], "1/s", "Damping over mass", check=check_nonnegative),
    real_parameter("Ae_m", _P["Ae_m"], "m2/kg", "Effective spring area over mass",
                   check=check_nonnegative),
    real_parameter("k_pz", _P["k_pz"], "Pa/m", "Spring pressure change per displacement",
                   check=check_nonnegative),
    real_parameter("g_a", _P["g_a"], "1/s", "Spring-to-tank flow conductance, spring side",
                   check=check_nonnegative),
    real_parameter("g_b", _P["g_b"], "1/s", "Spring-to-tank flow conductance, tank side",
                   check=check_nonnegative),
    real_parameter("b_u", _P["b_u"], "Pa/kg", "Spring pressure rise per kilogram of air",
                   check=check_nonnegative),
    real_parameter("m", _P["m"], "kg", "Equivalent table mass (converts force and impulse to "
                   "acceleration)", check=check_positive),
    *(real_parameter(f"{name}0", _P[f"{name}0"], unit, f"Initial {text}") for name, unit, text in _STATE),
    Variable("sensor_noise", "Boolean", "parameter", "tunable",
             "Add Gaussian noise to the *_meas outputs (tunable: from the next step on)",
             start=_P["sensor_noise"]),
    Variable("seed", "Integer", "parameter", "fixed",
             "Seed of the sensor-noise generator (numpy PCG64)", start=_P["seed"], check=_check_seed),
    *(real_parameter(f"sigma_{name}", _P[f"sigma_{name}"], unit,
                     f"Noise standard deviation of {name}_meas (paper Eq. 25); tunable",
                     check=check_nonnegative, variability="tunable") for name, unit, _ in _STATE),
    real_parameter("impulse_time", _P["impulse_time"], "s", "Time of the impulse disturbance"),
    real_parameter("impulse", _P["impulse"], "N.s",
                   "Impulse of the dropped ball on the table, acting downward (-z); 0 disables. "
                   "Default: 0.138 kg ball from 0.6 m, restitution 0.6"),
)


class PneumaticIsolationTable(GuardedSlave):
    """Vertical motion of a table on air springs with a delayed flow input (Eq. 1)."""

    VARIABLES = VARIABLES
    MODEL_DESCRIPTION = (
        "Pneumatic isolation table on air springs with a buffer tank: state z, dz, p_a, p_b; "
        "air mass flow u acts after the transport delay L (paper Eq. 1). Integrated exactly "
        "for any communication step size; impulse disturbance and noisy sensors.")
    DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 5.0, "stepSize": 0.005}
    CAN_GET_AND_SET_STATE = True

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = self.MODEL_DESCRIPTION
        self.simulator = None
        self.sensors = None

    def setup(self):
        params = self.parameters()
        self.simulator, self.sensors = build_plant({n: params[n] for n in DEFAULT_PARAMETERS},
                                                   t0=self.start_time)
        self._publish()

    def step(self, current_time, step_size):
        v = self._v
        try:
            self.simulator.advance(current_time + step_size, v[_VR_U], v[_VR_F])
        except ValueError as exc:
            raise StepRefused(str(exc)) from None
        self._publish()

    def on_set(self, names):
        # The tunable noise parameters take effect at the next communication point.
        if self.sensors is not None and any(n == "sensor_noise" or n.startswith("sigma_")
                                            for n in names):
            v, vr = self._v, self.VR
            self.sensors.enabled = bool(v[vr["sensor_noise"]])
            self.sensors.std = np.array([v[vr[f"sigma_{n}"]] for n, _, _ in _STATE])

    def core_state(self):
        sim = self.simulator
        times, values = sim.delay_line.state()
        return {"t": sim.t, "x": sim.x.tolist(), "impulse_applied": sim.impulse_applied,
                "delay_times": times, "delay_values": values,
                "rng": self.sensors.rng.bit_generator.state}

    def restore_core_state(self, state):
        sim = self.simulator
        sim.t = float(state["t"])
        sim.x = np.array(state["x"], dtype=float)
        sim.impulse_applied = bool(state["impulse_applied"])
        sim.delay_line.set_state(state["delay_times"], state["delay_values"])
        self.sensors.rng.bit_generator.state = state["rng"]

    def _publish(self):
        x = self.simulator.x
        values = x.tolist() + self.sensors.measure(x).tolist() + [self.simulator.u_act]
        v = self._v
        for vr, value in zip(_VR_OUT, values):
            v[vr] = value


_VR_U = PneumaticIsolationTable.VR["u"]
_VR_F = PneumaticIsolationTable.VR["f_d"]
_VR_OUT = [PneumaticIsolationTable.VR[n] for n in
           ("z", "dz", "p_a", "p_b", "z_meas", "dz_meas", "p_a_meas", "p_b_meas", "u_act")]
