"""FMI glue of the PneumaticIsolationTableNonlinear FMU: variables and calls into the core.

All numerics live in :mod:`plant_fmu.nonlinear` and :mod:`plant_fmu.sensors`;
this class only maps FMI variables onto them. The interface is the linear
plant's (same inputs, outputs, noise, impulse, delay: one definition in
:mod:`plant_fmu.variables`), with the physical parameters of
``docs/nonlinear_model.md`` in place of the identified coefficients, and the
integrator's tolerance.
"""

from __future__ import annotations

import math

import numpy as np

from fmu_support.fmi_states import FmuUsageError

from ..parameters import NONLINEAR_DEFAULT_PARAMETERS, build_nonlinear_plant
from ..simulator import MAX_STEP, TIME_TOLERANCE
from ..slave import PlantSlave
from ..variables import NONLINEAR_RULES, NONLINEAR_VARIABLES
from .exponential import STEP_CONTROL, OutsideDomain
from .plant import ATOL_SCALE, MAX_TRIES, RHO_ANR, T_ANR

__all__ = ["PneumaticIsolationTableNonlinear"]

_OPENING_SLACK = 1e-9          # [-]: tolerance of a saved valve opening beyond [0, 1]


class PneumaticIsolationTableNonlinear(PlantSlave):
    """The table's physics: air spring, tank, ISO 6358 valves (``docs/nonlinear_model.md``)."""

    VARIABLES = NONLINEAR_VARIABLES
    #: The joint rules of the parameters (plant_fmu/nonlinear/physical.py), applied by setup()
    #: through build_nonlinear_plant and generated into the native build's config.h.
    RULES = NONLINEAR_RULES
    #: The core's constants the native build's C code shares (generated into config.h):
    #: the simulator's, the orifices' reference state, the integrator's tolerances and
    #: step-size control, the saved state's slack.
    NATIVE_CONSTANTS = {"TIME_TOLERANCE": TIME_TOLERANCE, "MAX_STEP": MAX_STEP,
                        "MAX_TRIES": MAX_TRIES, "RHO_ANR": RHO_ANR, "T_ANR": T_ANR,
                        **{f"ATOL_{i}": a for i, a in enumerate(ATOL_SCALE)},
                        **STEP_CONTROL, "OPENING_SLACK": _OPENING_SLACK}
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
