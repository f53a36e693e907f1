"""Declarative FMI 2.0 variable specifications with units and descriptions.

A slave lists its interface once as a tuple of :class:`Variable`; the value
references, the modelDescription.xml, the setters' checks and the saved state
are all derived from that table.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from typing import Optional

__all__ = ["Variable", "Check", "UNIT_DEFINITIONS", "real_parameter", "real_input", "real_output",
           "check_finite", "check_nonnegative", "check_positive", "check_negative", "in_range",
           "one_of", "check_names", "check_values", "refusal"]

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

_FLOAT_MAX = sys.float_info.max


@dataclass(frozen=True)
class Check:
    """A declarative check of one value: ``check(value)`` is None or the error text.

    Declared as data (not as a function) so that the native build generates
    the same check, with the same text, into each model's ``config.h``: the
    Python table is the one definition of every single-value check of both
    builds.

    Attributes
    ----------
    kind : {"finite", "range", "one_of"}
        ``finite``: any finite number; ``range``: finite and within the
        bounds; ``one_of``: one of ``values`` (never a bool).
    lo, hi : float
        Bounds of a range (``-inf``/``inf``: none).
    lo_open, hi_open : bool
        Whether a bound itself is excluded.
    values : tuple of int
        The allowed values of ``one_of``.
    text : str
        The error text, completing ``"NAME = VALUE UNIT ..."``.
    names : tuple of str
        ``one_of`` only, optional: a short name of each of ``values``, in their order
        (the item names of the FMI 3.0 Enumeration the value is declared as; without
        names it stays an Integer).
    """

    kind: str
    text: str
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    values: tuple = ()
    names: tuple = ()

    def __call__(self, value):
        if self.kind == "one_of":
            ok = not isinstance(value, bool) and value in self.values
        else:
            ok = math.isfinite(value) and (
                self.kind == "finite"
                or ((value > self.lo if self.lo_open else value >= self.lo)
                    and (value < self.hi if self.hi_open else value <= self.hi)))
        return None if ok else self.text


def in_range(lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False, text=None):
    """A :class:`Check` of a finite value within ``lo`` ... ``hi``.

    The default text says the range: ``"must be in 0 ... 2147483647"``,
    ``"must be >= 0.001"``, ``"must be in (0, 0.01]"``.
    """
    if text is None:
        if math.isinf(lo) or math.isinf(hi):
            op, bound = ((">" if lo_open else ">=", lo) if math.isinf(hi) else
                         ("<" if hi_open else "<=", hi))
            text = f"must be finite and {op} {bound:g}"
        elif lo_open or hi_open:
            text = f"must be in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        else:
            text = f"must be in {lo:g} ... {hi:g}"
    return Check("range", text, float(lo), float(hi), bool(lo_open), bool(hi_open))


def one_of(readings, names=None):
    """A :class:`Check` that the value is a key of ``readings`` ``{value: meaning}``.

    Its text names every allowed value with its meaning:
    ``"must be 1 (...) or 2 (...)"``. ``names``: ``{value: short name}`` for the same
    keys, the item names of an FMI 3.0 Enumeration (:attr:`Check.names`).
    """
    text = "must be " + " or ".join(f"{k} ({v})" for k, v in readings.items())
    if names is not None and list(names) != list(readings):
        raise ValueError(f"one_of: the names are of {list(names)}, the readings of "
                         f"{list(readings)}")
    return Check("one_of", text, values=tuple(int(k) for k in readings),
                 names=tuple(names.values()) if names is not None else ())


#: ``check(value)`` texts: the standard checks of a Real parameter.
check_finite = Check("finite", "must be finite")
check_nonnegative = in_range(0.0, text="must be finite and >= 0")
check_positive = in_range(0.0, lo_open=True, text="must be finite and > 0")
check_negative = in_range(hi=0.0, hi_open=True, text="must be < 0")


def check_names(params, defaults, what):
    """Raise KeyError naming the first unknown parameter, with the known ones.

    Parameters
    ----------
    params : iterable of str
        The names given.
    defaults : dict
        The known parameters (any mapping of their names).
    what : str
        Whose parameters, for the message (``"the controller"``).
    """
    for name in params:
        if name not in defaults:
            raise KeyError(f"{what} has no parameter {name!r}; known: {', '.join(defaults)}")


def check_values(variables, values):
    """Check values by name as an FMU checks a set: return them converted.

    The one place where a value of a parameter is judged in the Python build:
    the FMUs call :meth:`Variable.coerce` when a value is set, and the
    in-process cores call this on the parameters they are given, so both
    refuse the same values with the same words.

    Parameters
    ----------
    variables : sequence of Variable
        The FMU's table.
    values : dict
        ``{name: value}``, names of settable variables of the table.

    Returns
    -------
    dict
        The values as the FMU would store them.

    Raises
    ------
    KeyError
        A name that is not a parameter or input of the table.
    ValueError
        A value the table refuses (``"NAME = VALUE UNIT must be ..."``).
    """
    table = {v.name: v for v in variables if v.settable}
    check_names(values, table, "the FMU")
    return {name: table[name].coerce(value) for name, value in values.items()}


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
    check : Check, optional
        ``check(value) -> None or error text``, applied when the variable is
        set (and generated into the native build's table).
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
        if self.check is not None and not isinstance(self.check, Check):
            raise ValueError(f"variable {self.name}: a check must be a Check (declarative, so "
                             f"that the native build generates it), got {self.check!r}")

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
                problem = refusal(self.name, value, self.unit, self.check, self.bound)
                if problem:
                    raise ValueError(problem)
                return value
        elif self.type == "Integer":
            if isinstance(value, bool) or not float(value).is_integer():
                # A setting from Python (the in-process engine) can be 2.5 or True; FMI
                # sets are whole numbers. Named here rather than truncated.
                raise ValueError(f"{self.name} = {value!r} " + (self.check.text if self.check
                                                                  else "must be an integer"))
            value = int(value)
        else:
            value = bool(value)
        if self.check is not None:
            problem = self.check(value)
            if problem:
                unit = f" {self.unit}" if self.unit and self.unit != "1" else ""
                raise ValueError(f"{self.name} = {value!r}{unit} {problem}")
        return value


def refusal(name, value, unit, check=None, bound=None):
    """Why a finite Real ``value`` of the variable ``name`` is refused, or None.

    The words of every refused set of a Real (:meth:`Variable.coerce`):
    ``"NAME = VALUE is not finite"``, ``"NAME = VALUE UNIT is beyond its physical
    bound |NAME| <= BOUND UNIT"`` or ``"NAME = VALUE UNIT <check text>"``.

    Parameters
    ----------
    name : str
        The variable's name.
    value : float
        The value.
    unit : str
        Its unit (``"1"``: dimensionless, not written).
    check : Check, optional
        The variable's check.
    bound : float, optional
        The physical bound ``|value| <= bound`` [unit].
    """
    value = float(value)
    unit = f" {unit}" if unit and unit != "1" else ""
    if not math.isfinite(value):
        return f"{name} = {value!r} is not finite"
    if bound is not None and abs(value) > bound:
        return (f"{name} = {value!r}{unit} is beyond its physical bound "
                f"|{name}| <= {bound:g}{unit}")
    problem = check(value) if check is not None else None
    return f"{name} = {value!r}{unit} {problem}" if problem else None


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
