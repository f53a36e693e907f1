"""FMI glue of the PneumaticIsolationTable FMU: variables and calls into the core.

All numerics live in :mod:`plant_fmu.simulator` and :mod:`plant_fmu.sensors`,
the variables in :mod:`plant_fmu.variables`; this class only maps FMI
variables onto them.

Every Real has a physical bound (the README's limits): far beyond anything a
table on air springs can reach, small enough that no output can overflow from
values inside them; a value beyond its bound is refused by name, and a step
that still gives a non-finite output fails by name.
"""

from __future__ import annotations

import math

import numpy as np

from fmu_support.fmi_states import FmuUsageError, ResultNotFinite, StepRefused, time_tolerance
from fmu_support.saved_state import check_state_value
from fmu_support.slave import GuardedSlave

from .noise import NoiseGenerator
from .parameters import DEFAULT_PARAMETERS, build_plant
from .simulator import MAX_PIECE, MAX_STEP, TIME_TOLERANCE
from .variables import LINEAR_VARIABLES, OUTPUT_NAMES, STATE

__all__ = ["PneumaticIsolationTable", "PlantSlave"]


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

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if cls.VARIABLES:
            cls._VR_U, cls._VR_F = cls.VR["u"], cls.VR["f_d"]
            cls._VR_OUT = [cls.VR[n] for n in OUTPUT_NAMES]
            # |u| bound [kg/s]: the delay line of a saved state holds values of u.
            cls.U_BOUND = cls.VARIABLES[cls._VR_U].bound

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
            self.sensors.std = np.array([v[vr[f"sigma_{n}"]] for n, _, _ in STATE])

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

    VARIABLES = LINEAR_VARIABLES
    #: The simulator's constants the native build's C code shares (generated into config.h).
    NATIVE_CONSTANTS = {"TIME_TOLERANCE": TIME_TOLERANCE, "MAX_PIECE": MAX_PIECE,
                        "MAX_STEP": MAX_STEP}
    MODEL_DESCRIPTION = (
        "Pneumatic isolation table on air springs with a buffer tank: state z, dz, p_a, p_b; "
        "air mass flow u acts after the transport delay L (paper Eq. 1). Integrated exactly "
        "for any communication step size; impulse disturbance and noisy sensors.")
    DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 5.0, "stepSize": 0.005}

    def setup(self):
        params = self.parameters()
        self.simulator, self.sensors = build_plant({n: params[n] for n in DEFAULT_PARAMETERS},
                                                   t0=self.start_time)
        self._publish()


