"""Declarative FMI 2.0 variable specifications with units and descriptions.

A slave lists its interface once as a tuple of :class:`Variable`; the value
references, the modelDescription.xml, the setters' checks and the saved state
are all derived from that table.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from typing import Callable, Optional

__all__ = ["Variable", "UNIT_DEFINITIONS", "real_parameter", "real_input", "real_output",
           "check_finite", "check_nonnegative", "check_positive"]

#: SI base-unit exponents of every unit a slave may use (FMI 2.0 Sec. 2.2.2).
UNIT_DEFINITIONS = {
    "1": {},
    "s": {"s": 1},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "kg": {"kg": 1},
    "kg/s": {"kg": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.s": {"kg": 1, "m": 1, "s": -1},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "1/s": {"s": -1},
    "1/s2": {"s": -2},
    "m2/kg": {"kg": -1, "m": 2},
    "Pa/m": {"kg": 1, "m": -2, "s": -2},
    "Pa/kg": {"m": -1, "s": -2},
    "m2": {"m": 2},
    "m2/s2": {"m": 2, "s": -2},
    "m/s2": {"m": 1, "s": -2},
    "Pa2": {"kg": 2, "m": -2, "s": -4},
    "s/kg": {"kg": -1, "s": 1},
    "s2/kg2": {"kg": -2, "s": 2},
    # the nonlinear plant's physical parameters
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "m3": {"m": 3},
    "K": {"K": 1},
    "J/(kg.K)": {"m": 2, "s": -2, "K": -1},
    "m3/(s.Pa)": {"kg": -1, "m": 4, "s": 1},
}

Check = Callable[[object], Optional[str]]

_FLOAT_MAX = sys.float_info.max


def check_finite(value):
    """Return an error text unless ``value`` is a finite number."""
    if not math.isfinite(value):
        return "must be finite"
    return None


def check_nonnegative(value):
    """Return an error text unless ``value`` is finite and >= 0."""
    if not (math.isfinite(value) and value >= 0):
        return "must be finite and >= 0"
    return None


def check_positive(value):
    """Return an error text unless ``value`` is finite and > 0."""
    if not (math.isfinite(value) and value > 0):
        return "must be finite and > 0"
    return None


@dataclass(frozen=True)
class Variable:
    """One FMI 2.0 scalar variable.

    Attributes
    ----------
    name : str
        Variable name; array elements are written ``U[1]``.
    type : {"Real", "Integer", "Boolean"}
        FMI base type.
    causality : {"parameter", "input", "output", "local"}
        FMI causality.
    variability : {"fixed", "tunable", "continuous", "discrete", "constant"}
        FMI variability.
    description : str
        Text shown by importing tools; say what it is and where it comes from.
    unit : str or None
        Unit of a Real, a key of :data:`UNIT_DEFINITIONS`.
    start : float, int or bool, optional
        Start value; required for parameters and inputs.
    check : callable, optional
        ``check(value) -> None or error text``, applied when the variable is set.
    allow_nonfinite : bool
        Whether a Real input accepts NaN or infinity (the slave handles it in
        ``do_step``). Ignored for other types.
    initial_dependencies : tuple of str
        For outputs: the parameters whose values determine the output's value
        at the end of initialization (``ModelStructure/InitialUnknowns``).
    bound : float or None
        For Reals: the physical bound, ``|value| <= bound`` in ``unit``. A value
        beyond it is refused by name (it would overflow the outputs), and it is
        written as ``min``/``max`` into modelDescription.xml. For a Real input
        with ``allow_nonfinite`` the value is accepted and the slave treats it
        like a non-finite one (and no min/max is declared). None: finite only.
    """

    name: str
    type: str
    causality: str
    variability: str
    description: str
    unit: Optional[str] = None
    start: object = None
    check: Optional[Check] = None
    allow_nonfinite: bool = False
    initial_dependencies: tuple = field(default=())
    bound: Optional[float] = None

    def __post_init__(self):
        if self.type not in ("Real", "Integer", "Boolean"):
            raise ValueError(f"variable {self.name}: unsupported type {self.type!r}")
        if self.unit is not None and self.unit not in UNIT_DEFINITIONS:
            raise ValueError(f"variable {self.name}: unit {self.unit!r} is not in UNIT_DEFINITIONS")
        if self.type == "Real" and self.unit is None:
            raise ValueError(f"variable {self.name}: every Real needs a unit (use '1' if dimensionless)")
        if self.settable and self.start is None:
            raise ValueError(f"variable {self.name}: parameters and inputs need a start value")
        if not self.description:
            raise ValueError(f"variable {self.name}: a description is required")
        if self.bound is not None and not (self.type == "Real" and 0 < self.bound < math.inf):
            raise ValueError(f"variable {self.name}: a bound must be a finite number > 0 on a Real")
        if self.bound is not None and self.settable and abs(self.start) > self.bound:
            raise ValueError(f"variable {self.name}: start {self.start!r} is beyond the bound")

    @property
    def limit(self):
        """``bound``, or the largest finite float if there is none."""
        return self.bound if self.bound is not None else _FLOAT_MAX

    @property
    def settable(self):
        """True for parameters and inputs."""
        return self.causality in ("parameter", "input")

    @property
    def initial(self):
        """FMI ``initial`` attribute implied by causality and variability."""
        if self.causality in ("parameter", "input") or self.variability == "constant":
            return "exact"
        return "calculated"

    def coerce(self, value):
        """Convert a value set through FMI to this variable's Python type.

        Raises
        ------
        ValueError
            Naming the variable, if the value is not acceptable.
        """
        if self.type == "Real":
            value = float(value)
            if not self.allow_nonfinite or self.causality != "input":
                if not math.isfinite(value):
                    raise ValueError(f"{self.name} = {value!r} is not finite")
                if self.bound is not None and abs(value) > self.bound:
                    unit = f" {self.unit}" if self.unit != "1" else ""
                    raise ValueError(f"{self.name} = {value!r}{unit} is beyond its physical bound "
                                     f"|{self.name}| <= {self.bound:g}{unit}")
        elif self.type == "Integer":
            value = int(value)
        else:
            value = bool(value)
        if self.check is not None:
            problem = self.check(value)
            if problem:
                unit = f" {self.unit}" if self.unit and self.unit != "1" else ""
                raise ValueError(f"{self.name} = {value!r}{unit} {problem}")
        return value


def real_parameter(name, start, unit, description, check=check_finite, variability="fixed",
                   bound=None):
    """A Real parameter (``initial="exact"``); ``bound``: ``|value| <= bound`` [unit]."""
    return Variable(name, "Real", "parameter", variability, description, unit=unit,
                    start=float(start), check=check, bound=bound)


def real_input(name, unit, description, start=0.0, allow_nonfinite=False, bound=None):
    """A continuous Real input, held constant over each communication step.

    ``bound``: ``|value| <= bound`` [unit]; see :class:`Variable`.
    """
    return Variable(name, "Real", "input", "continuous", description, unit=unit,
                    start=float(start), allow_nonfinite=allow_nonfinite, bound=bound)


def real_output(name, unit, description, initial_dependencies=(), variability="continuous"):
    """A Real output computed by the slave (``initial="calculated"``)."""
    return Variable(name, "Real", "output", variability, description, unit=unit,
                    initial_dependencies=tuple(initial_dependencies))
