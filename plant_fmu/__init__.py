"""The pneumatic isolation table: simulators of the linear and the physical model, sensors, FMUs.

The numerical cores are plain Python: the exact simulator of the identified
linear model (:mod:`.simulator`, on the model and discretization of
:mod:`table_model`, which the controller shares), the physical
nonlinear model (:mod:`.nonlinear`, integrated by :mod:`.exponential`) and
the sensors (:mod:`.sensors`); only :mod:`.slave` and :mod:`.nonlinear_slave`
touch pythonfmu.
"""

from .nonlinear import (DEFAULT_NONLINEAR_PARAMETERS, DomainError, NonlinearParameters,
                        NonlinearPlantSimulator, derive_parameters)
from .sensors import NoisySensors
from .simulator import DelayLine, PlantSimulator

__all__ = [
    "DEFAULT_NONLINEAR_PARAMETERS", "DomainError", "NonlinearParameters",
    "NonlinearPlantSimulator", "derive_parameters",
    "NoisySensors", "DelayLine", "PlantSimulator",
]
