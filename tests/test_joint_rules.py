"""The controller's joint parameter rules: one table, the same refusals in full in every build.

For every rule of :data:`controller_fmu.variables.RULES` a case is generated from
the table itself (a search over a grid of legal single values for parameters
that make this rule the first one to fail, preferably the only one), judged
independently by an oracle written here with plain arithmetic (T_y / T_u
computed by hand, not by the rule's expressions), and then refused with the
same text, compared in full, by the rule table, the Python core
(:class:`MultirateController`), the pythonfmu slave in process and the native
FMU (its rules generated into config.h, applied by the layer's
fmu_check_rules).
"""

import functools
import itertools
import math
import re
import zipfile

import pytest

from controller_fmu.controller import ControllerSettings, MultirateController
from controller_fmu.parameters import settings_from_parameters
from controller_fmu.slave import MultirateMPCController
from controller_fmu.variables import (DEFAULT_PARAMETERS, N_BUILT, N_Q, PARAMETERS, RULES,
                                      STEPS_MAX, T_STEP_RULES, check_parameters, settings_rules)
from cosim.host.fmi import ExtractedFmu
from fmu_support.fmi_states import FmuUsageError
from fmu_support.rules import (AtLeast, Divides, Equal, GreaterThan, LessThan, When, WholeMultiple,
                               check_rules, const, first_failing, render, round_, var)
from helpers import CONTROLLER, refusal_at_instantiation

# -- an oracle per rule, by hand ------------------------------------------------------------


def whole(a, b):
    """a = k b for a whole k >= 0, within 1e-9 relative (the project's time-grid rule)."""
    if not (b > 0 and a >= 0):
        return False
    ratio = a / b
    return abs(ratio - round(ratio)) <= 1e-9 * max(1.0, ratio)


def _n(p):
    return round(p["T_y"] / p["T_u"])


def _slots(p):
    return round(p["T_y"] / p["settle_pulse"])


def _stepping(p, holds):
    return p["T_step"] == 0 or holds(p)


ORACLE = {
    "T_y_multiple_of_T_u": lambda p: whole(p["T_y"], p["T_u"]),
    "T_y_at_least_T_u": lambda p: _n(p) >= 1,
    "n_fits_the_outputs": lambda p: _n(p) <= N_BUILT,
    "n_divides_the_outputs": lambda p: _n(p) > 0 and N_BUILT % _n(p) == 0,
    "conventional_single_rate": lambda p: p["method"] != 1 or _n(p) == 1,
    "L_multiple_of_T_u": lambda p: whole(p["L"], p["T_u"]),
    "settle_not_continuous": lambda p: not (p["settle"] and p["continuous_actuator"]),
    "pulse_cuts_T_y": lambda p: not p["settle"] or whole(p["T_y"], p["settle_pulse"]),
    "pulse_slots_at_least_one": lambda p: not p["settle"] or _slots(p) >= 1,
    "pulse_slots_multiple_of_n": lambda p: not p["settle"] or _slots(p) % _n(p) == 0,
    "pulse_slots_divide_the_outputs": lambda p: not p["settle"] or (
        _slots(p) > 0 and N_BUILT % _slots(p) == 0),
    "delay_states_fit_q": lambda p: round((p["L"] + p["extra_delay"]) / p["T_u"]) <= N_Q - 4,
    "extra_delay_multiple_of_T_u": lambda p: whole(p["extra_delay"], p["T_u"]),
    "some_delay": lambda p: round(p["L"] / p["T_u"]) + round(p["extra_delay"] / p["T_u"]) >= 1,
    "T_y_multiple_of_T_step": lambda p: _stepping(p, lambda p: whole(p["T_y"], p["T_step"])),
    "T_step_at_most_T_y": lambda p: _stepping(p, lambda p: round(p["T_y"] / p["T_step"]) >= 1),
    "T_u_multiple_of_T_step": lambda p: _stepping(p, lambda p: whole(p["T_u"], p["T_step"])),
    "T_step_steps_fit": lambda p: _stepping(
        p, lambda p: round(p["T_y"] / p["T_step"]) <= STEPS_MAX),
}

# -- the cases, generated from the table -----------------------------------------------------

#: Candidate values of every parameter a rule reads; those its own check refuses are dropped.
_REALS = (0.0, 1e-12, 1e-8, 0.0025, 0.003, 0.005, 0.00501, 0.0075, 0.01, 0.0123, 0.015, 0.02,
          0.025, 0.04, 0.1, 1.0)
_GRID = {"method": (1, 2, 3), "settle": (False, True), "continuous_actuator": (False, True)}


def candidates(name):
    values = _GRID.get(name, _REALS)
    out = []
    for x in values:
        try:
            check_parameters({name: x})
        except ValueError:
            continue
        out.append(x)
    return out


def failing(values):
    """The names of every rule that applies and does not hold."""
    return [r.name for r in RULES if r.applies(values) and not r.holds(values)]


def generate(rule):
    """Parameters from the defaults for which ``rule`` is the first failing rule.

    Changed in as few of the rule's own names as it takes (the case failing the fewest
    other rules); if every such change breaks an earlier rule too, one more value of the
    names that earlier rule reads is changed to repair it.
    """
    base = dict(DEFAULT_PARAMETERS)
    if rule.when is not None and rule.when.equal:
        base[rule.when.name] = type(base[rule.when.name])(rule.when.value)
    names = list(rule.names())
    grids = {n: [x for x in candidates(n) if rule.when is None or n != rule.when.name
                 or rule.when({n: x})] for n in names}
    index = RULES.index(rule)
    for repair in (False, True):
        for k in range(1, len(names) + 1):
            best = None
            for chosen in itertools.combinations(names, k):
                for values in itertools.product(*(grids[n] for n in chosen)):
                    case = {**base, **dict(zip(chosen, values))}
                    if not rule.applies(case) or rule.holds(case):
                        continue
                    tries = [case]
                    if repair:
                        earlier = [r for r in RULES[:index] if r.name in failing(case)]
                        tries = [{**case, name: x} for r in earlier for name in r.names()
                                 if name not in names for x in candidates(name)]
                    for trial in tries:
                        if first_failing(RULES, trial) is rule:
                            count = len(failing(trial))
                            if best is None or count < best[0]:
                                best = (count, trial)
            if best is not None:
                return best[1]
    raise AssertionError(f"no case breaks rule {rule.name} first")


@functools.lru_cache(maxsize=None)
def all_cases():
    """``{rule name: case}``, generated on first use (a few seconds: not at collection)."""
    return {rule.name: generate(rule) for rule in RULES}


IDS = [rule.name for rule in RULES]
#: The cases are generated once per process: this module's tests share one xdist worker.
pytestmark = pytest.mark.xdist_group("joint_rules")


def changed(case):
    return {k: v for k, v in case.items() if v != DEFAULT_PARAMETERS[k]}


# -- the table and its oracle -----------------------------------------------------------------

def test_every_rule_has_an_oracle_and_a_case():
    assert [r.name for r in RULES] == list(ORACLE)
    assert len({r.name for r in RULES}) == len(RULES)
    for rule in RULES:
        assert set(rule.names()) <= set(PARAMETERS)


@pytest.mark.parametrize("rule", RULES, ids=IDS)
def test_each_case_breaks_its_rule_by_hand_and_no_rule_before_it(rule):
    case = all_cases()[rule.name]
    check_parameters(case)                                 # every single value is legal
    assert not ORACLE[rule.name](case), changed(case)
    before = RULES[:RULES.index(rule)]
    assert all(ORACLE[r.name](case) for r in before), changed(case)


@pytest.mark.parametrize("rule", RULES, ids=IDS)
def test_the_table_agrees_with_the_oracles_on_every_case(rule):
    for name, case in all_cases().items():
        applies_and_holds = not rule.applies(case) or rule.holds(case)
        assert applies_and_holds == ORACLE[rule.name](case), (rule.name, name, changed(case))


#: What a period of 1e-12 s (needed to make a count round to 0) breaks downstream.
_LATER_WITH_TINY_PERIODS = {"delay_states_fit_q", "T_step_steps_fit"}


def test_most_cases_break_only_their_rule():
    # A case that breaks more rules than its own: the others are implied (a T_y / T_u
    # beyond the built n never divides it; n = 0 divides nothing).
    implied = {"T_y_at_least_T_u": {"n_divides_the_outputs"},
               "n_fits_the_outputs": {"n_divides_the_outputs"},
               "pulse_slots_at_least_one": {"pulse_slots_divide_the_outputs"},
               "T_y_multiple_of_T_step": {"T_u_multiple_of_T_step"}}
    for name, case in all_cases().items():
        others = set(failing(case)) - {name}
        assert others <= implied.get(name, set()) | _LATER_WITH_TINY_PERIODS, (name, others)


# -- the texts in full, in every build ---------------------------------------------------------

def expected_text(rule, case):
    """The rule's template filled by hand: %r repr, %d a whole number, %g 6 digits."""
    numbers = iter(arg(case) for arg in rule.args)
    out = []
    parts = re.split(r"(%[rdg%])", rule.text)
    for part in parts:
        if part == "%%":
            out.append("%")
        elif part in ("%r", "%d", "%g"):
            x = float(next(numbers))
            out.append(repr(x) if part == "%r" else str(int(x)) if part == "%d" else f"{x:.6g}")
        else:
            out.append(part)
    return "".join(out)


def core_text(case):
    params = {k: v for k, v in case.items() if k != "T_step"}
    with pytest.raises(ValueError) as info:
        MultirateController(settings_from_parameters(params, N_BUILT))
    return str(info.value)


def slave_text(case):
    slave = MultirateMPCController(instance_name="rules", resources="")
    slave.setup_experiment(0.0, None, None)
    slave.enter_initialization_mode()
    slave.set_by_name(**changed(case))
    with pytest.raises(FmuUsageError) as info:
        slave.exit_initialization_mode()
    prefix = "exit_initialization_mode: "
    assert str(info.value).startswith(prefix)
    return str(info.value)[len(prefix):]


@pytest.mark.parametrize("rule", RULES, ids=IDS)
def test_the_python_builds_refuse_each_case_with_the_rule_s_text_in_full(rule):
    case = all_cases()[rule.name]
    text = rule.message(case)
    assert text == expected_text(rule, case)
    assert slave_text(case) == text
    if rule not in T_STEP_RULES:                  # T_step is the FMU's own, not the core's
        assert core_text(case) == text


@pytest.fixture(scope="module")
def native_controller_fmu(native_fmus):
    fmu = ExtractedFmu(native_fmus[CONTROLLER])
    yield fmu
    fmu.cleanup()


@pytest.mark.native
def test_the_native_build_refuses_each_case_with_the_rule_s_text_in_full(native_controller_fmu):
    prefix = "[Error] fmi2ExitInitializationMode: "
    for rule in RULES:
        case = all_cases()[rule.name]
        error = refusal_at_instantiation(native_controller_fmu, changed(case), "rules")
        assert error.status == 3                          # fmi2Error
        assert error.log == [prefix + rule.message(case)], (rule.name, changed(case))


@pytest.mark.native
def test_config_h_carries_the_table_in_order(native_fmus):
    with zipfile.ZipFile(native_fmus[CONTROLLER]) as z:
        config = z.read("sources/config.h").decode()
    assert f"#define FMU_N_RULES {len(RULES)}" in config
    names = re.findall(r'"([A-Za-z_0-9]+)" \}', config.split("FMU_RULE_TABLE", 1)[1])
    assert names == [r.name for r in RULES]
    positions = [config.index(f'"{r.text}"') for r in RULES]  # texts: plain ASCII, no quotes
    assert positions == sorted(positions)
    assert "pulse slots that divides N = 4 (the outputs U[1..4])" in config   # the built n


# -- the vocabulary ---------------------------------------------------------------------------

def test_the_rules_of_the_core_leave_out_the_built_n_when_there_is_none():
    names = [r.name for r in settings_rules()]
    assert "n_fits_the_outputs" not in names and "pulse_slots_divide_the_outputs" not in names
    s = ControllerSettings(settle=True, settle_pulse=0.0025)        # 8 slots: no outputs limit
    assert s.pulse_slots() == 8
    with pytest.raises(ValueError, match=r"^settle_pulse = 0\.0025 s .* pulse slots that divides "
                                         r"N = 4 \(the outputs U\[1\.\.4\]\)$"):
        s.with_values(n_max=4).pulse_slots()
    with pytest.raises(ValueError) as info:
        ControllerSettings(settle=True, settle_pulse=0.0075).validate()
    assert str(info.value) == ("settle_pulse = 0.0075 s must cut T_y = 0.02 s into a whole "
                               "multiple of T_y / T_u = 4 pulse slots")


def test_each_relation_and_switch_means_what_it_says():
    a, b = var("a"), var("b")
    rules = [WholeMultiple("w", a, b, "w"), Divides("d", a, b, "d"), AtLeast("al", a, b, "al"),
             LessThan("lt", a, b, "lt"), GreaterThan("gt", a, b, "gt"), Equal("eq", a, b, "eq")]
    truth = {"w": lambda x, y: whole(x, y), "d": lambda x, y: whole(y, x),
             "al": lambda x, y: x >= y, "lt": lambda x, y: x < y, "gt": lambda x, y: x > y,
             "eq": lambda x, y: x == y}
    for x, y in itertools.product((0.0, 1.0, 2.0, 3.0, 6.0, 0.5, math.nan), repeat=2):
        for rule in rules:
            assert rule.holds({"a": x, "b": y}) == truth[rule.name](x, y), (rule.name, x, y)
    off = When("s", 0.0, equal=False)
    assert not off({"s": 0}) and off({"s": 2})
    guarded = AtLeast("g", a, 1, "a = %r must be >= 1 when s is on", (a,), When("s"))
    check_rules([guarded], {"a": 0.0, "s": False})
    with pytest.raises(ValueError, match=r"^a = 0\.0 must be >= 1 when s is on$"):
        check_rules([guarded], {"a": 0.0, "s": True})


def test_expressions_follow_ieee_arithmetic_and_round_half_to_even():
    x, y = var("x"), var("y")
    assert (x / y)({"x": 1.0, "y": 0.0}) == math.inf
    assert (x / y)({"x": -1.0, "y": 0.0}) == -math.inf
    assert math.isnan((x / y)({"x": 0.0, "y": 0.0}))
    assert [round_(x)({"x": v}) for v in (0.5, 1.5, 2.5, -0.5)] == [0.0, 2.0, 2.0, -0.0]
    assert (4 + round_((x + y) / const(0.005)))({"x": 0.02, "y": 0.005}) == 9.0
    assert (render("%r s, %d steps, %g, 100%%", [0.1, 7.0, 1 / 3])
            == "0.1 s, 7 steps, 0.333333, 100%")


def test_a_rule_is_refused_when_it_is_malformed():
    with pytest.raises(ValueError, match="placeholder %s"):
        AtLeast("bad", var("a"), 1, "a = %s", (var("a"),))
    with pytest.raises(ValueError, match="1 args"):
        AtLeast("bad", var("a"), 1, "a = %r and %r", (var("a"),))
    with pytest.raises(ValueError, match="not an identifier"):
        AtLeast("two words", var("a"), 1, "a")
