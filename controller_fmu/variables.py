"""The MultirateMPCController's interface: every variable, its default, unit, bound and check.

The one definition of the controller's parameters for both builds: the
pythonfmu FMU (:mod:`controller_fmu.slave`) and the native FMU (its
generated ``config.h``) take their variables, start values, bounds and
value checks from :data:`VARIABLES`, and the core judges a setting by the
same entries (:meth:`controller_fmu.controller.ControllerSettings.validate`),
so the FMUs and the in-process engine refuse the same values in the same
words. Plain data: nothing here imports pythonfmu.
"""

from __future__ import annotations

from fmu_support.rules import (AtLeast, AtMost, Divides, Equal, When, WholeMultiple, check_rules,
                               round_, var)
from fmu_support.variables import (Variable, check_finite, check_negative, check_nonnegative,
                                   check_positive, check_values, in_range, one_of, real_input,
                                   real_output, real_parameter)
from table_model.model import (DEFAULT_COEFFICIENTS, SENSOR_NOISE_VARIANCE, TRANSPORT_DELAY,
                               VALVE_FLOW_MINUS, VALVE_FLOW_PLUS)

from .build_options import N_BUILT
from .accuracy import NEWTON_STEPS, PBH_RTOL, RESIDUAL_ULPS, UNIT_CIRCLE_TOL
from .design import DELAY_RULES, paper_weights
from .estimator import R_V_PAPER
from .interpretations import INTERPRETATIONS
from .settling import GAIN_TOLERANCE, Z_CONFIDENCE

__all__ = ["VARIABLES", "ARRAY_DESCRIPTIONS", "PARAMETERS", "DEFAULT_PARAMETERS", "METHODS", "METHOD_NAMES",
           "CONVENTIONAL", "GRADIENT", "EXACT", "N_Q", "N_BUILT", "COEFFICIENT_NAMES",
           "MEASURED", "MEAS_BOUND", "FLOW_BOUND", "NATIVE_CONSTANTS", "RULES",
           "T_STEP_RULES", "settings_rules", "check_parameters"]

CONVENTIONAL, GRADIENT, EXACT = 1, 2, 3
METHODS = {CONVENTIONAL: "conventional switching law (Eq. 19-20)",
           GRADIENT: "multirate MPC, the paper's gradient search (Steps 1-5)",
           EXACT: "multirate MPC, exact search over all 3^n sequences"}
#: Short names of the methods: the item names of the FMI 3.0 Enumeration of ``method``.
METHOD_NAMES = {CONVENTIONAL: "conventional", GRADIENT: "gradient", EXACT: "exact"}

#: Entries of q: 4 physical states and up to 16 delay states.
N_Q = 20

#: The design-model coefficients the controller has as parameters (m is not needed).
COEFFICIENT_NAMES = ("k_m", "c_m", "Ae_m", "k_pz", "g_a", "g_b", "b_u")
_COEFFS = (("k_m", "1/s2", "Stiffness over mass"), ("c_m", "1/s", "Damping over mass"),
           ("Ae_m", "m2/kg", "Effective spring area over mass"),
           ("k_pz", "Pa/m", "Spring pressure change per displacement"),
           ("g_a", "1/s", "Spring-to-tank conductance, spring side"),
           ("g_b", "1/s", "Spring-to-tank conductance, tank side"),
           ("b_u", "Pa/kg", "Spring pressure rise per kilogram of air"))

#: The measured states: (name, unit, text).
MEASURED = (("z", "m", "table displacement"), ("dz", "m/s", "table velocity"),
            ("p_a", "Pa", "air-spring pressure deviation"),
            ("p_b", "Pa", "buffer-tank pressure deviation"))
#: Physical bound of each measurement [m, m/s, Pa, Pa]: a measurement beyond it is
#: treated like a non-finite one (valves closed for that period, a warning).
MEAS_BOUND = {"z": 1.0, "dz": 100.0, "p_a": 1e7, "p_b": 1e7}
#: Physical bound of a valve flow [kg/s]: of G_plus and G_minus, and of the commands of
#: a continuous actuator (which are not limited to the valve levels).
FLOW_BOUND = 1.0

_Q_DEFAULT = paper_weights(21, N_Q - 4)


def _discrete(name, unit, description):
    return real_output(name, unit, description, variability="discrete")


VARIABLES = (
    *(real_input(f"{name}_meas", unit, f"Measured {text}, read at each doStep (NaN, inf or "
                 f"|value| > {MEAS_BOUND[name]:g} {unit}: valves closed for that period)",
                 allow_nonfinite=True, bound=MEAS_BOUND[name])
      for name, unit, text in MEASURED),
    *(_discrete(f"U[{j}]", "kg/s", f"Valve flow command over the {j}-th of {N_BUILT} equal parts "
                f"of the controller period that starts at the last doStep")
      for j in range(1, N_BUILT + 1)),
    _discrete("u", "kg/s", "The command over the communication step that starts at the last "
              "doStep: U[1] when stepped every T_y, the current command when T_step is set"),
    _discrete("J", "1", "Cost J(U_opt) of the search result (Eq. 12), before the branch"),
    _discrete("V", "1", "Lyapunov function V = x~' P x~ at the last measurement (Eq. 9)"),
    _discrete("dV", "1", "Delta V of the search result (Eq. 16; Eq. 20 for method 1)"),
    Variable("branch", "Boolean", "output", "discrete",
             "Whether the branch condition held and U = U_opt (Eq. 15 / 19)"),
    Variable("iterations", "Integer", "output", "discrete",
             "Iterations of the gradient search (Step 2) in the last decision"),
    Variable("measurement_ok", "Boolean", "output", "discrete",
             "Whether the last measurement was finite (else valves closed)"),
    *(_discrete(f"{name}_hat", unit, f"Estimated {text} (Kalman filter, or the measurement)")
      for name, unit, text in MEASURED),
    Variable("method", "Integer", "parameter", "fixed",
             "1 conventional switching law (Eq. 19-20), 2 multirate MPC with the paper's gradient "
             "search (Steps 1-5), 3 multirate MPC with exact search", start=GRADIENT,
             check=one_of(METHODS, METHOD_NAMES)),
    real_parameter("T_y", 0.020, "s", "Measurement period = communication step size of "
                   "this FMU", check=check_positive, bound=10.0),
    real_parameter("T_u", 0.005, "s", "Input (valve switching) period; T_y must be a "
                   "multiple of it, equal to it for method 1", check=check_positive, bound=10.0),
    real_parameter("L", TRANSPORT_DELAY, "s", "Transport delay of the design model, a multiple "
                   "of T_u", check=check_nonnegative, bound=10.0),
    real_parameter("extra_delay", 0.0, "s", "Delay the co-simulation master adds between this "
                   "FMU's output and the plant's input, a multiple of T_u: 0 for a controller-first "
                   "master, T_y for a Jacobi master, T_y + T_u with a rate-transition FMU",
                   check=check_nonnegative, bound=10.0),
    *(real_parameter(f"q[{j}]", _Q_DEFAULT[j - 1], "1",
                     "Diagonal of Q: " + ("weight of state " + MEASURED[j - 1][0] if j <= 4 else
                                          f"weight of delay state {j - 4} (used if "
                                          f"(L + extra_delay) / T_u >= {j - 4})"),
                     check=check_nonnegative, bound=1e15) for j in range(1, N_Q + 1)),
    real_parameter("R", 1.0, "1", "Input weight of the LQ design", check=check_positive,
                   bound=1e15),
    real_parameter("G_plus", VALVE_FLOW_PLUS, "kg/s", "Valve flow when opened to supply (G1+)",
                   check=check_positive, bound=FLOW_BOUND),
    real_parameter("G_minus", VALVE_FLOW_MINUS, "kg/s", "Valve flow when opened to exhaust "
                   "(G1-, negative)", check=check_negative, bound=FLOW_BOUND),
    real_parameter("dV_threshold", 0.0, "1", "Branch threshold: act only if Delta V is below it "
                   "(0 in Eq. 15, -1.5e5 in the experiments of Sec. 6.3); tunable: takes effect "
                   "at the next measurement", check=check_finite, variability="tunable"),
    Variable("kalman", "Boolean", "parameter", "fixed",
             "Estimate the state with the Kalman filter (Eq. 22-26)", start=False),
    real_parameter("T_step", 0.0, "s", "Communication step size the master uses for "
                   "this FMU: 0 means T_y (one measurement and decision per step); a divisor of "
                   "T_u (e.g. 0.005 s) makes it measure on every (T_y / T_step)-th step and "
                   "output the current command as u, for masters that step all FMUs alike",
                   check=check_nonnegative, bound=10.0),
    Variable("continuous_actuator", "Boolean", "parameter", "fixed",
             "Do not quantize: phi(sigma) = sigma (the paper's continuous-actuator curves)",
             start=False),
    # The paper's open points (controller_fmu/interpretations.py): 1 = default reading.
    *(Variable(name, "Integer", "parameter", "fixed",
               f"{question}: " + "; ".join(f"{k} = {v}" for k, v in readings.items()),
               start=1, check=one_of(readings))
      for name, (question, readings) in INTERPRETATIONS.items()),
    *(real_parameter(name, getattr(DEFAULT_COEFFICIENTS, name), unit, f"Design model: {text}",
                     check=check_nonnegative, bound=1e12) for name, unit, text in _COEFFS),
    *(real_parameter(f"R_e[{j}]", SENSOR_NOISE_VARIANCE[j - 1], unit,
                     f"Measurement noise variance of {MEASURED[j - 1][0]} (Eq. 25)",
                     check=check_positive, bound=1e15)
      for j, unit in zip(range(1, 5), ("m2", "m2/s2", "Pa2", "Pa2"))),
    *(real_parameter(f"R_v[{j}]", R_V_PAPER[j - 1], unit,
                     f"Process noise variance of {MEASURED[j - 1][0]} per T_u step (Eq. 26)",
                     check=check_nonnegative, bound=1e15)
      for j, unit in zip(range(1, 5), ("m2", "m2/s2", "Pa2", "Pa2"))),
    # The settling mode (beyond the paper, controller_fmu/settling.py, docs/settling.md);
    # appended last so that no value reference of the paper's interface moves.
    Variable("settle", "Boolean", "parameter", "fixed",
             "Settling mode (beyond the paper; default off): once the law has been quiet for "
             "settle_wait, fire the G+/G- pulse combination that brings the predicted rest "
             "position closest to zero (not with continuous_actuator)", start=False),
    real_parameter("settle_wait", 0.2, "s", "Settling mode: quiet time of the law before the "
                   "mode may act; every measurement since the last command estimates the rest",
                   check=in_range(0.0, 10.0, lo_open=True), bound=10.0),
    real_parameter("settle_price", 0.002, "1", "Settling mode: price of one pulse as a fraction of "
                   "the square of the smaller pulse's rest step (a single pulse is fired once the "
                   "rest is more than (1 + settle_price) / 2 of a step from zero)",
                   check=in_range(0.0, 1.0, lo_open=True, hi_open=True), bound=1.0),
    Variable("settle_pulses", "Integer", "parameter", "fixed",
             "Settling mode: most pulses of T_y / N in one plan (G+ and G- pulses; pairs place "
             "the rest on a finer lattice)", start=32, check=in_range(1, 64, text="must be in 1 ... 64")),
    real_parameter("settle_pulse", 0.005, "s", "Settling mode: duration of one pulse, the "
                   "shortest the valve and the master apply (the plant's input step): T_y / "
                   "settle_pulse slots per period, a multiple of T_y / T_u dividing the built N",
                   check=in_range(0.0, 1.0, lo_open=True), bound=1.0),
    Variable("settling", "Boolean", "output", "discrete",
             "Whether the last decision's commands are the settling mode's pulses"),
    _discrete("z_rest", "m", "Predicted rest position of the table with the valves closed, from "
              "the measurement and the commands in the delay line (with settle on: estimated "
              "from every measurement since the last command)"),
)

#: The descriptions of the FMI 3.0 arrays of :data:`VARIABLES` (fmu_build/fmi3_description.py:
#: ``U`` and ``q``; ``R_e`` and ``R_v`` have a unit per element and stay scalars).
ARRAY_DESCRIPTIONS = {
    "U": (f"Valve flow commands: U[j] over the j-th of {N_BUILT} equal parts of the controller "
          "period that starts at the last doStep"),
    "q": (f"Diagonal of Q: q[1..4] the weights of the states z, dz, p_a, p_b; q[4 + i] the "
          f"weight of delay state i, used if (L + extra_delay) / T_u >= i (i = 1..{N_Q - 4})"),
}

#: The parameters of :data:`VARIABLES`, by name.
PARAMETERS = {v.name: v for v in VARIABLES if v.causality == "parameter"}
#: Every parameter of the controller with its default (units in the FMU's README).
DEFAULT_PARAMETERS = {name: v.start for name, v in PARAMETERS.items()}

#: Facts of the core that the native build needs, generated into its config.h
#: (``FMU_CONST_<NAME>``): constants, and texts indexed by a parameter's value.
NATIVE_CONSTANTS = {"N_Q": N_Q, "RESIDUAL_ULPS": RESIDUAL_ULPS, "NEWTON_STEPS": NEWTON_STEPS,
                    "PBH_RTOL": PBH_RTOL, "UNIT_CIRCLE_TOL": UNIT_CIRCLE_TOL,
                    "SETTLE_Z": Z_CONFIDENCE,
                    "SETTLE_GAIN_TOLERANCE": GAIN_TOLERANCE,
                    "METHOD_TEXT": ["", *METHODS.values()]}


def check_parameters(values):
    """Judge parameter values as the FMU does when they are set; return them converted.

    Parameters
    ----------
    values : dict
        ``{FMU parameter name: value}``.

    Raises
    ------
    KeyError
        An unknown name.
    ValueError
        A refused value, ``"NAME = VALUE UNIT must be ..."``.
    """
    return check_values(PARAMETERS.values(), values)


# -- the joint rules (fmu_support.rules): what depends on several parameters ---------------

_T_Y, _T_U, _L, _EXTRA = var("T_y"), var("T_u"), var("L"), var("extra_delay")
_PULSE, _T_STEP = var("settle_pulse"), var("T_step")
#: T_y / T_u, the input periods per measurement period (once T_y is a whole multiple).
_N = round_(_T_Y / _T_U)
#: T_y / settle_pulse, the settling mode's pulse slots per period.
_SLOTS = round_(_T_Y / _PULSE)


def settings_rules(n_max=None):
    """The joint rules of the controller's settings, in the order both builds apply them.

    Parameters
    ----------
    n_max : int, optional
        The built n (the outputs ``U[1..n_max]``); None: no outputs to fit (the
        rules that need it are left out, and the texts do not mention it).

    Returns
    -------
    tuple of fmu_support.rules.Rule
        Judged after each value's own check (:func:`check_parameters`), by
        :meth:`~controller_fmu.controller.ControllerSettings.validate` and, with
        :data:`T_STEP_RULES`, by both FMUs (:data:`RULES`).
    """
    settle = When("settle")
    outputs = "" if n_max is None else f" that divides N = {n_max} (the outputs U[1..{n_max}])"
    pulse = (f"settle_pulse = %r s must cut T_y = %r s into a whole multiple of T_y / T_u = %d "
             f"pulse slots{outputs}")
    pulse_args = (_PULSE, _T_Y, _N)
    built = () if n_max is None else (
        AtMost("n_fits_the_outputs", _N, n_max,
               f"T_y / T_u = %d exceeds the n = {n_max} this FMU was built for (it has outputs "
               f"U[1]..U[{n_max}])", (_N,)),
        Divides("n_divides_the_outputs", _N, n_max,
                f"T_y / T_u = %d must divide the built n = {n_max}", (_N,)))
    slots_fit = () if n_max is None else (
        Divides("pulse_slots_divide_the_outputs", _SLOTS, n_max, pulse, pulse_args, settle),)
    return (
        WholeMultiple("T_y_multiple_of_T_u", _T_Y, _T_U,
                      "T_y = %r s must be a positive integer multiple of T_u = %r s", (_T_Y, _T_U)),
        AtLeast("T_y_at_least_T_u", _N, 1, "T_y = %r s must be >= T_u = %r s", (_T_Y, _T_U)),
        *built,
        Equal("conventional_single_rate", _N, 1, "the conventional law (method 1) is single "
              "rate: T_u = %r s must equal T_y = %r s", (_T_U, _T_Y), When("method", CONVENTIONAL)),
        WholeMultiple("L_multiple_of_T_u", _L, _T_U, "L: delay L = %r s is not an integer "
                      "multiple of the period %r s (L / period = %g) (T_u)", (_L, _T_U, _L / _T_U)),
        Equal("settle_not_continuous", var("continuous_actuator"), 0, "settle = true has no "
              "meaning with continuous_actuator = true: the settling mode fires pulses of the "
              "three-valued valve", when=settle),
        WholeMultiple("pulse_cuts_T_y", _T_Y, _PULSE, pulse, pulse_args, settle),
        AtLeast("pulse_slots_at_least_one", _SLOTS, 1, pulse, pulse_args, settle),
        WholeMultiple("pulse_slots_multiple_of_n", _SLOTS, _N, pulse, pulse_args, settle),
        *slots_fit,
        AtMost("delay_states_fit_q", round_((_L + _EXTRA) / _T_U), N_Q - 4,
               f"(L + extra_delay) / T_u = %d delay states, but q has entries for at most "
               f"{N_Q - 4}", (round_((_L + _EXTRA) / _T_U),)),
        *DELAY_RULES,
    )


#: Most communication steps in one period T_y (the native build counts them in an int).
STEPS_MAX = 1000000
_STEP_TEXT = "T_step = %r s must divide T_u = %r s (and so T_y), or be 0 to step every T_y"
_STEPPING = When("T_step", 0.0, equal=False)
#: The FMUs' own rules of T_step (how the master steps them; no setting of the core).
T_STEP_RULES = (
    WholeMultiple("T_y_multiple_of_T_step", _T_Y, _T_STEP, _STEP_TEXT, (_T_STEP, _T_U), _STEPPING),
    AtLeast("T_step_at_most_T_y", round_(_T_Y / _T_STEP), 1, _STEP_TEXT, (_T_STEP, _T_U),
            _STEPPING),
    WholeMultiple("T_u_multiple_of_T_step", _T_U, _T_STEP, _STEP_TEXT, (_T_STEP, _T_U), _STEPPING),
    AtMost("T_step_steps_fit", round_(_T_Y / _T_STEP), STEPS_MAX, "T_step = %r s cuts T_y = %r s "
           f"into %d steps, more than the {STEPS_MAX} a period may have", (_T_STEP, _T_Y,
                                                                           round_(_T_Y / _T_STEP)),
           _STEPPING),
)

#: Every joint rule of the FMUs (built n = N_BUILT), in the order both builds apply them:
#: the pythonfmu slave by :func:`~fmu_support.rules.check_rules`, the native build from its
#: generated config.h (``FMU_RULE_TABLE``).
RULES = settings_rules(N_BUILT) + T_STEP_RULES


def _check_rule_names(rules):
    for rule in rules:
        unknown = [name for name in rule.names() if name not in PARAMETERS]
        if unknown:
            raise ValueError(f"rule {rule.name}: {unknown[0]} is not a parameter of the "
                             f"controller")


_check_rule_names(RULES)
