"""FMI glue of the PneumaticIsolationTable FMU: variables and calls into the core.

All numerics live in :mod:`plant_fmu.simulator` and :mod:`plant_fmu.sensors`;
this class only maps FMI variables onto them.

Every Real has a physical bound (:data:`BOUNDS`, the README's limits): far
beyond anything a table on air springs can reach, small enough that no output
can overflow from values inside them; a value beyond its bound is refused by
name, and a step that still gives a non-finite output fails by name.
"""

from __future__ import annotations

import math

import numpy as np

from fmu_support.slave import (FmuUsageError, GuardedSlave, ResultNotFinite, StepRefused,
                               check_state_value, time_tolerance)
from fmu_support.variables import (Variable, check_nonnegative, real_input, real_output,
                                   real_parameter)

from .noise import NoiseGenerator
from .parameters import DEFAULT_PARAMETERS, build_plant

__all__ = ["PneumaticIsolationTable", "PlantSlave", "STATE_BOUND", "IMPULSE_DEPS", "check_seed",
           "state_outputs"]

_P = DEFAULT_PARAMETERS
_OUTPUT_NAMES = ("z", "dz", "p_a", "p_b", "z_meas", "dz_meas", "p_a_meas", "p_b_meas",
                 "u_act")
_STATE = (("z", "m", "table displacement, positive up"),
          ("dz", "m/s", "table velocity"),
          ("p_a", "Pa", "air-spring pressure deviation from equilibrium"),
          ("p_b", "Pa", "buffer-tank pressure deviation from equilibrium"))
#: What the velocity's start depends on, besides its own: the impulse at the start time.
IMPULSE_DEPS = ("impulse_time", "impulse", "m")

#: Physical bound |value| <= bound of the Reals, per unit of the state and by name (both
#: plants: their state, initial state and noise share it).
STATE_BOUND = {"z": 1.0, "dz": 100.0, "p_a": 1e7, "p_b": 1e7}     # m, m/s, Pa, Pa
BOUNDS = {"u": 1.0, "f_d": 1e6, "L": 10.0, "m": 1e6, "impulse_time": 1e9, "impulse": 1e3,
          **{name: 1e12 for name in ("k_m", "c_m", "Ae_m", "k_pz", "g_a", "g_b", "b_u")},
          **{f"{name}0": b for name, b in STATE_BOUND.items()},
          **{f"sigma_{name}": b for name, b in STATE_BOUND.items()}}


def _state_deps(name):
    return (f"{name}0",) + (IMPULSE_DEPS if name == "dz" else ())


def _check_mass(value):
    # A lighter table turns the largest impulse into more than the velocity bound.
    return None if value >= 1e-3 else "must be >= 0.001 kg"


def check_seed(value):
    """The noise seed's range (a 31-bit integer), or None when ``value`` is in it."""
    return None if 0 <= value <= 2**31 - 1 else "must be in 0 ... 2147483647"


def state_outputs(state, state_deps):
    """The plant's outputs of its state: the true values, then the measured ones.

    Parameters
    ----------
    state : sequence of (name, unit, text)
        The four state variables.
    state_deps : callable
        ``state_deps(name)``: the parameters a true value depends on initially.

    Returns
    -------
    tuple of Variable
    """
    return (*(real_output(name, unit, f"True {text}", state_deps(name))
              for name, unit, text in state),
            *(real_output(f"{name}_meas", unit, f"Measured {text}: true value plus Gaussian "
                          f"noise of std sigma_{name} when sensor_noise is on",
                          state_deps(name) + ("sensor_noise", "seed", f"sigma_{name}"))
              for name, unit, text in state))


VARIABLES = (
    real_input("u", "kg/s", "Air mass flow commanded into the air spring, held over the step; "
               "acts after the transport delay L", bound=BOUNDS["u"]),
    real_input("f_d", "N", "External force on the table, positive up, held over the step "
               "(not delayed)", bound=BOUNDS["f_d"]),
    *state_outputs(_STATE, _state_deps),
    real_output("u_act", "kg/s", "Delayed flow acting on the spring now, u(t - L)"),
    real_parameter("L", _P["L"], "s", "Transport delay of the air flow (need not be a "
                   "multiple of the step size)", check=check_nonnegative, bound=BOUNDS["L"]),
    real_parameter("k_m", _P["k_m"], "1/s2", "Stiffness over mass", check=check_nonnegative,
                   bound=BOUNDS["k_m"]),
    real_parameter("c_m", _P["c_m"], "1/s", "Damping over mass", check=check_nonnegative,
                   bound=BOUNDS["c_m"]),
    real_parameter("Ae_m", _P["Ae_m"], "m2/kg", "Effective spring area over mass",
                   check=check_nonnegative, bound=BOUNDS["Ae_m"]),
    real_parameter("k_pz", _P["k_pz"], "Pa/m", "Spring pressure change per displacement",
                   check=check_nonnegative, bound=BOUNDS["k_pz"]),
    real_parameter("g_a", _P["g_a"], "1/s", "Spring-to-tank flow conductance, spring side",
                   check=check_nonnegative, bound=BOUNDS["g_a"]),
    real_parameter("g_b", _P["g_b"], "1/s", "Spring-to-tank flow conductance, tank side",
                   check=check_nonnegative, bound=BOUNDS["g_b"]),
    real_parameter("b_u", _P["b_u"], "Pa/kg", "Spring pressure rise per kilogram of air",
                   check=check_nonnegative, bound=BOUNDS["b_u"]),
    real_parameter("m", _P["m"], "kg", "Equivalent table mass (converts force and impulse to "
                   "acceleration)", check=_check_mass, bound=BOUNDS["m"]),
    *(real_parameter(f"{name}0", _P[f"{name}0"], unit, f"Initial {text}",
                     bound=BOUNDS[f"{name}0"]) for name, unit, text in _STATE),
    Variable("sensor_noise", "Boolean", "parameter", "tunable",
             "Add Gaussian noise to the *_meas outputs (tunable: from the next step on)",
             start=_P["sensor_noise"]),
    Variable("seed", "Integer", "parameter", "fixed",
             "Seed of the sensor-noise generator (xoshiro256** seeded by splitmix64; the same "
             "noise in the Python and the native build)", start=_P["seed"], check=check_seed),
    *(real_parameter(f"sigma_{name}", _P[f"sigma_{name}"], unit,
                     f"Noise standard deviation of {name}_meas (paper Eq. 25); tunable",
                     check=check_nonnegative, variability="tunable", bound=BOUNDS[f"sigma_{name}"])
      for name, unit, _ in _STATE),
    real_parameter("impulse_time", _P["impulse_time"], "s", "Time of the impulse disturbance",
                   bound=BOUNDS["impulse_time"]),
    real_parameter("impulse", _P["impulse"], "N.s",
                   "Impulse of the dropped ball on the table, acting downward (-z); 0 disables. "
                   "Default: 0.138 kg ball from 0.6 m, restitution 0.6", bound=BOUNDS["impulse"]),
)


class PlantSlave(GuardedSlave):
    """FMI glue shared by the plant FMUs: a simulator with ``advance(t_end, u, f_d)``.

    A subclass sets the variable table (with inputs ``u``, ``f_d`` and the outputs
    of the linear plant), builds ``self.simulator`` and ``self.sensors`` in
    :meth:`setup`, and names the simulator's integrated state for the saved state:
    :attr:`CORE_STATE` (key and length) with :meth:`integrated_state` and
    :meth:`restore_integrated_state`. Stepping, the tunable noise settings, the
    saved state's delay line and noise generator, and the published outputs are
    the same for every plant.
    """

    CAN_GET_AND_SET_STATE = True
    #: Key and length of the simulator's integrated state in the saved state.
    CORE_STATE = ("x", 4)
    #: |u| bound [kg/s]: the delay line of a saved state holds values of u.
    U_BOUND = 1.0

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.VARIABLES:
            cls._VR_U, cls._VR_F = cls.VR["u"], cls.VR["f_d"]
            cls._VR_OUT = [cls.VR[n] for n in _OUTPUT_NAMES]

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = self.MODEL_DESCRIPTION
        self.simulator = None
        self.sensors = None

    def step(self, current_time, step_size):
        v = self._v
        try:
            self.simulator.advance(current_time + step_size, v[self._VR_U], v[self._VR_F])
        except ValueError as exc:
            raise StepRefused(str(exc)) from None
        total = self._publish()
        if total - total != 0.0:         # some output is not finite (one sum: O(1) check)
            for vr in self._VR_OUT:
                if not math.isfinite(v[vr]):
                    raise ResultNotFinite(f"{self.VARIABLES[vr].name} = {v[vr]!r} after the step "
                                          f"to t = {current_time + step_size!r} s")

    def on_set(self, names):
        # The tunable noise parameters take effect at the next communication point.
        if self.sensors is not None and any(n == "sensor_noise" or n.startswith("sigma_")
                                            for n in names):
            v, vr = self._v, self.VR
            self.sensors.enabled = bool(v[vr["sensor_noise"]])
            self.sensors.std = np.array([v[vr[f"sigma_{n}"]] for n, _, _ in _STATE])

    def integrated_state(self):
        """The simulator's integrated state, as a list of floats."""
        return self.simulator.x.tolist()

    def restore_integrated_state(self, values):
        """Put :meth:`integrated_state` values back into the simulator."""
        self.simulator.x = np.array(values, dtype=float)

    def core_state(self):
        sim = self.simulator
        times, values = sim.delay_line.state()
        return {"t": sim.t, self.CORE_STATE[0]: self.integrated_state(),
                "impulse_applied": sim.impulse_applied,
                "delay_times": times, "delay_values": values,
                "rng": self.sensors.rng.state}

    def check_core_state(self, state):
        key, length = self.CORE_STATE
        for name in ("t", key, "impulse_applied", "delay_times", "delay_values", "rng"):
            if name not in state:
                raise FmuUsageError(f"fmi2SetFMUstate: the plant state lacks {name}")
        t = check_state_value(state["t"], "finite", "core.t")
        if abs(t - self.time) > time_tolerance(self.time):
            raise FmuUsageError(f"fmi2SetFMUstate: core.t = {t!r} s is not the state's time "
                                f"{self.time!r} s")
        check_state_value(state[key], "finites", f"core.{key}", length)
        check_state_value(state["impulse_applied"], "bool", "core.impulse_applied")
        # The history starts at -inf (the flow before the start); NaN or +inf is no time.
        times = check_state_value(state["delay_times"], "reals", "core.delay_times")
        if any(t != t or t == math.inf for t in times):
            raise FmuUsageError("fmi2SetFMUstate: core.delay_times holds NaN or +inf")
        check_state_value(state["delay_values"], "finites", "core.delay_values", len(times))
        if not times or any(b < a for a, b in zip(times, times[1:])):
            raise FmuUsageError("fmi2SetFMUstate: core.delay_times is not a non-empty, "
                                "non-decreasing list")
        # The history holds the commands of past steps only; a later time would refuse
        # every following step (a command cannot be held before the last one).
        if times[-1] > t + time_tolerance(t):
            raise FmuUsageError(f"fmi2SetFMUstate: core.delay_times holds {times[-1]!r} s, "
                                f"after the state's time {t!r} s")
        for value in state["delay_values"]:
            if abs(value) > self.U_BOUND:
                raise FmuUsageError(f"fmi2SetFMUstate: core.delay_values: {value!r} kg/s is "
                                    f"beyond the bound of u, {self.U_BOUND:g} kg/s")
        problem = NoiseGenerator.state_problem(state["rng"])
        if problem:
            raise FmuUsageError(f"fmi2SetFMUstate: core.rng: {problem}")

    def restore_core_state(self, state):
        sim = self.simulator
        sim.t = float(state["t"])
        self.restore_integrated_state(state[self.CORE_STATE[0]])
        sim.impulse_applied = bool(state["impulse_applied"])
        sim.delay_line.set_state(state["delay_times"], state["delay_values"])
        self.sensors.rng.state = state["rng"]

    def _publish(self):
        x = self.simulator.x
        true = x.tolist()
        # Without noise the measurements are the true state: skip the array round trip.
        measured = self.sensors.measure(x).tolist() if self.sensors.enabled else true
        values = true + measured + [self.simulator.u_act]
        v = self._v
        for vr, value in zip(self._VR_OUT, values):
            v[vr] = value
        return sum(values)


class PneumaticIsolationTable(PlantSlave):
    """Vertical motion of a table on air springs with a delayed flow input (Eq. 1)."""

    VARIABLES = VARIABLES
    MODEL_DESCRIPTION = (
        "Pneumatic isolation table on air springs with a buffer tank: state z, dz, p_a, p_b; "
        "air mass flow u acts after the transport delay L (paper Eq. 1). Integrated exactly "
        "for any communication step size; impulse disturbance and noisy sensors.")
    DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 5.0, "stepSize": 0.005}
    U_BOUND = BOUNDS["u"]

    def setup(self):
        params = self.parameters()
        self.simulator, self.sensors = build_plant({n: params[n] for n in DEFAULT_PARAMETERS},
                                                   t0=self.start_time)
        self._publish()


