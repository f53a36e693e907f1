"""The plant FMUs' interfaces: every variable, its default, unit, bound and check.

The linear plant (``PneumaticIsolationTable``) and the physical one
(``PneumaticIsolationTableNonlinear``) share one interface: the inputs, the
true and measured state, the delayed flow, the delay, the initial state, the
sensor noise and the impulse. :func:`plant_variables` defines those shared
variables once; each plant adds its own model parameters (the identified
coefficients, or the physical parameters) and its own wording where the
physics differs. The pythonfmu slaves, the native build's ``config.h`` and
the in-process builders (:mod:`plant_fmu.parameters`) all read these tables,
so every build refuses the same values in the same words. Plain data:
nothing here imports pythonfmu.
"""

from __future__ import annotations

from fmu_support.variables import (Variable, check_nonnegative, check_values, in_range, real_input,
                                   real_output, real_parameter)
from table_model.model import (BALL_DROP_IMPULSE, DEFAULT_COEFFICIENTS, SENSOR_NOISE_STD,
                               TRANSPORT_DELAY)

from .nonlinear.physical import PHYSICAL, PHYSICAL_NAMES, PHYSICAL_RULES, VALVE_LAG_RULES
from .nonlinear.plant import DEFAULT_NONLINEAR_PARAMETERS

__all__ = ["LINEAR_VARIABLES", "NONLINEAR_VARIABLES", "NONLINEAR_RULES", "STATE", "STATE_BOUND",
           "OUTPUT_NAMES", "IMPULSE_DEPS", "plant_variables", "parameters_of", "check_parameters"]

#: The state variables: (name, unit, text) of the linear plant.
STATE = (("z", "m", "table displacement, positive up"),
         ("dz", "m/s", "table velocity"),
         ("p_a", "Pa", "air-spring pressure deviation from equilibrium"),
         ("p_b", "Pa", "buffer-tank pressure deviation from equilibrium"))
#: The outputs every plant publishes after each step, in this order.
OUTPUT_NAMES = ("z", "dz", "p_a", "p_b", "z_meas", "dz_meas", "p_a_meas", "p_b_meas", "u_act")
#: What the velocity's start depends on, besides its own: the impulse at the start time.
IMPULSE_DEPS = ("impulse_time", "impulse", "m")

#: Physical bound |value| <= bound of the Reals, per unit of the state and by name (both
#: plants: their state, initial state and noise share it).
STATE_BOUND = {"z": 1.0, "dz": 100.0, "p_a": 1e7, "p_b": 1e7}     # m, m/s, Pa, Pa
#: The bounds of the shared inputs and parameters.
_BOUNDS = {"u": 1.0, "f_d": 1e6, "L": 10.0, "impulse_time": 1e9, "impulse": 1e3}

_SEED = in_range(0, 2**31 - 1, text="must be in 0 ... 2147483647")
_SENSOR_NOISE = "Add Gaussian noise to the *_meas outputs (tunable: from the next step on)"


def _state_outputs(state, state_deps):
    """The true values, then the measured ones, of the four state variables."""
    return (*(real_output(name, unit, f"True {text}", state_deps(name))
              for name, unit, text in state),
            *(real_output(f"{name}_meas", unit, f"Measured {text}: true value plus Gaussian "
                          f"noise of std sigma_{name} when sensor_noise is on",
                          state_deps(name) + ("sensor_noise", "seed", f"sigma_{name}"))
              for name, unit, text in state))


def plant_variables(model_parameters, *, state, state_deps, u_text, u_act_text, L_text,
                    seed_text, impulse_text):
    """A plant's variable table: the shared interface around its own model parameters.

    Parameters
    ----------
    model_parameters : sequence of Variable
        The plant's own parameters, placed after ``L``.
    state : sequence of (name, unit, text)
        The state variables, as the plant describes them.
    state_deps : callable
        ``state_deps(name)``: the parameters a state output depends on initially.
    u_text, u_act_text, L_text, seed_text, impulse_text : str
        The descriptions of ``u``, ``u_act``, ``L``, ``seed`` and ``impulse``, in the
        plant's words.

    Returns
    -------
    tuple of Variable
        In value-reference order: ``u``, ``f_d``, the outputs, ``u_act``, ``L``,
        the model parameters, the initial state, the noise, the impulse.
    """
    return (
        real_input("u", "kg/s", u_text, bound=_BOUNDS["u"]),
        real_input("f_d", "N", "External force on the table, positive up, held over the step "
                   "(not delayed)", bound=_BOUNDS["f_d"]),
        *_state_outputs(state, state_deps),
        real_output("u_act", "kg/s", u_act_text),
        real_parameter("L", TRANSPORT_DELAY, "s", L_text, check=check_nonnegative,
                       bound=_BOUNDS["L"]),
        *model_parameters,
        *(real_parameter(f"{name}0", 0.0, unit, f"Initial {text}", bound=STATE_BOUND[name])
          for name, unit, text in state),
        Variable("sensor_noise", "Boolean", "parameter", "tunable", _SENSOR_NOISE, start=False),
        Variable("seed", "Integer", "parameter", "fixed", seed_text, start=0, check=_SEED),
        *(real_parameter(f"sigma_{name}", std, unit,
                         f"Noise standard deviation of {name}_meas (paper Eq. 25); tunable",
                         check=check_nonnegative, variability="tunable", bound=STATE_BOUND[name])
          for (name, unit, _), std in zip(state, SENSOR_NOISE_STD)),
        real_parameter("impulse_time", 1.0, "s", "Time of the impulse disturbance",
                       bound=_BOUNDS["impulse_time"]),
        # Any sign: a negative impulse pushes the table up.
        real_parameter("impulse", BALL_DROP_IMPULSE, "N.s", impulse_text,
                       bound=_BOUNDS["impulse"]),
    )


# -- the linear plant (Eq. 1) -------------------------------------------------------------------

_COEFFICIENTS = (("k_m", "1/s2", "Stiffness over mass"), ("c_m", "1/s", "Damping over mass"),
                 ("Ae_m", "m2/kg", "Effective spring area over mass"),
                 ("k_pz", "Pa/m", "Spring pressure change per displacement"),
                 ("g_a", "1/s", "Spring-to-tank flow conductance, spring side"),
                 ("g_b", "1/s", "Spring-to-tank flow conductance, tank side"),
                 ("b_u", "Pa/kg", "Spring pressure rise per kilogram of air"))


def _linear_deps(name):
    return (f"{name}0",) + (IMPULSE_DEPS if name == "dz" else ())


LINEAR_VARIABLES = plant_variables(
    (*(real_parameter(name, getattr(DEFAULT_COEFFICIENTS, name), unit, text,
                      check=check_nonnegative, bound=1e12) for name, unit, text in _COEFFICIENTS),
     # A lighter table turns the largest impulse into more than the velocity bound.
     real_parameter("m", DEFAULT_COEFFICIENTS.m, "kg", "Equivalent table mass (converts force "
                    "and impulse to acceleration)", check=in_range(1e-3, text="must be >= 0.001 kg"),
                    bound=1e6)),
    state=STATE, state_deps=_linear_deps,
    u_text="Air mass flow commanded into the air spring, held over the step; acts after the "
           "transport delay L",
    u_act_text="Delayed flow acting on the spring now, u(t - L)",
    L_text="Transport delay of the air flow (need not be a multiple of the step size)",
    seed_text="Seed of the sensor-noise generator (xoshiro256** seeded by splitmix64; the same "
              "noise in the Python and the native build)",
    impulse_text="Impulse of the dropped ball on the table, acting downward (-z); 0 disables. "
                 "Default: 0.138 kg ball from 0.6 m, restitution 0.6")


# -- the physical plant (docs/nonlinear_model.md) -------------------------------------------------

_NONLINEAR_STATE = (
    STATE[0], STATE[1],
    ("p_a", "Pa", "air-spring pressure deviation from the equilibrium pressure P0"),
    ("p_b", "Pa", "buffer-tank pressure deviation from the equilibrium pressure P0"))


def _nonlinear_deps(name):
    # p_a is published from the spring's air mass, which z0 sets with p_a0 (the volume):
    # z0 changes the initial p_a by round-off, so it is a dependency.
    return (f"{name}0", "L", "tolerance", "tau_v_in_L") + PHYSICAL_NAMES + (
        IMPULSE_DEPS if name == "dz" else ("z0",) if name == "p_a" else ())


NONLINEAR_VARIABLES = plant_variables(
    (*(real_parameter(name, getattr(DEFAULT_NONLINEAR_PARAMETERS, name), unit,
                      f"{text} (default derived from the identified linear model)", check=check,
                      bound=bound)
       for name, unit, text, check, bound in PHYSICAL),
     real_parameter("tolerance", 1e-6, "1", "Relative tolerance of the adaptive integrator "
                    "(exponential Rosenbrock exprb32)",
                    check=in_range(0.0, 1e-2, lo_open=True), bound=1e-2)),
    state=_NONLINEAR_STATE, state_deps=_nonlinear_deps,
    u_text="Commanded air mass flow, held over the step: its sign chooses the valve, u / G_plus "
           "or u / G_minus its opening (clipped to [0, 1]); acts after the transport delay L",
    u_act_text="Delayed command acting on the valves now: u(t - L + tau_v) when tau_v_in_L, "
               "else u(t - L)",
    L_text="Transport delay from the command to the air flow; with tau_v_in_L (default) it "
           "includes the valves' lag: the command waits L - tau_v, then the valves open with "
           "time constant tau_v",
    seed_text="Seed of the sensor-noise generator (the linear plant's generator)",
    impulse_text="Impulse of the dropped ball on the table, acting downward (-z); 0 disables"
) + (
    # Last, so that the value references of the variables before it stay as they were.
    Variable("tau_v_in_L", "Boolean", "parameter", "fixed",
             "The transport delay L includes the valves' lag tau_v (the identified L = 20 ms "
             "is the whole delay, as in the paper): the command is delayed by L - tau_v, which "
             "must be >= 0. false: delayed by L, then lagged (about L + tau_v in all)",
             start=True),
)

#: Every joint rule of the nonlinear plant's parameters (plant_fmu/nonlinear/physical.py), in
#: the order both builds apply them when initialization mode is left: the pythonfmu slave (through
#: :func:`plant_fmu.parameters.build_nonlinear_plant`) by
#: :func:`~fmu_support.rules.check_rules`, the native build from its generated config.h
#: (``FMU_RULE_TABLE``). The linear plant has none.
NONLINEAR_RULES = PHYSICAL_RULES + VALVE_LAG_RULES


def _check_rule_names(rules, variables):
    parameters = {v.name for v in variables if v.causality == "parameter"}
    for rule in rules:
        unknown = [name for name in rule.names() if name not in parameters]
        if unknown:
            raise ValueError(f"rule {rule.name}: {unknown[0]} is not a parameter of the "
                             f"nonlinear plant")


_check_rule_names(NONLINEAR_RULES, NONLINEAR_VARIABLES)


def parameters_of(variables):
    """``{name: default}`` of a table's parameters, in value-reference order."""
    return {v.name: v.start for v in variables if v.causality == "parameter"}


def check_parameters(variables, values):
    """Judge parameter values as the plant FMU does when they are set; return them converted.

    Raises
    ------
    KeyError
        A name that is not a parameter of the table.
    ValueError
        A refused value, ``"NAME = VALUE UNIT must be ..."``.
    """
    return check_values([v for v in variables if v.causality == "parameter"], values)
