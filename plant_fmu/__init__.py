"""The pneumatic isolation table: model, exact discretization, simulators, FMUs.

The numerical cores are plain Python: the identified linear model
(:mod:`.model`, :mod:`.discretization`, :mod:`.simulator`), the physical
nonlinear model (:mod:`.nonlinear`, integrated by :mod:`.exponential`) and
the sensors (:mod:`.sensors`); only :mod:`.slave` and :mod:`.nonlinear_slave`
touch pythonfmu.
"""

from .discretization import augment_delay, c2d_zoh, delay_steps
from .model import (BALL_DROP_IMPULSE, DEFAULT_COEFFICIENTS, SENSOR_NOISE_STD, TRANSPORT_DELAY,
                    VALVE_FLOW_MINUS, VALVE_FLOW_PLUS, PlantCoefficients, continuous_matrices)
from .nonlinear import (DEFAULT_NONLINEAR_PARAMETERS, DomainError, NonlinearParameters,
                        NonlinearPlantSimulator, derive_parameters)
from .sensors import NoisySensors
from .simulator import DelayLine, PlantSimulator

__all__ = [
    "augment_delay", "c2d_zoh", "delay_steps",
    "BALL_DROP_IMPULSE", "DEFAULT_COEFFICIENTS", "SENSOR_NOISE_STD", "TRANSPORT_DELAY",
    "VALVE_FLOW_MINUS", "VALVE_FLOW_PLUS", "PlantCoefficients", "continuous_matrices",
    "DEFAULT_NONLINEAR_PARAMETERS", "DomainError", "NonlinearParameters",
    "NonlinearPlantSimulator", "derive_parameters",
    "NoisySensors", "DelayLine", "PlantSimulator",
]
