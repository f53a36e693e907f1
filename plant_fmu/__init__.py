"""The pneumatic isolation table: model, exact discretization, simulator, FMU.

The numerical core (:mod:`.model`, :mod:`.discretization`, :mod:`.simulator`,
:mod:`.sensors`) is plain Python; only :mod:`.slave` touches pythonfmu.
"""

from .discretization import augment_delay, c2d_zoh, delay_steps
from .model import (BALL_DROP_IMPULSE, DEFAULT_COEFFICIENTS, SENSOR_NOISE_STD, TRANSPORT_DELAY,
                    VALVE_FLOW_MINUS, VALVE_FLOW_PLUS, PlantCoefficients, continuous_matrices)
from .sensors import NoisySensors
from .simulator import DelayLine, PlantSimulator

__all__ = [
    "augment_delay", "c2d_zoh", "delay_steps",
    "BALL_DROP_IMPULSE", "DEFAULT_COEFFICIENTS", "SENSOR_NOISE_STD", "TRANSPORT_DELAY",
    "VALVE_FLOW_MINUS", "VALVE_FLOW_PLUS", "PlantCoefficients", "continuous_matrices",
    "NoisySensors", "DelayLine", "PlantSimulator",
]
