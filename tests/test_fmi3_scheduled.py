"""The controller's FMI 3.0 Scheduled Execution interface: the clock ``decide`` of T_y.

The controller FMU (``build/fmus/fmi3/MultirateMPCController.fmu``) offers Scheduled
Execution beside co-simulation: a periodic input clock ``decide`` whose interval is the
parameter ``T_y`` (``intervalVariability="fixed"``), every output clocked by it, and
``fmi3ActivateModelPartition(decide, t)`` making one decision at each tick. What is
compared: the co-simulation instance of the same FMU stepped by ``T_y`` (the same
decisions, bit for bit) and the FMI 2.0 native runs of the paper's scenarios
(:func:`cosim.host.scheduled.run_scheduled` against :func:`cosim.host.fmus.run_cosim`).
Every refused call is fmi3Error with a message naming the call and the value, the
instance unchanged (its later decisions equal an undisturbed instance's).
"""

import ctypes
import json
import math
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi3 import FMU3ScheduledExecution, FMU3Slave, fmi3LogMessageCallback
from fmpy.validation import validate_fmu

from cosim.host.errors import FmuFileError
from cosim.host.fmi3 import run_cosim3
from cosim.host.fmus import FmuPair, run_cosim
from cosim.host.scheduled import run_scheduled
from cosim.paper.scenarios import SCENARIOS
from controller_fmu.variables import MEASURED
from helpers import CONTROLLER, NATIVE_MODELS, PLANT
from test_cli import assert_one_line_error, cosim, env  # noqa: F401  (env: a fixture)
from test_fmi3_cli import built3, run as run_cli  # noqa: F401  (built3: a fixture)

pytestmark = pytest.mark.native

OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
CHANGED, UNCHANGED = 2, 1          # fmi3IntervalChanged, fmi3IntervalUnchanged
MEASUREMENTS = [f"{name}_meas" for name, _, _ in MEASURED]
#: Measurements that make the controller act (a displaced table): z [m], dz [m/s], p [Pa].
DISPLACED = [2e-4, -1e-3, 30.0, 5.0]


class Instance:
    """One instance of the controller through fmpy (Scheduled Execution or co-simulation)."""

    def __init__(self, path, tmp, scheduled=True, name="c"):
        self.dir = Path(tmp) / f"{Path(path).stem}-{name}"
        if not self.dir.exists():
            with zipfile.ZipFile(path) as z:
                z.extractall(self.dir)
        self.md = read_model_description(str(path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.clock = self.vars["decide"].valueReference
        self.log = []
        self.callback = fmi3LogMessageCallback(
            lambda env, status, category, message: self.log.append((status, message.decode())))
        cls = FMU3ScheduledExecution if scheduled else FMU3Slave
        self.fmu = cls(guid=self.md.guid, unzipDirectory=str(self.dir),
                       modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(loggingOn=True, logMessage=self.callback)
        self.raw = self.fmu._functions

    def call(self, fn, *args):
        return self.raw[fn](self.fmu.component, *args)

    def vr(self, *names):
        return (ctypes.c_uint32 * len(names))(*[self.vars[n].valueReference for n in names])

    def set(self, **values):
        names = list(values)
        buf = (ctypes.c_double * len(names))(*values.values())
        assert self.call("fmi3SetFloat64", self.vr(*names), len(names), buf, len(names)) == OK, \
            self.log[-1:]

    def enter(self, stop=None, **params):
        self.set(**params) if params else None
        assert self.call("fmi3EnterInitializationMode", False, 0.0, 0.0, stop is not None,
                         0.0 if stop is None else stop) == OK, self.log[-1:]

    def start(self, stop=None, **params):
        self.enter(stop, **params)
        assert self.call("fmi3ExitInitializationMode") == OK, self.log[-1:]

    def outputs(self):
        """Every Float64 output's values, an array's elements in order."""
        names = [v.name for v in self.md.modelVariables
                 if v.causality == "output" and v.type == "Float64"]
        n = sum(math.prod(int(d.start) for d in self.vars[name].dimensions) for name in names)
        out = (ctypes.c_double * n)()
        assert self.call("fmi3GetFloat64", self.vr(*names), len(names), out, n) == OK, \
            self.log[-1:]
        return list(out)

    def activate(self, t, vr=None):
        return self.call("fmi3ActivateModelPartition", self.clock if vr is None else vr, t)

    def step(self, t, h):
        flags = [ctypes.c_bool() for _ in range(3)]
        last = ctypes.c_double()
        return self.call("fmi3DoStep", t, h, True, *[ctypes.byref(f) for f in flags],
                         ctypes.byref(last))

    def interval(self, name="decide"):
        value, qualifier = (ctypes.c_double * 1)(), (ctypes.c_int * 1)()
        status = self.call("fmi3GetIntervalDecimal", self.vr(name), 1, value, qualifier)
        return status, value[0], qualifier[0]

    def last(self):
        return self.log[-1][1] if self.log else ""

    def free(self):
        if self.fmu.component:
            self.raw["fmi3FreeInstance"](self.fmu.component)
            self.fmu.component = None
        self.fmu.freeLibrary()


@pytest.fixture
def controller(fmi3_fmus, tmp_path):
    made = []

    def make(scheduled=True, name="c"):
        inst = Instance(fmi3_fmus[CONTROLLER], tmp_path, scheduled, name)
        made.append(inst)
        return inst
    yield make
    for inst in made:
        inst.free()


def decisions(inst, times, activate):
    """The outputs after each decision at `times`, the measurements DISPLACED scaled by k."""
    out = []
    for k, t in enumerate(times):
        inst.set(**{m: x * (-1) ** k for m, x in zip(MEASUREMENTS, DISPLACED)})
        assert activate(t) == OK, inst.log[-1:]
        out.append(inst.outputs())
    return out


# -- the description --------------------------------------------------------------------------

def test_the_controller_has_a_scheduled_execution_interface_and_a_clock_of_T_y(fmi3_fmus):
    path = fmi3_fmus[CONTROLLER]
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path), validate=True)
    se, cs = md.scheduledExecution, md.coSimulation
    assert se is not None and cs is not None                    # both interfaces, one FMU
    assert se.modelIdentifier == cs.modelIdentifier
    assert se.canGetAndSetFMUstate == cs.canGetAndSetFMUstate
    variables = {v.name: v for v in md.modelVariables}
    clocks = [v for v in md.modelVariables if v.type == "Clock"]
    assert [c.name for c in clocks] == ["decide"]
    decide = clocks[0]
    assert (decide.causality, decide.variability, decide.intervalVariability) == (
        "input", "discrete", "fixed")
    with zipfile.ZipFile(path) as z:        # (fmpy 0.3.32 reads neither attribute)
        xml = ElementTree.fromstring(z.read("modelDescription.xml"))
    attrib = xml.find("ModelVariables/Clock").attrib
    assert float(attrib["intervalDecimal"]) == float(variables["T_y"].start) == 0.02
    assert attrib["priority"] == "0"
    assert decide.valueReference == variables["time"].valueReference + 1
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert len(outputs) > 4 and all(v.clocks == [decide] for v in outputs)
    assert {o.variable.name for o in md.outputs} == {v.name for v in outputs}
    assert all([d.name for d in o.dependencies] == ["decide"] for o in md.outputs)
    assert md.initialUnknowns == []                             # clocked: none (FMI 3.0)
    for model in set(NATIVE_MODELS) - {CONTROLLER}:
        other = read_model_description(str(fmi3_fmus[model]))
        assert other.scheduledExecution is None, model
        assert not [v for v in other.modelVariables if v.type == "Clock"], model


# -- the partition: one decision, the co-simulation step's --------------------------------------

@pytest.mark.parametrize("T_y, T_u", [(0.02, 0.005), (0.04, 0.01)])
def test_each_activation_is_the_decision_of_a_co_simulation_step_bit_for_bit(controller, T_y,
                                                                             T_u):
    se, cs = controller(True, "se"), controller(False, "cs")
    se.enter(T_y=T_y, T_u=T_u)
    assert se.interval() == (OK, T_y, CHANGED)                  # follows T_y, known in init
    assert se.call("fmi3ExitInitializationMode") == OK
    assert se.interval() == (OK, T_y, UNCHANGED)                # fixed after initialization
    assert se.activate(T_y / 2) == ERROR and f"T_y = {T_y!r} s" in se.last()
    cs.start(T_y=T_y, T_u=T_u)
    times = [k * T_y for k in range(12)]
    got = decisions(se, times, se.activate)
    ref = decisions(cs, times, lambda t: cs.step(t, T_y))
    assert got == ref
    assert any(row[0] != 0.0 for row in ref)                    # the controller acted
    shift = (ctypes.c_double * 1)(-1.0)
    assert se.call("fmi3GetShiftDecimal", se.vr("decide"), 1, shift) == OK and shift[0] == 0.0


def test_every_paper_scenario_by_scheduled_execution_equals_co_simulation_bit_for_bit(
        fmi3_fmus, native_fmus):
    pair = FmuPair(native_fmus[PLANT], native_fmus[CONTROLLER])
    cases = 0
    try:
        for name, scenario in SCENARIOS.items():
            for case in scenario.cases:
                if case.controller is None:
                    continue
                plant = {**case.plant, "seed": 1}
                ref = run_cosim(case.schedule, pair.plant, pair.controller, plant,
                                case.controller)
                got = run_scheduled(case.schedule, fmi3_fmus[PLANT], fmi3_fmus[CONTROLLER],
                                    plant, case.controller)
                assert list(got) == list(ref), case.key
                for channel in ref:
                    assert np.array_equal(got[channel], ref[channel], equal_nan=True), (
                        name, case.key, channel)
                assert np.count_nonzero(ref["U[1]"]) > 0, case.key
                cases += 1
        # and the FMI 3.0 co-simulation run of the impulse scenario
        case = SCENARIOS["impulse"].cases[0]
        plant = {**case.plant, "seed": 1}
        ref = run_cosim3(case.schedule, fmi3_fmus[PLANT], fmi3_fmus[CONTROLLER], plant,
                         case.controller)
        got = run_scheduled(case.schedule, fmi3_fmus[PLANT], fmi3_fmus[CONTROLLER], plant,
                            case.controller)
        assert all(np.array_equal(got[c], ref[c], equal_nan=True) for c in ref)
    finally:
        pair.close()
    assert cases >= 5


def test_the_loop_refuses_a_controller_without_scheduled_execution(fmi3_fmus):
    case = SCENARIOS["impulse"].cases[0]
    with pytest.raises(FmuFileError, match="has no <ScheduledExecution> element"):
        run_scheduled(case.schedule, fmi3_fmus[PLANT], fmi3_fmus[PLANT], case.plant)


# -- bad calls: fmi3Error naming the call and the value, nothing changed -----------------------

def test_activations_off_the_grid_out_of_order_or_of_no_clock_are_errors_changing_nothing(
        controller):
    se, ref = controller(True, "se"), controller(True, "ref")
    assert se.activate(0.0) == ERROR                            # before initialization
    assert se.last() == ("fmi3ActivateModelPartition: not in Clock Activation Mode: the "
                         "instance is in Instantiated (partitions are activated after "
                         "fmi3ExitInitializationMode, until fmi3Terminate)")
    se.enter(stop=1.0)
    assert se.activate(0.0) == ERROR and "is in Initialization Mode" in se.last()
    assert se.call("fmi3ExitInitializationMode") == OK
    ref.start(stop=1.0)
    first = decisions(se, [0.0], se.activate)
    assert first == decisions(ref, [0.0], ref.activate)
    cases = [
        ((0.01,), "activationTime = 0.01 s is not a tick of decide (startTime + k T_y, "
                  "k = 0, 1, 2, ...: startTime = 0.0 s, T_y = 0.02 s)"),
        ((0.0301,), "activationTime = 0.0301 s is not a tick of decide"),
        ((-0.02,), "activationTime = -0.02 s is not a tick of decide"),
        ((math.nan,), "activationTime = nan s is not a tick of decide"),
        ((math.inf,), "activationTime = inf s is not a tick of decide"),
        ((0.0,), "activationTime = 0.0 s is a tick of decide, but the next one is 0.02 s "
                 "(each tick is activated once, in order)"),
        ((0.04,), "activationTime = 0.04 s is a tick of decide, but the next one is 0.02 s"),
        ((0.02, 999), "fmi3ActivateModelPartition: no clock with valueReference 999 (the "
                      "clock is decide, valueReference 77)"),
        ((0.02, se.vars["U"].valueReference),
         "valueReference 4 is U, of type Float64, not a Clock (the clock is decide"),
        ((0.02, se.vars["time"].valueReference), "is time, of type Float64, not a Clock"),
        ((0.02, se.vars["method"].valueReference),
         "is method, of type Enumeration (read and written as Int64), not a Clock"),
    ]
    for args, words in cases:
        before = se.outputs()
        assert se.activate(*args) == ERROR, args
        assert words in se.last(), (args, se.last())
        assert se.last().startswith("fmi3ActivateModelPartition: ")
        assert se.log[-1][0] == ERROR
        assert se.outputs() == before, args
    times = [0.02 * k for k in range(1, 20)]
    assert decisions(se, times, se.activate) == decisions(ref, times, ref.activate)
    assert se.activate(0.42) == ERROR and "the next one is 0.4 s" in se.last()
    # on to the last tick whose partition ends by the stop time, 0.98 s
    t = 0.4
    while t < 0.98 + 1e-12:
        assert se.activate(t) == OK
        t = round(t + 0.02, 10)
    assert se.activate(1.0) == ERROR
    assert se.last() == ("fmi3ActivateModelPartition: the partition from 1.0 s over T_y = "
                         "0.02 s goes past stopTime = 1.0 s")
    assert se.call("fmi3Terminate") == OK
    assert se.activate(1.0) == ERROR and "the instance is in Terminated" in se.last()


def test_the_other_interfaces_calls_and_clock_access_are_errors_naming_them(controller):
    se, cs = controller(True, "se"), controller(False, "cs")
    se.start()
    cs.start()
    assert se.step(0.0, 0.02) == ERROR
    assert se.last() == ("fmi3DoStep: this instance was made by "
                         "fmi3InstantiateScheduledExecution: it takes no communication steps "
                         "(activate its partition with fmi3ActivateModelPartition, or "
                         "instantiate with fmi3InstantiateCoSimulation)")
    assert cs.activate(0.0) == ERROR
    assert cs.last() == ("fmi3ActivateModelPartition: this instance was made by "
                         "fmi3InstantiateCoSimulation: it has no model partitions (step it with "
                         "fmi3DoStep, or instantiate with fmi3InstantiateScheduledExecution)")
    # a Scheduled Execution instance names its own mode and interface
    assert se.call("fmi3EnterInitializationMode", False, 0.0, 0.0, False, 0.0) == ERROR
    assert se.last() == ("fmi3EnterInitializationMode is not allowed in Clock Activation Mode "
                         "(allowed in: instantiated)")
    flags = (ctypes.c_bool * 1)()
    for fn in ("fmi3GetClock", "fmi3SetClock"):
        assert se.call(fn, se.vr("decide"), 1, flags) == ERROR, fn
        assert se.last() == (f"{fn}: valueReference 77 is the input clock decide: Scheduled "
                             f"Execution activates it with fmi3ActivateModelPartition ({fn} is "
                             f"for Event Mode, which the FMU has not: hasEventMode=\"false\")")
        assert se.call(fn, se.vr("U"), 1, flags) == ERROR
        assert "valueReference 4 is U, of type Float64, not Clock" in se.last()
        element = (ctypes.c_uint32 * 1)(se.vars["U"].valueReference + 1)     # U[2]'s in FMI 2
        assert se.call(fn, element, 1, flags) == ERROR
        assert "no variable with valueReference 5 (U[2] is an element of an array" in se.last()
    status, _, _ = se.interval("T_y")
    assert status == ERROR and "valueReference 20 is T_y, of type Float64, not a Clock" in \
        se.last()
    assert se.call("fmi3SetIntervalDecimal", se.vr("decide"), 1,
                   (ctypes.c_double * 1)(0.04)) == ERROR
    assert se.last() == ("fmi3SetIntervalDecimal: not supported: the interval of decide is the "
                         "parameter T_y (intervalVariability=\"fixed\"): set T_y before "
                         "fmi3ExitInitializationMode; the shift is 0")
    counters = (ctypes.c_uint64 * 1)()
    assert se.call("fmi3GetIntervalFraction", se.vr("decide"), 1, counters, counters,
                   (ctypes.c_int * 1)()) == ERROR
    assert "supportsFraction=\"false\"" in se.last()
    assert cs.interval() == (OK, 0.02, UNCHANGED)               # the same FMU, the same clock
    # none of it changed anything: both still decide alike
    times = [0.02 * k for k in range(6)]
    assert decisions(se, times, se.activate) == decisions(cs, times, lambda t: cs.step(t, 0.02))


def test_instantiation_and_initialization_refusals_name_scheduled_execution(controller,
                                                                           fmi3_fmus,
                                                                           tmp_path):
    se = controller(True, "se")
    se.set(T_step=0.005)
    se.enter()
    assert se.call("fmi3ExitInitializationMode") == ERROR
    assert se.last() == ("fmi3ExitInitializationMode: T_step = 0.005 s, but a Scheduled "
                         "Execution instance makes one step of T_y per activation of decide: "
                         "T_step must be 0")
    se.set(T_step=0.0)                                          # allowed again: nothing changed
    assert se.call("fmi3ExitInitializationMode") == OK
    assert se.activate(0.0) == OK
    from fmpy.fmi3 import (fmi3ClockUpdateCallback, fmi3LockPreemptionCallback,
                           fmi3UnlockPreemptionCallback)
    f = se.raw["fmi3InstantiateScheduledExecution"]
    resources = (str(se.dir / "resources") + "/").encode()
    callbacks = (fmi3ClockUpdateCallback(), fmi3LockPreemptionCallback(),
                 fmi3UnlockPreemptionCallback())
    for token, res, words in [(b"{wrong}", resources, "instantiationToken mismatch"),
                              (se.md.guid.encode(), None, "resourcePath is NULL"),
                              (se.md.guid.encode(), str(tmp_path).encode() + b"/",
                               "is not this FMU's resources folder")]:
        assert not f(b"x", token, res, False, True, None, se.callback, *callbacks)
        assert se.last().startswith("fmi3InstantiateScheduledExecution: "), se.last()
        assert words in se.last()
    # the plant has co-simulation only
    md = read_model_description(str(fmi3_fmus[PLANT]))
    folder = tmp_path / "plant"
    with zipfile.ZipFile(fmi3_fmus[PLANT]) as z:
        z.extractall(folder)
    log = []
    callback = fmi3LogMessageCallback(lambda env, status, category, message: log.append(
        message.decode()))
    fmu = FMU3ScheduledExecution(guid=md.guid, unzipDirectory=str(folder),
                                 modelIdentifier=md.coSimulation.modelIdentifier,
                                 instanceName="p")
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate(loggingOn=True, logMessage=callback)
    assert log == ["fmi3InstantiateScheduledExecution: PneumaticIsolationTable is a "
                   "co-simulation FMU only (no ScheduledExecution element)"]
    fmu.freeLibrary()


# -- the command line: cosim run SCENARIO --fmi 3 --scheduled ----------------------------------

def test_run_impulse_by_scheduled_execution_equals_the_co_simulation_run_byte_for_byte(
        built3, env, tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    for args in (["--fmi", "3", "--scheduled"], ["--fmi", "3"]):
        proc = run_cli(built3, ["run", "impulse", "--no-figures", *args], env, work)
        assert proc.returncode == 0, proc.stderr
    scheduled, stepped = work / "out" / "fmi3_scheduled" / "impulse", work / "out" / "fmi3" / \
        "impulse"
    csvs = sorted(p.name for p in stepped.glob("*.csv"))
    assert csvs == sorted(p.name for p in scheduled.glob("*.csv")) and len(csvs) == 3
    for name in csvs:
        assert (scheduled / name).read_bytes() == (stepped / name).read_bytes(), name
    p = json.loads((scheduled / "metrics.json").read_text())["provenance"]
    assert p["fmus"]["controller"]["interface"] == "ScheduledExecution"
    assert "interface" not in p["fmus"]["plant"]
    assert "interface" not in json.loads((stepped / "metrics.json").read_text())[
        "provenance"]["fmus"]["controller"]
    assert "FMI 3.0, native C build, by Scheduled Execution" in (
        work / "out" / "fmi3_scheduled" / "report.md").read_text()


@pytest.mark.parametrize("args", [[], ["--fmus", "native"], ["--fmi", "3", "--engine",
                                                             "inprocess"]])
def test_scheduled_without_fmi3_fmus_is_refused_in_one_line(env, tmp_path, args):
    proc = cosim(["run", "impulse", "--scheduled", *args], env, tmp_path)
    assert proc.returncode == 2
    assert_one_line_error(proc, "--scheduled runs the controller by FMI 3.0 Scheduled "
                                "Execution: give it with --fmi 3")
    assert not (tmp_path / "out").exists()



def test_a_saved_state_of_a_scheduled_execution_instance_restores_its_next_decisions(controller):
    se = controller(True, "se")
    se.start(stop=1.0)
    decisions(se, [0.0, 0.02, 0.04], se.activate)
    state = ctypes.c_void_p()
    assert se.call("fmi3GetFMUState", ctypes.byref(state)) == OK
    later = [0.06, 0.08, 0.1, 0.12]
    first = decisions(se, later, se.activate)
    assert se.activate(0.06) == ERROR                           # 0.14 is next
    assert se.call("fmi3SetFMUState", state) == OK
    assert decisions(se, later, se.activate) == first           # the next tick is 0.06 again
    assert se.call("fmi3FreeFMUState", ctypes.byref(state)) == OK
