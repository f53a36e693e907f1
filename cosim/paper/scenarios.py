"""The paper's scenarios (its figures and tables), declared as data.

A :class:`Scenario` is a list of :class:`Case` objects (one curve each: rates,
parameters of both FMUs, or an open-loop input) and a number of repeated
runs with different noise seeds. Nothing here runs anything: see
:mod:`cosim.paper.runner`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from controller_fmu.weights import paper_weights
from cosim.host.schedule import Schedule
from cosim.paper.disturbance import FIXED, Disturbance
from table_model.model import VALVE_FLOW_PLUS

__all__ = ["Pulse", "Case", "Scenario", "SCENARIOS", "weights", "EXPERIMENT_THRESHOLD"]

#: Branch threshold of the experiments (Sec. 6.3).
EXPERIMENT_THRESHOLD = -1.5e5


def weights(equation):
    """Controller parameters ``q[1]..q[20]`` from the paper's Eq. 17, 21, 27 or 28."""
    return {f"q[{j}]": v for j, v in enumerate(paper_weights(equation, 16), start=1)}


@dataclass(frozen=True)
class Pulse:
    """Open-loop flow: ``level`` [kg/s] over ``[start, start + duration)`` [s], else 0."""

    start: float
    duration: float
    level: float = VALVE_FLOW_PLUS

    def __call__(self, t):
        eps = 1e-9
        return self.level if self.start - eps <= t < self.start + self.duration - eps else 0.0


@dataclass(frozen=True)
class Case:
    """One curve of a scenario.

    Attributes
    ----------
    key : str
        File-name key of the case (``<key>.csv``).
    label : str
        Legend text, saying which method.
    schedule : Schedule
        Rates and horizon.
    plant : dict
        Plant parameters by name.
    controller : dict or None
        Controller parameters by name; None for an open-loop case.
    open_loop : Pulse or None
        The plant's input when there is no controller.
    """

    key: str
    label: str
    schedule: Schedule
    plant: dict = field(default_factory=dict)
    controller: dict | None = None
    open_loop: Pulse | None = None

    def __post_init__(self):
        if (self.controller is None) == (self.open_loop is None):
            raise ValueError(f"case {self.key}: give a controller or an open-loop input")


@dataclass(frozen=True)
class Scenario:
    """A paper figure or table, as runs to make.

    Attributes
    ----------
    name : str
        CLI name.
    paper : str
        The figures or tables it reproduces.
    summary : str
        One line for ``python -m cosim list``.
    cases : tuple of Case
    runs : int
        Repetitions of every case with noise seeds ``seed + 1 ... seed + runs``.
    disturbance : Disturbance
        How each run's impulse is chosen from its seed: the paper's fixed
        impulse (the cases' ``impulse`` and ``impulse_time``) for every figure
        and table; ``cosim run --disturbance uniform`` and the studies draw it.
    """

    name: str
    paper: str
    summary: str
    cases: tuple
    runs: int = 1
    disturbance: Disturbance = FIXED


_IMPULSE = Schedule(T_plant=0.005, T_y=0.020, stop_time=5.0)
_FAST = Schedule(T_plant=0.005, T_y=0.005, stop_time=5.0)
_NO_BALL = {"impulse": 0.0}

# The controller parameters of each law: its method code (controller_fmu.variables: 1
# CONVENTIONAL, 2 GRADIENT, 3 EXACT, written as numbers because that module brings scipy,
# which the command line does not load to list the scenarios), rates and weights.
PROPOSED_SETTINGS = {"method": 2, "T_y": 0.020, "T_u": 0.005, **weights(21)}
EXACT_SETTINGS = {**PROPOSED_SETTINGS, "method": 3}
CONVENTIONAL_20_SETTINGS = {"method": 1, "T_y": 0.020, "T_u": 0.020, **weights(17)}
CONVENTIONAL_5_SETTINGS = {"method": 1, "T_y": 0.005, "T_u": 0.005, **weights(21)}
_EXPERIMENT = {"kalman": True, "dV_threshold": EXPERIMENT_THRESHOLD}
PROPOSED_EXPERIMENT_SETTINGS = {**PROPOSED_SETTINGS, **weights(28), **_EXPERIMENT}
CONVENTIONAL_EXPERIMENT_SETTINGS = {**CONVENTIONAL_20_SETTINGS, **weights(27), **_EXPERIMENT}
_NOISY = {"sensor_noise": True}

SCENARIOS = {s.name: s for s in (
    Scenario(
        "pulse", "Fig. 6, 7",
        "open loop: one G1+ pulse lasting one input period, 5 ms and 20 ms",
        (Case("pulse_5ms", "G1+ for 5 ms", Schedule(stop_time=6.0), _NO_BALL,
              open_loop=Pulse(0.1, 0.005)),
         Case("pulse_20ms", "G1+ for 20 ms", Schedule(stop_time=6.0), _NO_BALL,
              open_loop=Pulse(0.1, 0.020)))),
    Scenario(
        "single-rate", "Fig. 8, 9",
        "conventional law at T_s = 5 ms (Eq. 21, d = 4) and 20 ms (Eq. 17, d = 1), "
        "discrete and continuous actuator, impulse at 1 s",
        (Case("conventional_5ms_discrete", "discrete actuator, 5 ms", _FAST,
              controller=CONVENTIONAL_5_SETTINGS),
         Case("conventional_5ms_continuous", "continuous actuator, 5 ms", _FAST,
              controller={**CONVENTIONAL_5_SETTINGS, "continuous_actuator": True}),
         Case("conventional_20ms_discrete", "discrete actuator, 20 ms", _IMPULSE,
              controller=CONVENTIONAL_20_SETTINGS),
         Case("conventional_20ms_continuous", "continuous actuator, 20 ms", _IMPULSE,
              controller={**CONVENTIONAL_20_SETTINGS, "continuous_actuator": True}))),
    Scenario(
        "impulse", "Fig. 13",
        "impulse at 1 s: proposed multirate MPC (T_y 20 ms, T_u 5 ms, Eq. 21) vs the "
        "conventional law (20 ms, Eq. 17), plus the exact MPC; no noise",
        (Case("proposed", "proposed (gradient MPC, T_y 20 ms, T_u 5 ms)", _IMPULSE,
              controller=PROPOSED_SETTINGS),
         Case("conventional", "conventional (T_s 20 ms)", _IMPULSE,
              controller=CONVENTIONAL_20_SETTINGS),
         Case("exact", "exact MPC (T_y 20 ms, T_u 5 ms)", _IMPULSE, controller=EXACT_SETTINGS))),
    Scenario(
        "kalman", "Fig. 16",
        "sensor noise on, Kalman filter on (proposed method, experiment settings Eq. 28): "
        "measured, estimated and true states",
        (Case("proposed_kalman", "proposed with Kalman filter", _IMPULSE, _NOISY,
              controller=PROPOSED_EXPERIMENT_SETTINGS),)),
    Scenario(
        "experiment", "Tab. 1, 2, Fig. 17-19",
        "10 runs with different noise seeds, Kalman on, Eq. 27 and 28, threshold -1.5e5",
        (Case("proposed", "proposed (Eq. 28)", _IMPULSE, _NOISY,
              controller=PROPOSED_EXPERIMENT_SETTINGS),
         Case("conventional", "conventional (Eq. 27)", _IMPULSE, _NOISY,
              controller=CONVENTIONAL_EXPERIMENT_SETTINGS)),
        runs=10),
)}
