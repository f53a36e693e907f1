"""The ball's impulse as a distribution over seeds, not one sample.

Both laws end every run at rest on a lattice of positions set by the net air
the valves delivered (``docs/studies.md``, "The disturbance"), and which lattice
point a transient reaches depends on borderline valve decisions: on the
impulse's size and on where it falls between two 20 ms measurements as much as
on the model. With one fixed impulse, the seeds of a study vary only the sensor
noise, and where the noise is off (or too small to move a decision) every seed
is the same run.

A :class:`Disturbance` turns a run's fixed impulse (the plant parameters
``impulse`` [N s] and ``impulse_time`` [s]) into a draw per seed:

``"fixed"``
    The case's values: the paper's experiment (J = 0.757 N s at 1 s).
``"uniform"``
    ``impulse`` uniform in ``[J (1 - spread), J (1 + spread)]`` and
    ``impulse_time`` uniform in ``[t, t + window)``, with ``J`` and ``t`` the
    run's fixed values. The defaults: ``spread = 0.2`` (a choice, for a ball
    dropped by hand: J scales with ``sqrt(h) (1 + e)``, and 20 % is a height
    of 600 mm -36 % ... +44 %, or a restitution of 0.6 +- 0.3), ``window`` = the controller's period T_y
    (20 ms): the ball does not know the controller's clock, so its phase in the
    measurement grid is uniform over one period.

The draw depends on the seed only: every method and every grid cell of a
study sees the same impulse for the same seed, so the paired differences
compare the laws on the same disturbance. It uses the plant's own specified
generator (:class:`plant_fmu.noise.NoiseGenerator`: xoshiro256** seeded by
splitmix64) on its own stream, seed ``seed ^ STREAM``: two uniforms ``u1, u2``
in that order, ``impulse = lo + (hi - lo) u1``, ``impulse_time = t_lo +
(t_hi - t_lo) u2``. The sensor noise of the same seed is untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plant_fmu.noise import NoiseGenerator

__all__ = ["Disturbance", "DisturbanceError", "DISTRIBUTIONS", "FIXED", "UNIFORM", "STREAM",
           "IMPULSE_SPREAD", "draw_uniform"]

#: The distributions by name.
DISTRIBUTIONS = ("fixed", "uniform")
#: Default half-width of the impulse's range, relative to its fixed value [-].
IMPULSE_SPREAD = 0.2
#: Mixed into the seed so that the disturbance's stream is not the sensor noise's.
STREAM = 0x5DEECE66D0B5EED5


class DisturbanceError(ValueError):
    """A disturbance that cannot be drawn; its text is one line naming what is wrong."""


def draw_uniform(seed):
    """The two uniforms of seed ``seed``'s disturbance, in [0, 1) (module docs).

    Parameters
    ----------
    seed : int
        The run's noise seed (``0 ... 2**64 - 1``).

    Returns
    -------
    u1, u2 : float
        ``u1`` places the impulse in its range, ``u2`` its time.
    """
    rng = NoiseGenerator(int(seed) ^ STREAM)
    return rng.uniform(), rng.uniform()


@dataclass(frozen=True)
class Disturbance:
    """How a run's impulse is chosen from its seed (see the module docs).

    Attributes
    ----------
    distribution : {"fixed", "uniform"}
    impulse_spread : float
        Half-width of the impulse's range relative to the fixed value [-];
        ``0 <= impulse_spread <= 1`` (a larger one would reach negative impulses).
    impulse_window : float or None
        Length of the impulse time's range [s]; None: the controller's period
        ``T_y`` of the run's schedule.
    """

    distribution: str = "uniform"
    impulse_spread: float = IMPULSE_SPREAD
    impulse_window: float | None = None

    def __post_init__(self):
        where = "disturbance"
        if self.distribution not in DISTRIBUTIONS:
            raise DisturbanceError(f"{where}: distribution {self.distribution!r} does not exist; "
                                   f"distributions: {', '.join(DISTRIBUTIONS)}")
        spread = self.impulse_spread
        if isinstance(spread, bool) or not isinstance(spread, (int, float)) or not math.isfinite(
                spread):
            raise DisturbanceError(f"{where}: impulse_spread = {spread!r}: expected a number in "
                                   f"[0, 1]")
        if spread < 0:
            raise DisturbanceError(f"{where}: impulse_spread = {spread!r} makes the impulse's "
                                   f"range empty (its low end above its high end); expected 0 "
                                   f"... 1")
        if spread > 1:
            raise DisturbanceError(f"{where}: impulse_spread = {spread!r} reaches negative "
                                   f"impulses (J (1 - {spread!r}) < 0); expected 0 ... 1")
        window = self.impulse_window
        if window is not None and (isinstance(window, bool) or not isinstance(window, (int, float))
                                   or not math.isfinite(window) or window < 0):
            raise DisturbanceError(f"{where}: impulse_window = {window!r}: expected a duration "
                                   f">= 0 s (or none: the controller's period)")

    @property
    def random(self):
        """Whether the impulse depends on the seed."""
        return self.distribution != "fixed"

    def ranges(self, impulse, impulse_time, T_y):
        """The impulse's and its time's ranges around the fixed values.

        Parameters
        ----------
        impulse : float
            The run's fixed impulse J [N s].
        impulse_time : float
            The run's fixed impulse time [s].
        T_y : float
            The controller's period [s] (the default window).

        Returns
        -------
        (lo, hi), (t_lo, t_hi) : tuple of float
            [N s] and [s]; both the fixed value twice for ``"fixed"``.
        """
        if not self.random:
            return (impulse, impulse), (impulse_time, impulse_time)
        window = T_y if self.impulse_window is None else self.impulse_window
        lo, hi = sorted((impulse * (1 - self.impulse_spread), impulse * (1 + self.impulse_spread)))
        return (lo, hi), (impulse_time, impulse_time + window)

    def check(self, impulse, impulse_time, T_y, start_time, stop_time, where="disturbance"):
        """Refuse ranges a run cannot have: an impulse time outside ``[start, stop)``.

        Parameters
        ----------
        impulse, impulse_time, T_y : float
            As in :meth:`ranges`.
        start_time, stop_time : float
            The run's span [s].
        where : str
            What to name in the error.

        Raises
        ------
        DisturbanceError
            In one line, naming the range and the run's span.
        """
        if impulse == 0:
            return                      # no ball: its time means nothing
        _, (t_lo, t_hi) = self.ranges(impulse, impulse_time, T_y)
        # [t_lo, t_hi) is half-open: a draw never reaches t_hi.
        if not start_time <= t_lo < stop_time or t_hi > stop_time:
            span = f"[{t_lo:g}, {t_hi:g}) s" if t_hi > t_lo else f"{t_lo:g} s"
            raise DisturbanceError(f"{where}: the impulse time {span} lies outside the run "
                                   f"({start_time:g} ... {stop_time:g} s)")

    def draw(self, seed, impulse, impulse_time, T_y):
        """The impulse and its time of seed ``seed``.

        Parameters
        ----------
        seed : int
            The run's noise seed.
        impulse, impulse_time, T_y : float
            As in :meth:`ranges`.

        Returns
        -------
        impulse, impulse_time : float
            [N s], [s]: the fixed values for ``"fixed"``.
        """
        if not self.random:
            return float(impulse), float(impulse_time)
        (lo, hi), (t_lo, t_hi) = self.ranges(impulse, impulse_time, T_y)
        u1, u2 = draw_uniform(seed)
        return lo + (hi - lo) * u1, t_lo + (t_hi - t_lo) * u2

    def as_dict(self):
        """JSON-able: what a store or a provenance records."""
        return {"distribution": self.distribution, "impulse_spread": self.impulse_spread,
                "impulse_window": self.impulse_window}


#: The paper's experiment: the impulse of the case, every seed.
FIXED = Disturbance("fixed")
#: The studies' default: +-20 % in size, uniform over one controller period in time.
UNIFORM = Disturbance("uniform")
