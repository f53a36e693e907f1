"""The nonlinear plant's joint parameter rules: one table, the same refusals in full in every build.

Each rule of :data:`plant_fmu.variables.NONLINEAR_RULES` (``r_lam`` above ``b``,
``P_s`` above the equilibrium pressure ``P0``, the valve lag within the delay
that includes it) is broken by cases that break it alone, judged by an oracle
written here with plain arithmetic, and refused with the same text, compared
in full with the words written out here, by the rule table, the Python core
(:class:`NonlinearParameters`, :func:`build_nonlinear_plant`,
:func:`check_valve_lag`), the pythonfmu slave in process and the native FMU
(its rules generated into config.h, applied by the layer's fmu_check_rules).
The cases just on the legal side of each rule are accepted by every build.
"""

import math
import re
import zipfile

import pytest

from cosim.host.fmi import ExtractedFmu, FmuInstance
from fmu_support.fmi_states import FmuUsageError
from helpers import NONLINEAR, PLANT, refusal_at_instantiation
from plant_fmu.nonlinear.plant import DEFAULT_NONLINEAR_PARAMETERS, NonlinearParameters
from plant_fmu.nonlinear.slave import PneumaticIsolationTableNonlinear
from plant_fmu.parameters import (NONLINEAR_DEFAULT_PARAMETERS, build_nonlinear_plant,
                                  check_valve_lag, physical_parameters)
from plant_fmu.nonlinear.physical import PHYSICAL_NAMES, PHYSICAL_RULES, VALVE_LAG_RULES
from plant_fmu.variables import NONLINEAR_RULES, NONLINEAR_VARIABLES, check_parameters

DEFAULTS = NONLINEAR_DEFAULT_PARAMETERS
#: The default equilibrium pressure, computed here [Pa].
P0 = DEFAULTS["P_atm"] + DEFAULTS["m"] * DEFAULTS["g"] / DEFAULTS["A_e"]


def _p0(p):
    return p["P_atm"] + p["m"] * p["g"] / p["A_e"]


#: Each rule by hand: whether it holds for the parameters p.
ORACLE = {
    "r_lam_above_b": lambda p: p["b"] < p["r_lam"],
    "supply_above_equilibrium": lambda p: p["P_s"] > _p0(p),
    "valve_lag_within_L": lambda p: not p["tau_v_in_L"] or p["tau_v"] <= p["L"],
}

#: The refusals in the words users read, written out here (the texts the plant had before
#: its rules were a table).
WORDS = {
    "r_lam_above_b": lambda p: (f"nonlinear plant parameter r_lam must be in "
                                f"(b = {p['b']!r}, 1), got {p['r_lam']!r}"),
    "supply_above_equilibrium": lambda p: (
        f"nonlinear plant parameter P_s = {p['P_s']!r} Pa must exceed the equilibrium "
        f"pressure P0 = P_atm + m g / A_e = {_p0(p)!r} Pa, or the supply valve cannot fill "
        f"the spring"),
    "valve_lag_within_L": lambda p: (
        f"the valve lag tau_v = {p['tau_v']:g} s is longer than the transport delay "
        f"L = {p['L']:g} s that includes it (tau_v_in_L = true): the command's own delay "
        f"L - tau_v would be negative; make tau_v <= L, or set tau_v_in_L = false to add the "
        f"lag on top of L"),
}

#: Changes of the defaults that break one rule alone: (rule, id, changes).
BROKEN = [
    ("r_lam_above_b", "r_lam below b", {"r_lam": 0.4}),
    ("r_lam_above_b", "r_lam equal to b", {"b": 0.3, "r_lam": 0.3}),
    ("r_lam_above_b", "b near 1 above r_lam", {"b": 0.999, "r_lam": 0.99}),
    ("supply_above_equilibrium", "P_s just below P0", {"P_s": P0 * (1 - 1e-6)}),
    ("supply_above_equilibrium", "P_s equal to P0", {"P_s": P0}),
    # 100 kg on the spring: m g / A_e = 525 kPa, P0 above the 600 kPa supply.
    ("supply_above_equilibrium", "a heavier table", {"m": 100.0}),
    ("valve_lag_within_L", "tau_v beyond L", {"tau_v": 0.03}),
    ("valve_lag_within_L", "L just below tau_v", {"tau_v": 0.021, "L": 0.0205}),
    ("valve_lag_within_L", "no delay, some lag", {"L": 0.0, "tau_v": 1.5e-7}),
]
#: Changes on the legal side of each rule, just: accepted by every build.
LEGAL = [
    ("r_lam just above b", {"r_lam": math.nextafter(DEFAULTS["b"], 1.0)}),
    ("P_s just above P0", {"P_s": math.nextafter(P0, math.inf)}),
    ("tau_v equal to L", {"tau_v": 0.02, "L": 0.02}),
    ("tau_v beyond L on top of it", {"tau_v": 0.03, "tau_v_in_L": False}),
]
BROKEN_IDS = [case_id for _, case_id, _ in BROKEN]
LEGAL_IDS = [case_id for case_id, _ in LEGAL]
RULE = {rule.name: rule for rule in NONLINEAR_RULES}


def case_of(changes):
    return {**DEFAULTS, **changes}


def failing(values):
    return [r.name for r in NONLINEAR_RULES if r.applies(values) and not r.holds(values)]


# -- the table and its oracle -----------------------------------------------------------------

def test_the_table_is_the_physical_rules_then_the_valve_lag_over_parameters():
    assert NONLINEAR_RULES == PHYSICAL_RULES + VALVE_LAG_RULES
    assert [r.name for r in NONLINEAR_RULES] == list(ORACLE) == list(WORDS)
    parameters = {v.name for v in NONLINEAR_VARIABLES if v.causality == "parameter"}
    for rule in NONLINEAR_RULES:
        assert set(rule.names()) <= parameters
    # The physical rules read physical parameters only: NonlinearParameters can apply them.
    for rule in PHYSICAL_RULES:
        assert set(rule.names()) <= set(PHYSICAL_NAMES)
    assert PneumaticIsolationTableNonlinear.RULES == NONLINEAR_RULES
    assert ORACLE and all(ORACLE[name](DEFAULTS) for name in ORACLE)


@pytest.mark.parametrize("name, case_id, changes", BROKEN, ids=BROKEN_IDS)
def test_each_case_breaks_its_rule_alone_by_hand_and_by_the_table(name, case_id, changes):
    case = case_of(check_parameters(NONLINEAR_VARIABLES, changes))   # each value alone legal
    assert [n for n in ORACLE if not ORACLE[n](case)] == [name]
    assert failing(case) == [name]


@pytest.mark.parametrize("case_id, changes", LEGAL, ids=LEGAL_IDS)
def test_the_cases_at_each_boundary_hold_by_hand_and_by_the_table(case_id, changes):
    case = case_of(check_parameters(NONLINEAR_VARIABLES, changes))
    assert all(ORACLE[n](case) for n in ORACLE)
    assert failing(case) == []


# -- the texts in full, in every Python entry ---------------------------------------------------

def slave(changes):
    s = PneumaticIsolationTableNonlinear(instance_name="rules", resources="")
    s.setup_experiment(0.0, None, None)
    s.enter_initialization_mode()
    s.set_by_name(**changes)
    return s


def slave_text(changes):
    with pytest.raises(FmuUsageError) as info:
        slave(changes).exit_initialization_mode()
    prefix = "exit_initialization_mode: "
    assert str(info.value).startswith(prefix)
    return str(info.value)[len(prefix):]


def raised(call, *args):
    with pytest.raises(ValueError) as info:
        call(*args)
    return str(info.value)


@pytest.mark.parametrize("name, case_id, changes", BROKEN, ids=BROKEN_IDS)
def test_the_python_builds_refuse_each_case_with_the_rule_s_text_in_full(name, case_id, changes):
    case = case_of(changes)
    text = WORDS[name](case)
    assert RULE[name].message(case) == text
    assert raised(build_nonlinear_plant, changes) == text
    assert slave_text(changes) == text
    if name in {r.name for r in PHYSICAL_RULES}:
        # A direct construction of the physical parameters judges them as well.
        physical = {n: float(case[n]) for n in PHYSICAL_NAMES}
        assert raised(lambda: NonlinearParameters(**physical)) == text
        assert raised(physical_parameters, case) == text
    else:
        assert raised(check_valve_lag, case) == text
        physical_parameters(case)                     # no physical rule is broken


@pytest.mark.parametrize("case_id, changes", LEGAL, ids=LEGAL_IDS)
def test_the_python_builds_accept_the_boundary_cases(case_id, changes):
    simulator, _ = build_nonlinear_plant(changes)
    assert simulator.t == 0.0
    slave(changes).exit_initialization_mode()
    check_valve_lag(case_of(changes))


def test_the_valve_lag_rule_is_off_without_its_switch_and_for_the_linear_plant():
    lag = {**DEFAULTS, "tau_v": 0.03}
    check_valve_lag(lag, model="linear")              # the linear plant has no valve lag
    old = {k: v for k, v in lag.items() if k != "tau_v_in_L"}
    check_valve_lag(old)                              # built before tau_v_in_L: lag on top
    with pytest.raises(ValueError, match=r"^the valve lag tau_v = 0\.03 s is longer"):
        check_valve_lag(lag)
    # The switch is on for any non-zero value, as the FMUs read a Boolean.
    assert not VALVE_LAG_RULES[0].holds(lag) and VALVE_LAG_RULES[0].applies(lag)
    assert VALVE_LAG_RULES[0].applies({**lag, "tau_v_in_L": 2})
    assert not VALVE_LAG_RULES[0].applies({**lag, "tau_v_in_L": False})


def test_the_default_parameters_construct():
    assert physical_parameters(DEFAULTS) == DEFAULT_NONLINEAR_PARAMETERS


# -- the native build --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def native_nonlinear_fmu(native_fmus):
    fmu = ExtractedFmu(native_fmus[NONLINEAR])
    yield fmu
    fmu.cleanup()


@pytest.mark.native
def test_the_native_build_refuses_each_case_with_the_rule_s_text_in_full(native_nonlinear_fmu):
    prefix = "[Error] fmi2ExitInitializationMode: "
    for name, case_id, changes in BROKEN:
        error = refusal_at_instantiation(native_nonlinear_fmu, changes, "rules")
        assert error.status == 3                          # fmi2Error
        assert error.log == [prefix + WORDS[name](case_of(changes))], case_id


@pytest.mark.native
def test_the_native_build_accepts_the_boundary_cases(native_nonlinear_fmu):
    for case_id, changes in LEGAL:
        inst = FmuInstance(native_nonlinear_fmu, "rules")
        try:
            inst.instantiate(parameters=changes)
        finally:
            inst.free()


@pytest.mark.native
def test_config_h_carries_the_table_in_order(native_fmus):
    with zipfile.ZipFile(native_fmus[NONLINEAR]) as z:
        config = z.read("sources/config.h").decode()
    assert f"#define FMU_N_RULES {len(NONLINEAR_RULES)}" in config
    names = re.findall(r'"([A-Za-z_0-9]+)" \}', config.split("FMU_RULE_TABLE", 1)[1])
    assert names == [r.name for r in NONLINEAR_RULES]
    positions = [config.index(f'"{r.text}"') for r in NONLINEAR_RULES]   # plain ASCII texts
    assert positions == sorted(positions)
    # The model applies the table, and no text of a rule is written in its C by hand.
    with zipfile.ZipFile(native_fmus[NONLINEAR]) as z:
        model = z.read("sources/model.c").decode()
    assert "fmu_check_rules(RULES, FMU_N_RULES" in model
    for rule in NONLINEAR_RULES:
        assert rule.text.split(" = ")[0] not in model, rule.name
    # The linear plant has no joint rules.
    with zipfile.ZipFile(native_fmus[PLANT]) as z:
        assert "#define FMU_N_RULES 0" in z.read("sources/config.h").decode()
