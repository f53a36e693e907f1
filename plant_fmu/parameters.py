"""The plant's parameters by their FMU names, and the plant built from them.

The FMU and the in-process co-simulation both build the plant here, so a
parameter dict means the same thing to both.
"""

from __future__ import annotations

from .model import BALL_DROP_IMPULSE, DEFAULT_COEFFICIENTS, SENSOR_NOISE_STD, TRANSPORT_DELAY
from .model import PlantCoefficients
from .noise import NoiseGenerator
from .sensors import NoisySensors
from .simulator import PlantSimulator

__all__ = ["DEFAULT_PARAMETERS", "build_plant", "check_names"]

#: Every parameter of the plant with its default (units in the FMU's README).
DEFAULT_PARAMETERS = {
    "L": TRANSPORT_DELAY,
    **DEFAULT_COEFFICIENTS.as_dict(),
    "z0": 0.0, "dz0": 0.0, "p_a0": 0.0, "p_b0": 0.0,
    "sensor_noise": False,
    "seed": 0,
    **dict(zip(("sigma_z", "sigma_dz", "sigma_p_a", "sigma_p_b"), SENSOR_NOISE_STD)),
    "impulse_time": 1.0,
    "impulse": BALL_DROP_IMPULSE,
}


def check_names(params, defaults, what):
    """Raise KeyError naming the first unknown parameter, with the known ones."""
    for name in params:
        if name not in defaults:
            raise KeyError(f"{what} has no parameter {name!r}; known: {', '.join(defaults)}")


def build_plant(params=None, t0=0.0):
    """Simulator and sensors from FMU-style parameters.

    Parameters
    ----------
    params : dict, optional
        Any subset of :data:`DEFAULT_PARAMETERS`.
    t0 : float
        Start time [s].

    Returns
    -------
    simulator : PlantSimulator
    sensors : NoisySensors
        With a generator seeded by ``seed``.
    """
    params = dict(params or {})
    check_names(params, DEFAULT_PARAMETERS, "the plant")
    v = {**DEFAULT_PARAMETERS, **params}
    coeffs = PlantCoefficients(**{name: v[name] for name in PlantCoefficients.__dataclass_fields__})
    simulator = PlantSimulator(coeffs, L=v["L"], impulse_time=v["impulse_time"],
                               impulse=v["impulse"], x0=[v["z0"], v["dz0"], v["p_a0"], v["p_b0"]],
                               t0=t0)
    sensors = NoisySensors(std=[v["sigma_z"], v["sigma_dz"], v["sigma_p_a"], v["sigma_p_b"]],
                           rng=NoiseGenerator(int(v["seed"])),
                           enabled=bool(v["sensor_noise"]))
    return simulator, sensors
