"""The pneumatic isolation table: simulators of the linear and the physical model, sensors, FMUs.

The numerical cores are plain Python: the exact simulator of the identified
linear model (:mod:`.simulator`, on the model and discretization of
:mod:`table_model`, which the controller shares), the physical
nonlinear model (:mod:`.nonlinear`: :mod:`.nonlinear.plant`, integrated by
:mod:`.nonlinear.exponential`) and the sensors (:mod:`.sensors`); only
:mod:`.slave` and :mod:`.nonlinear.slave` touch pythonfmu.

The names below are loaded on first use: importing one light module of the
package (:mod:`.noise`, the noise generator the scenarios' impulses are drawn
with) must not load the simulators' scipy.
"""

import importlib

#: The package's names and the module that defines each.
_SOURCES = {
    "DEFAULT_NONLINEAR_PARAMETERS": "nonlinear.plant", "DomainError": "nonlinear.plant",
    "NonlinearParameters": "nonlinear.plant", "NonlinearPlantSimulator": "nonlinear.plant",
    "derive_parameters": "nonlinear.plant",
    "NoisySensors": "sensors",
    "DelayLine": "simulator", "PlantSimulator": "simulator",
}

__all__ = list(_SOURCES)


def __getattr__(name):
    if name not in _SOURCES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_SOURCES[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_SOURCES))
