"""The FMU slave classes driven directly in Python, without building an FMU.

As PythonFMU's own tests do: each slave is instantiated like pythonfmu's C
layer would (keyword arguments ``instance_name``, ``resources``; without a
``logger`` it is not hosted, so a refused call raises ValueError with the FMU's
message instead of returning fmi2Fatal), and its FMI methods are called in
turn. The results are compared with the cores (plant_fmu.parameters' builders,
controller_fmu.controller) stepped by hand, and the rate transition with its
definition. Only the slaves' FMI methods and ``set_by_name``/``get_by_name``
are used.
"""

import json
import math
import re
from fractions import Fraction

import numpy as np
import pytest

from controller_fmu.controller import MultirateController, on_output_grid
from controller_fmu.parameters import settings_from_parameters
from controller_fmu.slave import N_BUILT, MultirateMPCController
from plant_fmu.nonlinear.slave import PneumaticIsolationTableNonlinear
from plant_fmu.parameters import build_nonlinear_plant, build_plant
from plant_fmu.slave import PneumaticIsolationTable
from plant_fmu.variables import OUTPUT_NAMES
from rate_transition_fmu.build_options import N_INPUTS
from rate_transition_fmu.slave import RateTransition

SLAVES = [PneumaticIsolationTable, PneumaticIsolationTableNonlinear, MultirateMPCController,
          RateTransition]
IDS = [cls.__name__ for cls in SLAVES]
MEASUREMENTS = ("z_meas", "dz_meas", "p_a_meas", "p_b_meas")
DIAGNOSTICS = ("J", "V", "dV", "branch", "iterations", "measurement_ok",
               "z_hat", "dz_hat", "p_a_hat", "p_b_hat")


def make(cls, name="dut"):
    return cls(instance_name=name, resources="")


def start(slave, params=None, start_time=0.0, stop_time=None):
    slave.setup_experiment(start_time, stop_time, None)
    slave.enter_initialization_mode()
    slave.set_by_name(**(params or {}))
    slave.exit_initialization_mode()


def step_size(cls):
    return cls.DEFAULT_EXPERIMENT["stepSize"]


def first(cls, causality, type_name="Real"):
    """Name of the first variable of ``causality`` and type."""
    return next(v.name for v in cls.VARIABLES if v.causality == causality and v.type == type_name)


def vr(cls, name):
    return cls.variable_index()[name]


# -- the state machine ------------------------------------------------------------------------
@pytest.mark.parametrize("cls", SLAVES, ids=IDS)
def test_each_call_is_allowed_only_in_its_fmi_states(cls):
    s = make(cls)
    out, inp, h = vr(cls, first(cls, "output")), first(cls, "input"), step_size(cls)
    with pytest.raises(ValueError, match="fmi2GetReal is not allowed in instantiated"):
        s.get_real([out])
    with pytest.raises(ValueError, match="fmi2Terminate is not allowed in instantiated"):
        s.terminate()
    with pytest.raises(ValueError, match="fmi2ExitInitializationMode is not allowed in "
                                         "instantiated"):
        s.exit_initialization_mode()
    assert s.do_step(0.0, h) is False                     # fmi2Discard: not in step mode
    s.setup_experiment(0.0, 2.0, None)
    s.setup_experiment(0.0, 1.0, None)                    # again: allowed while instantiated
    s.enter_initialization_mode()
    with pytest.raises(ValueError, match="fmi2EnterInitializationMode is not allowed in "
                                         "initialization mode"):
        s.enter_initialization_mode()
    with pytest.raises(ValueError, match="fmi2Terminate is not allowed in initialization mode"):
        s.terminate()
    initial = s.get_real([out])                           # the initial outputs
    assert s.do_step(0.0, h) is False
    s.exit_initialization_mode()
    assert s.get_real([out]) == initial
    for call in (lambda: s.setup_experiment(0.0, 1.0, None), s.enter_initialization_mode,
                 s.exit_initialization_mode):
        with pytest.raises(ValueError, match="is not allowed in step mode"):
            call()
    assert s.do_step(0.0, h) is True
    assert s.do_step(0.0, h) is False                     # not the end of the last step
    after = s.get_real([out])
    s.terminate()
    assert s.get_real([out]) == after                     # getters stay allowed
    with pytest.raises(ValueError, match="fmi2SetReal is not allowed in terminated"):
        s.set_by_name(**{inp: 0.0})
    assert s.do_step(h, h) is False
    with pytest.raises(ValueError, match="fmi2Terminate is not allowed in terminated"):
        s.terminate()
    assert s.get_real([out]) == after


@pytest.mark.parametrize("cls", SLAVES, ids=IDS)
def test_a_step_past_the_stop_time_or_of_no_length_is_refused_and_changes_nothing(cls):
    s = make(cls)
    h = step_size(cls)
    start(s, stop_time=2 * h)
    outputs = [v.name for v in cls.VARIABLES if v.causality == "output"]
    assert s.do_step(0.0, h)
    before = s.get_by_name(*outputs)
    assert s.do_step(h, 0.0) is False
    assert s.do_step(h, -h) is False
    assert s.do_step(h, 2 * h) is False                   # to 3 h, past stopTime = 2 h
    assert s.get_by_name(*outputs) == before
    assert s.do_step(h, h) is True


@pytest.mark.parametrize("cls", SLAVES, ids=IDS)
def test_refused_sets_name_the_variable_and_change_nothing(cls):
    s = make(cls)
    inp, out = first(cls, "input"), first(cls, "output")
    fixed = next(v.name for v in cls.VARIABLES if v.causality == "parameter"
                 and v.variability != "tunable" and v.type == "Real")
    s.setup_experiment(0.0, None, None)
    s.enter_initialization_mode()
    value = s.get_by_name(fixed)
    with pytest.raises(ValueError, match=re.escape(f"{fixed} = 1e+300")):
        s.set_by_name(**{fixed: 1e300})                   # beyond its bound
    assert s.get_by_name(fixed) == value
    s.exit_initialization_mode()
    if cls is not MultirateMPCController:     # its measurements take any value (bad: valves shut)
        value = s.get_by_name(inp)
        with pytest.raises(ValueError, match=re.escape(f"{inp} = 1e+300")):
            s.set_by_name(**{inp: 1e300})                 # the step-mode fast path
        assert s.get_by_name(inp) == value
    with pytest.raises(ValueError, match=re.escape(f"{out} is an output and cannot be set")):
        s.set_by_name(**{out: 0.0})
    fixed_value = s.get_by_name(fixed)
    with pytest.raises(ValueError, match=re.escape(f"{fixed} is a fixed parameter")):
        s.set_by_name(**{fixed: fixed_value[0] * 2 + 1e-3})
    assert s.get_by_name(fixed) == fixed_value
    with pytest.raises(ValueError, match=re.escape(f"valueReference {vr(cls, inp)} is {inp}, "
                                                   f"of type Real, not Integer")):
        s.set_integer([vr(cls, inp)], [1])
    with pytest.raises(ValueError, match="no variable with valueReference"):
        s.set_real([len(cls.VARIABLES) + 5], [0.0])
    with pytest.raises(KeyError, match="no_such_variable"):
        s.set_by_name(no_such_variable=1.0)
    assert s.do_step(0.0, step_size(cls)) is True         # still usable


# -- the plants against their cores --------------------------------------------------------------
PLANTS = [(PneumaticIsolationTable, build_plant, {"L": 0.012}),
          (PneumaticIsolationTableNonlinear, build_nonlinear_plant, {})]


def commands(n, seed):
    rng = np.random.default_rng(seed)
    return rng.choice([0.0, 2.7e-4, -2.57e-4], size=n).tolist()


@pytest.mark.parametrize("cls, builder, extra", PLANTS, ids=["linear", "nonlinear"])
def test_a_plant_slave_gives_what_its_core_gives_step_by_step(cls, builder, extra):
    params = {"sensor_noise": True, "seed": 11, "impulse_time": 0.031, "z0": 1e-4, **extra}
    steps = [0.005] * 12 + [0.0025, 0.0075, 0.01, 0.001]          # variable steps are allowed
    us = commands(len(steps), 3)
    s = make(cls)
    s.setup_experiment(0.25, None, None)
    s.enter_initialization_mode()
    s.set_by_name(**params)
    during = s.get_real([vr(cls, name) for name in OUTPUT_NAMES])    # the InitialUnknowns
    s.exit_initialization_mode()

    sim, sensors = builder(params, t0=0.25)
    expected = [sim.x.tolist() + sensors.measure(sim.x).tolist() + [sim.u_act]]
    got = [s.get_by_name(*OUTPUT_NAMES)]
    t = 0.25
    for h, u in zip(steps, us):
        s.set_by_name(u=u, f_d=-0.5 if t < 0.27 else 0.0)
        assert s.do_step(t, h) is True
        sim.advance(t + h, u, -0.5 if t < 0.27 else 0.0)
        expected.append(sim.x.tolist() + sensors.measure(sim.x).tolist() + [sim.u_act])
        got.append(s.get_by_name(*OUTPUT_NAMES))
        t += h
    assert during == got[0]                               # what exit publishes
    assert got == expected
    got = np.array(got)
    assert np.abs(got[:, 0]).max() > 1e-4                  # the table moved
    assert (got[:, 4] != got[:, 0]).all()                  # noisy sensors


def test_tunable_noise_takes_effect_at_the_next_step():
    s = make(PneumaticIsolationTable)
    start(s, {"seed": 2})
    assert s.do_step(0.0, 0.005)
    assert s.get_by_name("z_meas") == s.get_by_name("z")
    s.set_by_name(sensor_noise=True, sigma_z=1e-3)
    assert s.do_step(0.005, 0.005)
    z, z_meas = s.get_by_name("z", "z_meas")
    assert z_meas != z and abs(z_meas - z) < 1e-2


# -- the controller against its core -------------------------------------------------------------
def measurements(n, seed, nan_at=()):
    rng = np.random.default_rng(seed)
    ys = rng.normal(0, [3e-4, 2e-2, 300, 100], (n, 4))
    for k in nan_at:
        ys[k, 0] = math.nan
    return ys


@pytest.mark.parametrize("params", [{}, {"method": 3}, {"kalman": True},
                                    {"T_y": 0.01, "T_u": 0.01, "method": 1}],
                         ids=["proposed", "exact", "kalman", "conventional"])
def test_the_controller_slave_publishes_its_cores_decisions(params):
    T_y = params.get("T_y", 0.02)
    ys = measurements(15, 7, nan_at=(6,))
    s = make(MultirateMPCController)
    start(s, params)
    core = MultirateController(settings_from_parameters({"T_y": T_y, **params}, N_BUILT))
    U_names = [f"U[{j}]" for j in range(1, N_BUILT + 1)]
    assert s.get_by_name(*U_names) == [0.0] * N_BUILT       # nothing measured yet
    acted = 0
    for k, y in enumerate(ys):
        s.set_by_name(**dict(zip(MEASUREMENTS, y.tolist())))
        assert s.do_step(k * T_y, T_y) is True
        d = core.decide(y)
        U = on_output_grid(d.U, N_BUILT)
        assert s.get_by_name(*U_names) == U, k
        assert s.get_by_name("u") == [U[0]]
        assert s.get_by_name(*DIAGNOSTICS) == [d.J, d.V, d.dV, d.branch, d.iterations,
                                               core.measurement_ok, *core.estimate.tolist()], k
        acted += any(U)
    assert s.get_by_name("measurement_ok") == [True]
    assert acted >= 5                                      # the decisions varied


def test_the_controller_stepped_every_t_u_outputs_each_command_in_its_step():
    T_y, T_u = 0.02, 0.005
    ys = measurements(6, 9)
    s = make(MultirateMPCController)
    start(s, {"T_step": T_u})
    core = MultirateController(settings_from_parameters({"T_y": T_y}, N_BUILT))
    per = 4
    k = 0
    for i, y in enumerate(ys):
        decision = None
        for phase in range(per):
            # measurements are read only at the start of a period
            y_set = y if phase == 0 else y + 1.0
            s.set_by_name(**dict(zip(MEASUREMENTS, y_set.tolist())))
            assert s.do_step(k * T_u, T_u) is True
            if phase == 0:
                decision = core.decide(y).U.tolist()
            assert s.get_by_name("u") == [decision[phase * core.n // per]], (i, phase)
            k += 1
    assert s.do_step(k * T_u, T_y) is False               # only T_step


def test_the_controller_refuses_a_step_other_than_t_y():
    s = make(MultirateMPCController)
    start(s)
    before = s.get_by_name("U[1]", "J")
    assert s.do_step(0.0, 0.01) is False
    assert s.get_by_name("U[1]", "J") == before
    assert s.do_step(0.0, 0.02) is True


# -- the rate transition by its definition -------------------------------------------------------
@pytest.mark.parametrize("h", [0.005, 0.01, 0.02, 0.0025])
def test_the_rate_transition_outputs_the_latched_element_of_each_step(h):
    T_y = 0.02
    s = make(RateTransition)
    start(s, {"T_y": T_y})
    per = round(T_y / h)
    rng = np.random.default_rng(5)
    n_steps = 3 * per
    offered = rng.uniform(-1e-3, 1e-3, (n_steps, N_INPUTS))   # new inputs before every step
    got = []
    for k in range(n_steps):
        s.set_by_name(**{f"U[{j + 1}]": float(offered[k, j]) for j in range(N_INPUTS)})
        assert s.do_step(k * h, h) is True
        got.append(s.get_by_name("u")[0])
    for k in range(n_steps):
        period_start = k - k % per                # the inputs latched at the period's start
        # the element whose part [j, j + 1) T_y / N of the period holds the step's start
        j = math.floor(Fraction(k % per) * Fraction(h) / (Fraction(T_y) / N_INPUTS))
        assert got[k] == offered[period_start, j], k


def test_the_rate_transition_keeps_the_first_step_size():
    s = make(RateTransition)
    start(s, {"T_y": 0.02})
    assert s.do_step(0.0, 0.003) is False                 # does not divide T_y
    assert s.do_step(0.0, 0.005) is True
    assert s.do_step(0.005, 0.01) is False                # must stay 5 ms
    assert s.do_step(0.005, 0.005) is True


# -- saved states -------------------------------------------------------------------------------
def drive(slave, cls, k0, n, rng_seed):
    """Steps ``k0 .. k0 + n - 1`` with seeded inputs; the outputs after each."""
    h = step_size(cls)
    inputs = [v.name for v in cls.VARIABLES if v.causality == "input" and v.type == "Real"]
    outputs = [v.name for v in cls.VARIABLES if v.causality == "output"]
    rng = np.random.default_rng(rng_seed)
    rows = []
    for k in range(k0, k0 + n):
        values = {}
        for name in inputs:
            if name == "f_d":
                values[name] = 0.0
            elif name.endswith("_meas"):
                values[name] = float(rng.normal(0, {"z_meas": 3e-4, "dz_meas": 2e-2,
                                                    "p_a_meas": 300, "p_b_meas": 100}[name]))
            else:
                values[name] = float(rng.choice([0.0, 2.7e-4, -2.57e-4]))
        slave.set_by_name(**values)
        assert slave.do_step(k * h, h) is True
        rows.append(slave.get_by_name(*outputs))
    return rows


PARAMS = {PneumaticIsolationTable: {"sensor_noise": True, "seed": 4},
          PneumaticIsolationTableNonlinear: {"sensor_noise": True, "seed": 4},
          MultirateMPCController: {"kalman": True}, RateTransition: {"T_y": 0.02}}


@pytest.mark.parametrize("cls", SLAVES, ids=IDS)
def test_a_saved_state_replays_the_run_in_the_same_and_in_a_fresh_instance(cls):
    s = make(cls)
    start(s, PARAMS[cls], stop_time=10.0)
    drive(s, cls, 0, 5, 1)
    outputs = [v.name for v in cls.VARIABLES if v.causality == "output"]
    at_saved = s.get_by_name(*outputs)
    state = s._get_fmu_state()
    rows = drive(s, cls, 5, 12, 2)
    assert rows[-1] != at_saved
    s._set_fmu_state(state)
    assert s.get_by_name(*outputs) == at_saved
    assert drive(s, cls, 5, 12, 2) == rows                 # bit for bit

    data = cls._fmu_state_to_bytes(state)
    assert json.loads(data)                                # plain JSON
    fresh = make(cls, "fresh")                             # never initialized
    fresh._set_fmu_state(cls._fmu_state_from_bytes(data))
    assert fresh.get_by_name(*outputs) == at_saved
    assert drive(fresh, cls, 5, 12, 2) == rows
    fresh.terminate()
    s.terminate()


@pytest.mark.parametrize("cls", SLAVES, ids=IDS)
def test_a_bad_saved_state_is_refused_by_name_and_changes_nothing(cls):
    s = make(cls)
    start(s, PARAMS[cls])
    drive(s, cls, 0, 3, 1)
    outputs = [v.name for v in cls.VARIABLES if v.causality == "output"]
    good = json.loads(cls._fmu_state_to_bytes(s._get_fmu_state()))
    before = s.get_by_name(*outputs)
    cases = {"time": ("x", "time = 'x' is not a number"),
             "fmi_state": ("running", "fmi_state = 'running'"),
             "values": ([0.0], "values is not a list of"),
             "core": ([1, 2], "core = [1, 2] is not a dict")}
    for field, (value, words) in cases.items():
        bad = {**good, field: value}
        with pytest.raises(ValueError, match="fmi2SetFMUstate") as info:
            s._set_fmu_state(bad)
        assert words in str(info.value), field
    with pytest.raises(ValueError, match="not a state of this FMU"):
        s._set_fmu_state(cls._fmu_state_from_bytes(b"[1, 2]"))
    with pytest.raises(ValueError, match="not a serialized state"):
        s._set_fmu_state(cls._fmu_state_from_bytes(b"\xff\x00"))
    other = next(c for c in SLAVES if c is not cls)
    with pytest.raises(ValueError, match=f"a state of '{other.__name__}'"):
        s._set_fmu_state({**good, "model": other.__name__})
    assert s.get_by_name(*outputs) == before
    assert drive(s, cls, 3, 2, 1)                          # and it goes on
