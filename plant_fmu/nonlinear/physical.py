"""The nonlinear plant's physical parameters: unit, description, range and bound of each.

The one definition of the single-value ranges of the physical parameters
(``docs/nonlinear_model.md``): :mod:`plant_fmu.variables` makes them the
``Check`` and ``bound`` of the FMU's variables, so the pythonfmu build
(``Variable.coerce``) and the native build (the generated ``config.h``) refuse a
value when it is set, in the same words and the table's units, and declare the
same ``min``/``max``; :class:`plant_fmu.nonlinear.plant.NonlinearParameters` judges a
direct construction by the same checks.

What relates several values (``r_lam`` above ``b``, the supply pressure above
the equilibrium pressure, the valve lag within the delay) is the joint rules
here (:mod:`fmu_support.rules`): :data:`PHYSICAL_RULES` and
:data:`VALVE_LAG_RULES`, together the FMU's ``RULES``
(:data:`plant_fmu.variables.NONLINEAR_RULES`). Both builds judge them, in this
order and with these texts, when initialization mode is left: the Python build
by :func:`~fmu_support.rules.check_rules`, the native build from its generated
``config.h`` (``FMU_RULE_TABLE``) by the layer's ``fmu_check_rules``. Plain
data: imports nothing but :mod:`fmu_support.variables` and
:mod:`fmu_support.rules`.
"""

from __future__ import annotations

from fmu_support.rules import AtMost, GreaterThan, LessThan, When, var
from fmu_support.variables import (check_negative, check_nonnegative, check_positive, in_range,
                                   refusal)

__all__ = ["PHYSICAL", "PHYSICAL_NAMES", "check_physical", "EQUILIBRIUM_PRESSURE",
           "PHYSICAL_RULES", "VALVE_LAG_RULES"]

_PRESSURE_RATIO = in_range(0.0, 1.0, lo_open=True, hi_open=True)

#: The physical parameters: (name, unit, description, check, bound). The bounds
#: (``|value| <= bound``) are far beyond any table on air springs, so that an absurd value
#: is refused by name when it is set; the checks are the physical ranges.
PHYSICAL = (
    ("m", "kg", "Table mass", check_positive, 1e6),
    ("k", "N/m", "Mechanical stiffness", check_nonnegative, 1e12),
    ("c", "N.s/m", "Mechanical damping", check_nonnegative, 1e12),
    ("A_e", "m2", "Effective area of the air spring", check_positive, 1e3),
    ("V_a0", "m3", "Air-spring volume at the equilibrium (z = 0)", check_positive, 1e3),
    ("V_b", "m3", "Buffer-tank volume", check_positive, 1e3),
    ("n_poly", "1", "Polytropic exponent of the air, in [1, 1.67]",
     in_range(1.0, 1.67, text="must be in [1, 1.67]"), 10.0),
    # At least 1 (not only > 0): the equilibrium density P0 / (R T) of the smallest
    # positive R T overflows to infinity, and no table runs below 1 K or on such a gas.
    ("T", "K", "Air temperature", in_range(1.0, text="must be finite and >= 1"), 1e4),
    ("R", "J/(kg.K)", "Specific gas constant of air", in_range(1.0, text="must be finite and >= 1"),
     1e5),
    ("P_atm", "Pa", "Atmospheric pressure", check_positive, 1e8),
    ("g", "m/s2", "Gravitational acceleration", check_nonnegative, 1e3),
    ("P_s", "Pa", "Supply pressure, absolute; above the equilibrium pressure", check_positive,
     1e9),
    ("C_sup", "m3/(s.Pa)", "ISO 6358 sonic conductance of the supply valve", check_positive, 1.0),
    ("C_exh", "m3/(s.Pa)", "ISO 6358 sonic conductance of the exhaust valve", check_positive,
     1.0),
    ("C_ab", "m3/(s.Pa)", "ISO 6358 sonic conductance of the spring-tank orifice",
     check_positive, 1.0),
    ("b", "1", "Critical pressure ratio of the orifices, in (0, 1)", _PRESSURE_RATIO, 1.0),
    # (0, 1) alone; above b: judged with b when initialization mode is left.
    ("r_lam", "1", "Pressure ratio above which an orifice is laminar, in (b, 1)",
     _PRESSURE_RATIO, 1.0),
    ("G_plus", "kg/s", "Command that opens the supply valve fully (its flow at P0)",
     check_positive, 1.0),
    ("G_minus", "kg/s", "Command that opens the exhaust valve fully (its flow at P0), < 0",
     check_negative, 1.0),
    ("tau_v", "s", "Valve opening/closing time constant (0: instantaneous)", check_nonnegative,
     10.0),
)
PHYSICAL_NAMES = tuple(row[0] for row in PHYSICAL)


def check_physical(values):
    """Raise ValueError for the first value ``{name: value}`` that the table refuses.

    The words of a refused set (``"A_e = 0.0 m2 must be finite and > 0"``); a name
    that is not a physical parameter is not judged here.
    """
    for name, unit, _, check, bound in PHYSICAL:
        if name in values:
            problem = refusal(name, values[name], unit, check, bound)
            if problem:
                raise ValueError(problem)


# -- the joint rules ----------------------------------------------------------------------------

#: The equilibrium absolute pressure ``P0 = P_atm + m g / A_e`` [Pa], as
#: :attr:`plant_fmu.nonlinear.plant.NonlinearParameters.P0` computes it (same operations,
#: same order).
EQUILIBRIUM_PRESSURE = var("P_atm") + var("m") * var("g") / var("A_e")

#: The joint rules of the physical parameters alone, judged after each value's own check
#: (:class:`plant_fmu.nonlinear.plant.NonlinearParameters` applies them to a direct construction).
PHYSICAL_RULES = (
    LessThan("r_lam_above_b", var("b"), var("r_lam"),
             "nonlinear plant parameter r_lam must be in (b = %r, 1), got %r",
             (var("b"), var("r_lam"))),
    GreaterThan("supply_above_equilibrium", var("P_s"), EQUILIBRIUM_PRESSURE,
                "nonlinear plant parameter P_s = %r Pa must exceed the equilibrium pressure "
                "P0 = P_atm + m g / A_e = %r Pa, or the supply valve cannot fill the spring",
                (var("P_s"), EQUILIBRIUM_PRESSURE)),
)

#: The valve lag within the transport delay that includes it (``tau_v_in_L``, a switch that
#: is on for any non-zero value, as the FMUs' Booleans): the command's own delay
#: ``L - tau_v`` must not be negative (:func:`plant_fmu.parameters.check_valve_lag`).
VALVE_LAG_RULES = (
    AtMost("valve_lag_within_L", var("tau_v"), var("L"),
           "the valve lag tau_v = %g s is longer than the transport delay L = %g s that "
           "includes it (tau_v_in_L = true): the command's own delay L - tau_v would be "
           "negative; make tau_v <= L, or set tau_v_in_L = false to add the lag on top of L",
           (var("tau_v"), var("L")), When("tau_v_in_L", 0.0, equal=False)),
)
