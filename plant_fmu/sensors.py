"""Sensor model: the true state plus white Gaussian noise (the paper's Eq. 25)."""

from __future__ import annotations

import numpy as np

from table_model.model import SENSOR_NOISE_STD

__all__ = ["NoisySensors"]


class NoisySensors:
    """Measure the state with independent Gaussian noise on each channel.

    Parameters
    ----------
    std : array_like, shape (4,)
        Noise standard deviations [m, m/s, Pa, Pa]; defaults to the square
        roots of the paper's R_e (Eq. 25).
    rng : plant_fmu.noise.NoiseGenerator
        Source of the noise: the project's generator (the same numbers in
        the Python and the native C build), or anything with a
        ``standard_normal(n)`` method (e.g. a numpy Generator).
    enabled : bool
        If False, :meth:`measure` returns the true state and draws nothing.
    """

    def __init__(self, std=SENSOR_NOISE_STD, rng=None, enabled=True):
        std = np.array(std, dtype=float).reshape(-1)
        if std.shape != (4,) or not np.all(np.isfinite(std)) or np.any(std < 0):
            raise ValueError(f"sensor noise std must be 4 finite numbers >= 0, got {std!r}")
        if enabled and rng is None:
            raise ValueError("noisy sensors need a noise generator (rng), e.g. "
                             "plant_fmu.noise.NoiseGenerator(seed)")
        self.std = std
        self.rng = rng
        self.enabled = bool(enabled)

    def measure(self, x):
        """One measurement of state ``x`` (draws 4 normals when enabled).

        The normals come in pairs: ``(z, dz)`` then ``(p_a, p_b)`` (see
        :mod:`plant_fmu.noise`).

        Parameters
        ----------
        x : array_like, shape (4,)
            True state [m, m/s, Pa, Pa].

        Returns
        -------
        ndarray, shape (4,)
        """
        x = np.asarray(x, dtype=float)
        if not self.enabled:
            return x.copy()
        return x + self.std * self.rng.standard_normal(4)
