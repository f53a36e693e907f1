"""FMI glue of the PneumaticIsolationTableNonlinear FMU: variables and calls into the core.

All numerics live in :mod:`plant_fmu.nonlinear` and :mod:`plant_fmu.sensors`;
this class only maps FMI variables onto them. The interface is the linear
plant's (same inputs, outputs, noise, impulse, delay), with the physical
parameters of ``docs/nonlinear_model.md`` in place of the identified
coefficients, and the integrator's tolerance.
"""

from __future__ import annotations

import math

import numpy as np

from fmu_support.slave import FmuUsageError
from fmu_support.variables import (Variable, check_nonnegative, real_input, real_output,
                                   real_parameter)

from .model import BALL_DROP_IMPULSE, SENSOR_NOISE_STD, TRANSPORT_DELAY
from .exponential import OutsideDomain
from .nonlinear import DEFAULT_NONLINEAR_PARAMETERS
from .parameters import NONLINEAR_DEFAULT_PARAMETERS, build_nonlinear_plant
from .simulator import MAX_STEP
from .slave import IMPULSE_DEPS, STATE_BOUND, PlantSlave, check_seed, state_outputs

__all__ = ["PneumaticIsolationTableNonlinear"]

_N = DEFAULT_NONLINEAR_PARAMETERS

_STATE = (("z", "m", "table displacement, positive up"),
          ("dz", "m/s", "table velocity"),
          ("p_a", "Pa", "air-spring pressure deviation from the equilibrium pressure P0"),
          ("p_b", "Pa", "buffer-tank pressure deviation from the equilibrium pressure P0"))

#: The physical parameters: (name, unit, description); checked by NonlinearParameters.
_PHYSICAL = (
    ("m", "kg", "Table mass"),
    ("k", "N/m", "Mechanical stiffness"),
    ("c", "N.s/m", "Mechanical damping"),
    ("A_e", "m2", "Effective area of the air spring"),
    ("V_a0", "m3", "Air-spring volume at the equilibrium (z = 0)"),
    ("V_b", "m3", "Buffer-tank volume"),
    ("n_poly", "1", "Polytropic exponent of the air, in [1, 1.67]"),
    ("T", "K", "Air temperature"),
    ("R", "J/(kg.K)", "Specific gas constant of air"),
    ("P_atm", "Pa", "Atmospheric pressure"),
    ("g", "m/s2", "Gravitational acceleration"),
    ("P_s", "Pa", "Supply pressure, absolute; above the equilibrium pressure"),
    ("C_sup", "m3/(s.Pa)", "ISO 6358 sonic conductance of the supply valve"),
    ("C_exh", "m3/(s.Pa)", "ISO 6358 sonic conductance of the exhaust valve"),
    ("C_ab", "m3/(s.Pa)", "ISO 6358 sonic conductance of the spring-tank orifice"),
    ("b", "1", "Critical pressure ratio of the orifices, in (0, 1)"),
    ("r_lam", "1", "Pressure ratio above which an orifice is laminar, in (b, 1)"),
    ("G_plus", "kg/s", "Command that opens the supply valve fully (its flow at P0)"),
    ("G_minus", "kg/s", "Command that opens the exhaust valve fully (its flow at P0), < 0"),
    ("tau_v", "s", "Valve opening/closing time constant (0: instantaneous)"),
)
_OPENING_SLACK = 1e-9          # [-]: tolerance of a saved valve opening beyond [0, 1]
_ALL_PHYSICAL = tuple(name for name, _, _ in _PHYSICAL)

#: |value| <= bound of the physical parameters, in their units: far beyond any table on air
#: springs, so that an absurd value is refused by name when it is set. The physical ranges
#: (> 0, n_poly in [1, 1.67], P_s above P0, ...) are checked when initialization mode is
#: left, where the parameters are known together (NonlinearParameters).
_PHYSICAL_BOUND = {"m": 1e6, "k": 1e12, "c": 1e12, "A_e": 1e3, "V_a0": 1e3, "V_b": 1e3,
                   "n_poly": 10.0, "T": 1e4, "R": 1e5, "P_atm": 1e8, "g": 1e3, "P_s": 1e9,
                   "C_sup": 1.0, "C_exh": 1.0, "C_ab": 1.0, "b": 1.0, "r_lam": 1.0,
                   "G_plus": 1.0, "G_minus": 1.0, "tau_v": 10.0}
assert set(_PHYSICAL_BOUND) == set(_ALL_PHYSICAL)

BOUNDS = {"u": 1.0, "f_d": 1e6, "L": 10.0, "impulse_time": 1e9, "impulse": 1e3,
          "tolerance": 1e-2, **_PHYSICAL_BOUND,
          **{f"{name}0": b for name, b in STATE_BOUND.items()},
          **{f"sigma_{name}": b for name, b in STATE_BOUND.items()}}


def _state_deps(name):
    # p_a is published from the spring's air mass, which z0 sets with p_a0 (the volume):
    # z0 changes the initial p_a by round-off, so it is a dependency.
    return (f"{name}0", "L", "tolerance") + _ALL_PHYSICAL + (
        IMPULSE_DEPS if name == "dz" else ("z0",) if name == "p_a" else ())


def _check_tolerance(value):
    return None if 0 < value <= 1e-2 else "must be in (0, 0.01]"


VARIABLES = (
    real_input("u", "kg/s", "Commanded air mass flow, held over the step: its sign chooses the "
               "valve, u / G_plus or u / G_minus its opening (clipped to [0, 1]); acts after "
               "the transport delay L", bound=BOUNDS["u"]),
    real_input("f_d", "N", "External force on the table, positive up, held over the step "
               "(not delayed)", bound=BOUNDS["f_d"]),
    *state_outputs(_STATE, _state_deps),
    real_output("u_act", "kg/s", "Delayed command acting on the valves now, u(t - L)"),
    real_parameter("L", TRANSPORT_DELAY, "s", "Transport delay of the command",
                   check=check_nonnegative, bound=BOUNDS["L"]),
    *(real_parameter(name, getattr(_N, name), unit, f"{text} (default derived from the "
                     f"identified linear model)", bound=BOUNDS[name])
      for name, unit, text in _PHYSICAL),
    real_parameter("tolerance", 1e-6, "1", "Relative tolerance of the adaptive integrator "
                   "(exponential Rosenbrock exprb32)", check=_check_tolerance,
                   bound=BOUNDS["tolerance"]),
    *(real_parameter(f"{name}0", 0.0, unit, f"Initial {text}", bound=BOUNDS[f"{name}0"])
      for name, unit, text in _STATE),
    Variable("sensor_noise", "Boolean", "parameter", "tunable",
             "Add Gaussian noise to the *_meas outputs (tunable: from the next step on)",
             start=False),
    Variable("seed", "Integer", "parameter", "fixed",
             "Seed of the sensor-noise generator (the linear plant's generator)", start=0,
             check=check_seed),
    *(real_parameter(f"sigma_{name}", std, unit,
                     f"Noise standard deviation of {name}_meas (paper Eq. 25); tunable",
                     check=check_nonnegative, variability="tunable", bound=BOUNDS[f"sigma_{name}"])
      for (name, unit, _), std in zip(_STATE, SENSOR_NOISE_STD)),
    real_parameter("impulse_time", 1.0, "s", "Time of the impulse disturbance",
                   bound=BOUNDS["impulse_time"]),
    real_parameter("impulse", BALL_DROP_IMPULSE, "N.s",
                   "Impulse of the dropped ball on the table, acting downward (-z); 0 disables",
                   check=check_nonnegative, bound=BOUNDS["impulse"]),
)


class PneumaticIsolationTableNonlinear(PlantSlave):
    """The table's physics: air spring, tank, ISO 6358 valves (``docs/nonlinear_model.md``)."""

    VARIABLES = VARIABLES
    MODEL_DESCRIPTION = (
        "Nonlinear pneumatic isolation table: table mass on an air spring whose volume changes "
        "with z, a buffer tank behind an orifice, polytropic air, ISO 6358 supply and exhaust "
        "valves with a time constant, command delay L. Linearized at the equilibrium it is the "
        "identified linear plant. Adaptive exponential Rosenbrock integration (exprb32, exact on "
        "the linear part) with a tolerance.")
    DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 5.0, "stepSize": 0.005}
    #: The integrated deviations from the equilibrium (see plant_fmu.nonlinear) and the
    #: integrator's proposed next step: a restored state repeats the run bit for bit.
    CORE_STATE = ("y", 7)
    U_BOUND = BOUNDS["u"]

    def setup(self):
        v = self.parameters()
        self.simulator, self.sensors = build_nonlinear_plant(
            {name: v[name] for name in NONLINEAR_DEFAULT_PARAMETERS}, t0=self.start_time)
        self._publish()

    def integrated_state(self):
        return self.simulator._y.tolist() + [self.simulator._h]

    def check_core_state(self, state):
        super().check_core_state(state)
        h = state["y"][6]
        if not 0.0 < h <= MAX_STEP:
            raise FmuUsageError(f"fmi2SetFMUstate: core.y[6], the integrator's next step, must "
                                f"be in (0, {MAX_STEP:g}] s, got {h!r}")
        try:
            pressures = self.simulator._physics.pressure_deviations(state["y"][:6])
        except OutsideDomain as exc:
            raise FmuUsageError(f"fmi2SetFMUstate: core.y is outside the physical domain: "
                                f"{exc}") from None
        except OverflowError:
            pressures = (math.inf,)               # an air mass too large for a float pressure
        if not all(math.isfinite(p) for p in pressures):
            raise FmuUsageError(f"fmi2SetFMUstate: core.y gives a pressure beyond the largest "
                                f"float (state deviation {state['y'][:6]})")
        # The openings relax towards commands in [0, 1] and cannot leave it; the slack is
        # far above the integrator's round-off.
        for j, name in ((4, "v_sup"), (5, "v_exh")):
            if not -_OPENING_SLACK <= state["y"][j] <= 1.0 + _OPENING_SLACK:
                raise FmuUsageError(f"fmi2SetFMUstate: core.y[{j}], the valve opening {name}, "
                                    f"must be in [0, 1], got {state['y'][j]!r}")

    def restore_integrated_state(self, values):
        sim = self.simulator
        sim._y = np.array(values[:6], dtype=float)
        sim._h = float(values[6])
        sim.x = sim._deviations(sim._y)
