"""Multirate schedule: a base tick (the plant's step) and the controller every ``ratio`` ticks.

Time is always ``start_time + k * T_plant`` for an integer tick ``k``, never a
running sum of step sizes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from table_model.timegrid import whole_multiple

__all__ = ["Schedule"]


def _ratio(a, b, what):
    k = whole_multiple(a, b)
    if not k:
        raise ValueError(f"{what}: {a!r} s is not a positive integer multiple of {b!r} s")
    return k


@dataclass(frozen=True)
class Schedule:
    """When each FMU is stepped.

    Attributes
    ----------
    T_plant : float
        Plant step = base tick [s].
    T_y : float
        Controller step [s], a positive integer multiple of ``T_plant``.
    stop_time : float
        End of the run [s]; ``stop_time - start_time`` is a multiple of ``T_y``.
    start_time : float
        Start of the run [s].
    master_delay : float
        Delay this master adds between the controller's output and the
        plant's input [s], a multiple of ``T_plant`` (0 for the
        controller-first schedule; used to emulate other masters).
    """

    T_plant: float = 0.005
    T_y: float = 0.020
    stop_time: float = 5.0
    start_time: float = 0.0
    master_delay: float = 0.0

    def __post_init__(self):
        for name in ("T_plant", "T_y", "stop_time", "start_time", "master_delay"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} = {getattr(self, name)!r} must be finite")
        if not self.T_plant > 0:
            raise ValueError(f"T_plant = {self.T_plant!r} s must be > 0")
        _ratio(self.T_y, self.T_plant, "T_y")
        _ratio(self.stop_time - self.start_time, self.T_y, "stop_time - start_time")
        if self.master_delay:
            _ratio(self.master_delay, self.T_plant, "master_delay")

    @property
    def ratio(self):
        """Plant steps per controller step."""
        return _ratio(self.T_y, self.T_plant, "T_y")

    @property
    def n_ticks(self):
        """Number of plant steps in the run."""
        return self.ratio * _ratio(self.stop_time - self.start_time, self.T_y, "stop_time")

    @property
    def master_delay_ticks(self):
        """The added delay in plant steps."""
        return round(self.master_delay / self.T_plant)

    def time(self, k):
        """Time of tick ``k`` [s]."""
        return self.start_time + k * self.T_plant

    def output_index(self, k, n_outputs):
        """Which of the controller's ``n_outputs`` feeds the plant in tick ``k`` (0-based).

        The outputs sample the controller period on a grid of ``T_y / n_outputs``.
        """
        return ((k % self.ratio) * n_outputs) // self.ratio
