"""The FMI 3.0 co-simulation FMUs of the native models (fmu_build/fmi3_build.py).

What is compared is the FMI 2.0 native build of the same model.c: the model
descriptions name the same variables with the same value references, units,
starts and bounds; fmpy's ``simulate_fmu`` and the paper's scenarios (the
co-simulation master's loop, cosim.host.fmi3 against cosim.host.fmus) give the
same numbers bit for bit. Bad input through fmpy and ctypes gets fmi3Error
with a message naming the call and the value, and the instance is unchanged.
The FMI 2 scalars ``U[1]`` ... ``U[N]`` (and ``q[1]`` ...) are one FMI 3 array
``U`` (tests/test_fmi3_arrays.py): compared here element by element.
"""

import ctypes
import math
import re
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi3 import FMU3Slave, fmi3IntermediateUpdateCallback, fmi3LogMessageCallback
from fmpy.validation import validate_fmu

from cosim.host.fmi3 import run_cosim3
from cosim.host.fmus import FmuPair, run_cosim
from cosim.paper.scenarios import SCENARIOS
from fmu_build.fmi3_build import FMI3_PLATFORMS, fmi3_source_files
from fmu_build.catalogue import CATALOGUE
from fmu_build.native_build import default_platforms
from helpers import CLOSED_LOOP, CONTROLLER, NATIVE_MODELS, NONLINEAR, PLANT, RATE

pytestmark = pytest.mark.native

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def size_of(v):
    """The number of values of an fmpy variable: its Dimension's start, 1 for a scalar."""
    return int(v.dimensions[0].start) if v.dimensions else 1


def fmi2_names(v):
    """The FMI 2 names of an FMI 3 variable's values: NAME, or NAME[1] ... NAME[N]."""
    return [f"{v.name}[{i}]" for i in range(1, size_of(v) + 1)] if v.dimensions else [v.name]


class Fmi3:
    """One FMI 3.0 instance through fmpy's FMU3Slave, its log captured, raw calls at hand."""

    def __init__(self, path, tmp, name="n", logging_on=True):
        self.dir = Path(tmp) / f"{Path(path).stem}-{name}"
        if not self.dir.exists():
            with zipfile.ZipFile(path) as z:
                z.extractall(self.dir)
        self.md = read_model_description(str(path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        #: An FMI 2 name's variable and position: ``U[2]`` is (the array U, 1).
        self.where = {name: (v, i if v.dimensions else None)
                      for v in self.md.modelVariables for i, name in enumerate(fmi2_names(v))}
        self.log = []
        self.callback = fmi3LogMessageCallback(
            lambda env, status, category, message: self.log.append(
                (status, category.decode(), message.decode())))
        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=str(self.dir),
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(loggingOn=logging_on, logMessage=self.callback)
        self.raw = self.fmu._functions

    def call(self, fn, *args):
        """A raw FMI 3 function of this instance; its status."""
        return self.raw[fn](self.fmu.component, *args)

    def start(self, params=None, stop=None, start=0.0):
        for name, value in (params or {}).items():
            self.set(name, value)
        assert self.call("fmi3EnterInitializationMode", False, 0.0, start, stop is not None,
                         0.0 if stop is None else stop) == OK, self.log[-1:]
        assert self.call("fmi3ExitInitializationMode") == OK, self.log[-1:]

    def set_status(self, name, value, kind=None):
        """Set one variable; an array's value is the list of its elements."""
        var = self.vars[name]
        kind = kind or {"Enumeration": "Int64"}.get(var.type, var.type)
        c_type = {"Float64": ctypes.c_double, "Int32": ctypes.c_int32, "Int64": ctypes.c_int64,
                  "Boolean": ctypes.c_bool}[kind]
        vr = (ctypes.c_uint32 * 1)(var.valueReference)
        values = list(value) if isinstance(value, (list, tuple)) else [value]
        return self.call(f"fmi3Set{kind}", vr, 1, (c_type * len(values))(*values), len(values))

    def set(self, name, value):
        assert self.set_status(name, value) == OK, self.log[-1:]

    def get(self, *names):
        """Float64 values by FMI 2 name (an array's element ``U[2]`` read with its array)."""
        arrays = list(dict.fromkeys(self.where[n][0].name for n in names))
        vr = (ctypes.c_uint32 * len(arrays))(*[self.vars[a].valueReference for a in arrays])
        n_values = sum(size_of(self.vars[a]) for a in arrays)
        out = (ctypes.c_double * n_values)()
        assert self.call("fmi3GetFloat64", vr, len(arrays), out, n_values) == OK, self.log[-1:]
        first = {a: sum(size_of(self.vars[b]) for b in arrays[:k]) for k, a in enumerate(arrays)}
        return [out[first[self.where[n][0].name] + (self.where[n][1] or 0)] for n in names]

    def step(self, t, h):
        flags = [ctypes.c_bool(True) for _ in range(3)]
        last = ctypes.c_double(-1.0)
        status = self.call("fmi3DoStep", t, h, True, *[ctypes.byref(f) for f in flags],
                           ctypes.byref(last))
        return status, [f.value for f in flags], last.value

    def messages(self):
        return " | ".join(m for _, _, m in self.log)

    def last(self):
        return self.log[-1][2] if self.log else ""

    def free(self):
        if self.fmu.component:
            self.raw["fmi3FreeInstance"](self.fmu.component)
            self.fmu.component = None
        self.fmu.freeLibrary()


@pytest.fixture
def plant3(fmi3_fmus, tmp_path):
    inst = Fmi3(fmi3_fmus[PLANT], tmp_path)
    yield inst
    inst.free()


# -- the FMUs and their descriptions ----------------------------------------------------------

@pytest.mark.parametrize("model", NATIVE_MODELS)
def test_every_fmi3_fmu_passes_fmpy_validation_with_its_binaries_and_build_description(
        fmi3_fmus, model):
    path = fmi3_fmus[model]
    assert path.parent.name == "fmi3_fmus" or path.parent.name == "fmi3"
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path), validate=True)
    assert md.fmiVersion == "3.0" and md.coSimulation is not None
    assert md.modelExchange is None
    # Scheduled Execution: the controller's (tests/test_fmi3_scheduled.py)
    assert (md.scheduledExecution is not None) == (model == CONTROLLER)
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        build = ElementTree.fromstring(z.read("sources/buildDescription.xml"))
        guid_file = z.read("resources/model_guid.txt").decode().strip()
    for platform in default_platforms():
        suffix = {"linux64": ".so", "win64": ".dll"}[platform]
        assert f"binaries/{FMI3_PLATFORMS[platform]}/{model}{suffix}" in names
    assert "win64" in default_platforms()          # mingw-w64: the full tier needs it
    units = [f.get("name") for f in build.iter("SourceFile")]
    assert units == list(fmi3_source_files(CATALOGUE[model]))
    assert all(f"sources/{u}" in names for u in units)
    assert "sources/fmi2Functions.c" not in names      # the FMI 2 entry points are not in it
    assert guid_file == md.guid                        # what the resource check compares


@pytest.mark.parametrize("model", NATIVE_MODELS)
def test_the_fmi3_description_has_the_fmi2_variables_units_and_capabilities(
        fmi3_fmus, native_fmus, model):
    md3 = read_model_description(str(fmi3_fmus[model]))
    md2 = read_model_description(str(native_fmus[model]))
    v3 = {v.name: v for v in md3.modelVariables}
    time = v3.pop("time")
    clocks = {name: v3.pop(name) for name in [n for n, v in v3.items() if v.type == "Clock"]}
    assert set(clocks) == ({"decide"} if model == CONTROLLER else set())
    assert time.causality == "independent" and time.type == "Float64" and time.unit == "s"
    assert time.valueReference == len(md2.modelVariables)     # after the table's
    # FMI 3's variables, arrays by their elements, are FMI 2's in the same order.
    assert [n for v in v3.values() for n in fmi2_names(v)] == [v.name for v in
                                                                md2.modelVariables]
    v2 = {v.name: v for v in md2.modelVariables}
    enumerations = 0
    for v in v3.values():
        elements = [v2[n] for n in fmi2_names(v)]
        first = elements[0]
        assert (v.valueReference, v.causality, v.variability, v.unit) == (
            first.valueReference, first.causality, first.variability, first.unit), v.name
        assert all((e.causality, e.variability, e.unit, e.min, e.max)
                   == (first.causality, first.variability, first.unit, first.min, first.max)
                   for e in elements), v.name
        if v.type == "Enumeration":
            enumerations += 1
            assert first.type == "Integer"
            items = {int(item.value): item.name for item in v.declaredType.items}
            assert int(first.start) in items
        else:
            assert v.type == TYPES[first.type], v.name
            assert (v.min, v.max) == (first.min, first.max), v.name
        starts = [e.start for e in elements]
        assert v.start == (None if starts[0] is None else " ".join(starts)), v.name
    if model in (CONTROLLER, CLOSED_LOOP):
        method = v3.get("method") or v3.get("controller.method")
        if method is not None:
            assert method.type == "Enumeration"
            assert [(i.name, i.value) for i in method.declaredType.items] == [
                ("conventional", "1"), ("gradient", "2"), ("exact", "3")]
    assert {u.name for u in md3.unitDefinitions} == {u.name for u in md2.unitDefinitions}
    # FMI 2's ModelStructure with each element named by its FMI 3 array
    array = {n: v.name for v in v3.values() for n in fmi2_names(v)}
    assert {o.variable.name for o in md3.outputs} == {array[o.variable.name] for o in md2.outputs}
    # no direct feedthrough (a clocked output depends on its clock alone)
    assert all({d.name for d in o.dependencies} <= set(clocks) for o in md3.outputs)
    clocked = {v.name for v in md3.modelVariables if v.clocks}  # FMI 3: no initial unknowns
    assert ({u.variable.name: {d.name for d in u.dependencies} for u in md3.initialUnknowns}
            == {array[u.variable.name]: {array[d.name] for d in u.dependencies}
                for u in md2.initialUnknowns if array[u.variable.name] not in clocked})
    cs3, cs2 = md3.coSimulation, md2.coSimulation
    assert (cs3.canHandleVariableCommunicationStepSize
            == cs2.canHandleVariableCommunicationStepSize)
    assert cs3.canGetAndSetFMUstate == cs2.canGetAndSetFMUstate
    assert not cs3.hasEventMode and not cs3.needsExecutionTool
    assert md3.guid != md2.guid                                # another description, another token
    assert (md3.defaultExperiment.stepSize, md3.defaultExperiment.stopTime) == (
        md2.defaultExperiment.stepSize, md2.defaultExperiment.stopTime)


def test_the_controller_method_is_an_enumeration_set_as_int64(fmi3_fmus, tmp_path):
    inst = Fmi3(fmi3_fmus[CONTROLLER], tmp_path)
    try:
        assert inst.set_status("method", 1, "Int32") == ERROR
        assert "method, of type Enumeration (read and written as Int64), not Int32" in inst.last()
        assert inst.set_status("method", 4) == ERROR
        assert "method = 4 must be 1 (" in inst.last()           # the Python build's words
        assert inst.set_status("method", 2 ** 40) == ERROR and "1099511627776" in inst.last()
        inst.set("method", 3)
        inst.start(stop=1.0)
        vr = (ctypes.c_uint32 * 1)(inst.vars["method"].valueReference)
        out = (ctypes.c_int64 * 1)()
        assert inst.call("fmi3GetInt64", vr, 1, out, 1) == OK and out[0] == 3
    finally:
        inst.free()


# -- fmpy simulate_fmu and the paper's scenarios: FMI 3 equals FMI 2 ----------------------------

@pytest.mark.parametrize("model", NATIVE_MODELS)
def test_fmpy_simulate_runs_each_fmi3_fmu_and_gives_the_fmi2_numbers_bit_for_bit(
        fmi3_fmus, native_fmus, model):
    a = fmpy.simulate_fmu(str(fmi3_fmus[model]), fmi_type="CoSimulation")
    b = fmpy.simulate_fmu(str(native_fmus[model]), fmi_type="CoSimulation")
    assert len(a) == len(b) > 100
    # fmpy records an FMI 3 array as one field of shape (N,): U[:, j - 1] is FMI 2's U[j].
    element = re.compile(r"(.+)\[([0-9]+)\]")
    fields = []
    for name in b.dtype.names:
        m = element.fullmatch(name)
        if m and m.group(1) in a.dtype.names:
            field, got = m.group(1), a[m.group(1)][:, int(m.group(2)) - 1]
            assert a.dtype[field].shape == (sum(1 for n in b.dtype.names
                                                if n.startswith(field + "[")),)
        else:
            field, got = name, a[name]
        fields.append(field)
        assert np.array_equal(got, b[name]), name
    assert list(a.dtype.names) == list(dict.fromkeys(fields))
    stop = float(read_model_description(str(native_fmus[model])).defaultExperiment.stopTime)
    assert a["time"][-1] == stop


@pytest.fixture(scope="module")
def fmi2_pair(native_fmus):
    pair = FmuPair(native_fmus[PLANT], native_fmus[CONTROLLER])
    yield pair
    pair.close()


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_paper_scenario_through_fmi3_equals_the_fmi2_native_run_bit_for_bit(
        fmi3_fmus, fmi2_pair, name):
    decisions = 0
    for case in SCENARIOS[name].cases:
        plant = {**case.plant, "seed": 1}
        if case.controller is None:
            ref = run_cosim(case.schedule, fmi2_pair.plant, None, plant, open_loop_u=case.open_loop)
            got = run_cosim3(case.schedule, fmi3_fmus[PLANT], None, plant,
                             open_loop_u=case.open_loop)
        else:
            ref = run_cosim(case.schedule, fmi2_pair.plant, fmi2_pair.controller, plant,
                            case.controller)
            got = run_cosim3(case.schedule, fmi3_fmus[PLANT], fmi3_fmus[CONTROLLER], plant,
                             case.controller)
            decisions += int(np.count_nonzero(ref["U[1]"]))
        assert list(got) == list(ref), case.key
        for channel in ref:
            assert np.array_equal(got[channel], ref[channel], equal_nan=True), (case.key, channel)
        assert np.abs(ref["z"]).max() > 0
    if any(c.controller is not None for c in SCENARIOS[name].cases):
        assert decisions > 0                    # the controller acted: a loop, not silence


def test_the_impulse_scenario_with_the_nonlinear_plant_through_fmi3_equals_fmi2(fmi3_fmus,
                                                                                native_fmus):
    pair = FmuPair(native_fmus[NONLINEAR], native_fmus[CONTROLLER])
    try:
        for case in SCENARIOS["impulse"].cases:
            plant = {**case.plant, "seed": 2}
            ref = run_cosim(case.schedule, pair.plant, pair.controller, plant, case.controller)
            got = run_cosim3(case.schedule, fmi3_fmus[NONLINEAR], fmi3_fmus[CONTROLLER], plant,
                             case.controller)
            for channel in ref:
                assert np.array_equal(got[channel], ref[channel], equal_nan=True), channel
            assert np.abs(ref["U[1]"]).max() > 0
    finally:
        pair.close()


def test_enumeration_names_must_name_the_checked_values():
    from fmu_support.variables import one_of
    check = one_of({1: "first", 2: "second"}, {1: "a", 2: "b"})
    assert check.names == ("a", "b") and check.values == (1, 2)
    assert one_of({1: "first"}).names == ()
    with pytest.raises(ValueError, match="the names are of \\[1, 3\\], the readings of \\[1, 2\\]"):
        one_of({1: "first", 2: "second"}, {1: "a", 3: "c"})


# -- bad input: fmi3Error with a message naming the call and the value --------------------------

def test_calls_in_a_wrong_state_are_errors_naming_the_call_and_the_state(plant3):
    status, _, _ = plant3.step(0.0, 0.005)
    assert status == ERROR and "fmi3DoStep is not allowed in instantiated" in plant3.last()
    assert plant3.call("fmi3ExitInitializationMode") == ERROR
    assert "fmi3ExitInitializationMode is not allowed in instantiated" in plant3.last()
    vr = (ctypes.c_uint32 * 1)(0)
    out = (ctypes.c_double * 1)()
    assert plant3.call("fmi3GetFloat64", vr, 1, out, 1) == ERROR
    assert "fmi3GetFloat64 is not allowed in instantiated" in plant3.last()
    assert plant3.call("fmi3Terminate") == ERROR
    plant3.start(stop=1.0)
    assert plant3.call("fmi3EnterInitializationMode", False, 0.0, 0.0, False, 0.0) == ERROR
    assert "fmi3EnterInitializationMode is not allowed in step mode" in plant3.last()
    assert plant3.call("fmi3Terminate") == OK
    assert plant3.step(0.0, 0.005)[0] == ERROR and "not allowed in terminated" in plant3.last()
    assert plant3.set_status("u", 0.0) == ERROR
    assert plant3.call("fmi3Reset") == OK                 # back to instantiated
    plant3.start(stop=1.0)
    assert plant3.step(0.0, 0.005)[0] == OK
    assert all(s != FATAL for s, _, _ in plant3.log)
    assert all(c == "logStatusError" for s, c, _ in plant3.log if s == ERROR)


def test_unknown_references_wrong_types_and_bad_values_are_errors_naming_them(plant3, native_fmus,
                                                                               tmp_path):
    vr = (ctypes.c_uint32 * 1)(10 ** 6)
    one = (ctypes.c_double * 1)(0.0)
    assert plant3.call("fmi3SetFloat64", vr, 1, one, 1) == ERROR
    assert "fmi3SetFloat64: no variable with valueReference 1000000" in plant3.last()
    z = plant3.vars["z"].valueReference
    assert plant3.set_status("seed", 1.0, "Float64") == ERROR
    assert "valueReference" in plant3.last() and "seed, of type Int32, not Float64" in plant3.last()
    assert plant3.set_status("z", 1.0) == ERROR and "z is an output and cannot be set" in plant3.last()
    assert plant3.set_status("time", 1.0) == ERROR
    assert "time (valueReference" in plant3.last() and "cannot be set" in plant3.last()
    for kind, c_type in (("Float32", ctypes.c_float), ("Int8", ctypes.c_int8),
                         ("UInt64", ctypes.c_uint64)):
        vrs = (ctypes.c_uint32 * 1)(z)
        assert plant3.call(f"fmi3Set{kind}", vrs, 1, (c_type * 1)(), 1) == ERROR
        assert f"fmi3Set{kind}: valueReference {z} is z, of type Float64, not {kind}" in plant3.last()
    # The same refusals of values as the FMI 2 build, in the same words.
    cases = [("L", -0.01), ("u", math.nan), ("u", 2.0), ("m", 1e-4), ("seed", -3)]
    from test_native_fmi import Native
    fmi2 = Native(native_fmus[PLANT], tmp_path, name="fmi2")
    try:
        for name, value in cases:
            assert plant3.set_status(name, value) == ERROR, name
            assert fmi2.set_status(name, value) == ERROR, name
            words3 = plant3.last().split(": ", 1)[1]
            words2 = fmi2.log[-1][2].split(": ", 1)[1]
            assert words3 == words2 and f"{name} = " in words3, (words3, words2)
    finally:
        fmi2.free()
    plant3.start(stop=1.0)
    assert plant3.set_status("L", 0.01) == ERROR
    assert "L is a fixed parameter; set it before fmi3ExitInitializationMode" in plant3.last()
    assert "fmi2" not in plant3.messages()              # every text names FMI 3 functions


def test_null_arrays_and_wrong_nvalues_are_errors_never_read(plant3):
    plant3.start(stop=1.0)
    names = ("z", "dz")
    vr = (ctypes.c_uint32 * 2)(*[plant3.vars[n].valueReference for n in names])
    out = (ctypes.c_double * 2)(7.0, 7.0)
    for n_values in (1, 3, 0):
        assert plant3.call("fmi3GetFloat64", vr, 2, out, n_values) == ERROR
        assert f"fmi3GetFloat64: nValues = {n_values}, but the 2 value references" in plant3.last()
    assert list(out) == [7.0, 7.0]                      # nothing written
    assert plant3.call("fmi3GetFloat64", None, 2, out, 2) == ERROR
    assert "valueReferences must not be NULL" in plant3.last()
    assert plant3.call("fmi3GetFloat64", vr, 2, None, 2) == ERROR
    assert "values must not be NULL" in plant3.last()
    u = (ctypes.c_uint32 * 1)(plant3.vars["u"].valueReference)
    assert plant3.call("fmi3SetFloat64", u, 1, None, 1) == ERROR
    assert plant3.call("fmi3SetFloat64", u, 1, (ctypes.c_double * 2)(0.1, 0.2), 2) == ERROR
    assert plant3.get("u") == [0.0]                     # unchanged
    assert plant3.call("fmi3GetFloat64", None, 0, None, 0) == OK      # nothing asked
    flags = [ctypes.c_bool() for _ in range(3)]
    last = ctypes.c_double()
    assert plant3.call("fmi3DoStep", 0.0, 0.005, True, None, ctypes.byref(flags[1]),
                       ctypes.byref(flags[2]), ctypes.byref(last)) == ERROR
    assert "eventHandlingNeeded must not be NULL" in plant3.last()
    assert plant3.call("fmi3GetFMUState", None) == ERROR
    assert plant3.call("fmi3SetDebugLogging", True, 1, None) == ERROR
    assert plant3.step(0.0, 0.005)[0] == OK             # still usable


def test_refused_steps_are_errors_and_leave_the_instance_unchanged(fmi3_fmus, tmp_path):
    # The rate transition's step must divide T_y: a step off its grid is refused.
    inst = Fmi3(fmi3_fmus[RATE], tmp_path)
    ref = Fmi3(fmi3_fmus[RATE], tmp_path, name="ref")
    try:
        for i in (inst, ref):
            i.start({"U": [0.1, 0.2, 0.3, 0.4]}, stop=1.0)
            assert i.step(0.0, 0.005) == (OK, [False, False, False], 0.005)
        before = inst.get("u")
        status, flags, last = inst.step(0.005, 0.0031)
        assert (status, flags, last) == (ERROR, [False, False, False], 0.005)
        assert "fmi3DoStep: the step from 0.005 s by 0.0031 s is refused: " in inst.last()
        assert "communicationStepSize = 0.0031 s must" in inst.last()     # the model's words
        assert inst.step(0.0, 0.005)[0] == ERROR and "expected 0.005" in inst.last()
        assert inst.step(0.005, 0.0)[0] == ERROR and "must be > 0" in inst.last()
        assert inst.step(0.005, -1.0)[0] == ERROR
        assert inst.step(0.005, 2.0)[0] == ERROR and "goes past stopTime = 1" in inst.last()
        assert inst.get("u") == before
        for k in range(1, 8):                   # then exactly as the instance never refused
            assert inst.step(k * 0.005, 0.005)[0] == OK and ref.step(k * 0.005, 0.005)[0] == OK
            assert inst.get("u") == ref.get("u")
        assert not any(c == "logStatusDiscard" for _, c, _ in inst.log)
    finally:
        inst.free()
        ref.free()


def test_instantiation_refuses_wrong_token_event_mode_resources_and_other_interfaces(
        fmi3_fmus, tmp_path):
    inst = Fmi3(fmi3_fmus[PLANT], tmp_path)
    try:
        f = inst.raw["fmi3InstantiateCoSimulation"]
        token = inst.md.guid.encode()
        resources = (str(inst.dir / "resources") + "/").encode()
        none = (ctypes.c_uint32 * 0)()

        no_update = fmi3IntermediateUpdateCallback()

        def make(name=b"x", tok=token, res=resources, event=False, n_required=0, log=inst.callback):
            c = f(name, tok, res, False, True, event, False, none, n_required, None, log,
                  no_update)
            if c:
                inst.raw["fmi3FreeInstance"](c)
            return c

        cases = [({"tok": b"{not-the-token}"}, "instantiationToken mismatch: the host passed "
                                               "{not-the-token}"),
                 ({"tok": None}, "instantiationToken mismatch"),
                 ({"name": None}, "instanceName must not be NULL"),
                 ({"event": True}, "eventModeUsed = true"),
                 ({"n_required": 1}, "nRequiredIntermediateVariables = 1"),
                 ({"res": None}, "resourcePath is NULL"),
                 ({"res": str(tmp_path).encode() + b"/"}, "is not this FMU's resources folder")]
        for kwargs, words in cases:
            before = len(inst.log)
            assert not make(**kwargs), kwargs
            assert len(inst.log) == before + 1 and words in inst.log[-1][2], inst.log[-1:]
            assert inst.log[-1][:2] == (ERROR, "logStatusError")
        assert "fmi2" not in inst.messages() and "GUID" not in inst.messages()
        no_log = fmi3LogMessageCallback()
        assert not make(log=no_log, tok=b"{wrong}")     # no logger: refused, nothing called
        c = make(log=no_log)                            # no logger: allowed (FMI 3.0)
        assert c
        # a path with a space and a percent sign
        odd = tmp_path / "a b%41" / "resources"
        odd.mkdir(parents=True)
        (odd / "model_guid.txt").write_text(inst.md.guid + "\n")
        assert make(res=str(odd).encode() + b"/")
        me = inst.raw["fmi3InstantiateModelExchange"]
        assert not me(b"x", token, resources, False, True, None, inst.callback)
        assert "co-simulation FMU only" in inst.last()
        se = inst.raw["fmi3InstantiateScheduledExecution"]
        from fmpy.fmi3 import (fmi3ClockUpdateCallback, fmi3LockPreemptionCallback,
                               fmi3UnlockPreemptionCallback)
        assert not se(b"x", token, resources, False, True, None, inst.callback,
                      fmi3ClockUpdateCallback(), fmi3LockPreemptionCallback(),
                      fmi3UnlockPreemptionCallback())
        assert "co-simulation FMU only" in inst.last()
    finally:
        inst.free()


def test_functions_the_fmus_do_not_support_are_errors_saying_so(plant3):
    plant3.start(stop=1.0)
    b = ctypes.c_bool()
    d = ctypes.c_double()
    vr = (ctypes.c_uint32 * 1)(plant3.vars["z"].valueReference)
    calls = [("fmi3EnterEventMode", ()), ("fmi3EnterStepMode", ()),
             ("fmi3EvaluateDiscreteStates", ()),
             ("fmi3UpdateDiscreteStates", tuple(ctypes.byref(b) for _ in range(5))
              + (ctypes.byref(d),)),
             ("fmi3EnterConfigurationMode", ()), ("fmi3ExitConfigurationMode", ()),
             ("fmi3ActivateModelPartition", (0, 0.0)),
             ("fmi3SetTime", (0.0,)), ("fmi3EnterContinuousTimeMode", ()),
             ("fmi3GetNumberOfContinuousStates", (ctypes.byref(ctypes.c_size_t()),)),
             ("fmi3GetIntervalDecimal", (vr, 1, (ctypes.c_double * 1)(), (ctypes.c_int * 1)())),
             ("fmi3GetDirectionalDerivative", (vr, 1, vr, 1, (ctypes.c_double * 1)(), 1,
                                               (ctypes.c_double * 1)(), 1))]
    for name, args in calls:
        assert plant3.call(name, *args) == ERROR, name
        assert plant3.last().startswith(f"{name}: not supported: "), plant3.last()
    assert plant3.call("fmi3GetClock", vr, 1, (ctypes.c_bool * 1)()) == ERROR
    assert "is z, of type Float64, not Clock" in plant3.last()
    assert plant3.step(0.0, 0.005)[0] == OK             # the instance is unchanged by them


def test_saved_states_round_trip_and_a_freed_one_is_refused_by_fmi3_names(plant3):
    plant3.start({"sensor_noise": True, "seed": 5}, stop=2.0)
    for k in range(10):
        assert plant3.step(k * 0.005, 0.005)[0] == OK
    state = ctypes.c_void_p()
    assert plant3.call("fmi3GetFMUState", ctypes.byref(state)) == OK
    size = ctypes.c_size_t()
    assert plant3.call("fmi3SerializedFMUStateSize", state, ctypes.byref(size)) == OK
    data = (ctypes.c_uint8 * size.value)()
    assert plant3.call("fmi3SerializeFMUState", state, data, size.value) == OK
    ahead = []
    for k in range(10, 20):
        plant3.step(k * 0.005, 0.005)
        ahead.append(plant3.get("z", "z_meas"))
    copy = ctypes.c_void_p()
    assert plant3.call("fmi3DeserializeFMUState", data, size.value, ctypes.byref(copy)) == OK
    assert plant3.call("fmi3SetFMUState", copy) == OK
    again = []
    for k in range(10, 20):
        plant3.step(k * 0.005, 0.005)
        again.append(plant3.get("z", "z_meas"))
    assert again == ahead                                # noise included: bit for bit
    assert plant3.call("fmi3DeserializeFMUState", data, size.value - 1,
                       ctypes.byref(ctypes.c_void_p())) == ERROR
    assert "size = " in plant3.last()
    data[len(data) - 1] ^= 0xFF
    assert plant3.call("fmi3DeserializeFMUState", data, size.value,
                       ctypes.byref(ctypes.c_void_p())) == ERROR
    assert "corrupt" in plant3.last()
    for s in (state, copy):
        assert plant3.call("fmi3FreeFMUState", ctypes.byref(s)) == OK and not s.value
    freed = ctypes.c_void_p(copy.value)
    stale = ctypes.c_void_p(id(data))                    # memory that is no state
    assert plant3.call("fmi3SetFMUState", stale) == ERROR
    assert "fmi3SetFMUState: the FMU state" in plant3.last()
    assert "fmi3GetFMUState or fmi3DeserializeFMUState" in plant3.last()
    del freed
    assert "fmi2" not in plant3.messages()


def test_messages_with_logging_off_deliver_errors_and_no_notes(fmi3_fmus, tmp_path):
    inst = Fmi3(fmi3_fmus[PLANT], tmp_path, logging_on=False)
    try:
        inst.start(stop=1.0)
        assert inst.step(0.0, 0.005)[0] == OK
        assert inst.step(0.005, 0.005 * 1e-12)[0] == OK      # an empty step: a note only
        assert inst.log == []
        assert inst.step(0.0, 0.005)[0] == ERROR
        assert len(inst.log) == 1 and inst.log[0][:2] == (ERROR, "logStatusError")
        cats = (ctypes.c_char_p * 1)(b"logEvents")
        assert inst.call("fmi3SetDebugLogging", True, 1, cats) == OK
        assert inst.step(0.005, 0.005 * 1e-12)[0] == OK
        assert inst.log[-1][1] == "logEvents" and "%" not in inst.log[-1][2].replace("%%", "")
        bad = (ctypes.c_char_p * 1)(b"logNothing")
        assert inst.call("fmi3SetDebugLogging", True, 1, bad) == ERROR
        assert "unknown log category 'logNothing'" in inst.last()
    finally:
        inst.free()


def test_many_instances_of_every_model_in_one_process_are_independent(fmi3_fmus, tmp_path):
    insts = [Fmi3(fmi3_fmus[m], tmp_path, name=f"i{k}") for m in (PLANT, NONLINEAR)
             for k in range(3)]
    try:
        for k, inst in enumerate(insts):
            inst.start({"u": 1e-5 * (k % 3)}, stop=1.0)
        for step in range(20):
            for inst in insts:
                assert inst.step(step * 0.005, 0.005)[0] == OK
        z = [inst.get("z")[0] for inst in insts]
        assert z[0] == z[3] == 0.0 or (z[0] == 0.0 and z[3] == 0.0)
        assert z[1] != z[2] and z[4] != z[5] and z[1] != 0.0
    finally:
        for inst in insts:
            inst.free()


def test_the_build_script_builds_only_fmi3_when_asked_and_refuses_another_version(tmp_path):
    import subprocess
    import sys
    from helpers import REPO
    script = str(REPO / "scripts" / "build_fmus.py")
    proc = subprocess.run([sys.executable, script, "--out", str(tmp_path), "--fmi", "3", RATE],
                          capture_output=True, text=True, cwd=str(REPO), timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "fmi3" / f"{RATE}.fmu").is_file()
    assert not (tmp_path / f"{RATE}.fmu").exists() and not (tmp_path / "native").exists()
    assert "RateTransition (native, FMI 3.0)" not in proc.stdout      # paths, not labels
    assert f"fmi3/{RATE}.fmu (passes fmpy validation" in proc.stdout
    bad = subprocess.run([sys.executable, script, "--out", str(tmp_path), "--fmi", "4", RATE],
                         capture_output=True, text=True, cwd=str(REPO), timeout=120)
    assert bad.returncode == 2 and "--fmi 4: give 2, 3 or 2,3" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_a_step_with_a_bad_measurement_is_a_warning_and_outputs_are_valid_in_initialization(
        fmi3_fmus, native_fmus, tmp_path):
    from test_native_fmi import Native
    inst = Fmi3(fmi3_fmus[CONTROLLER], tmp_path)
    ref = Native(native_fmus[CONTROLLER], tmp_path, name="fmi2")
    try:
        # Initialization Mode: the outputs (InitialUnknowns) from the values set so far.
        assert inst.call("fmi3EnterInitializationMode", False, 0.0, 0.0, True, 1.0) == OK
        ref.fmu.setupExperiment(startTime=0.0, stopTime=1.0)
        ref.fmu.enterInitializationMode()
        for x in (inst, ref):
            x.set("z_meas", 1e-4)
        assert inst.get("V", "z_rest") == ref.get("V", "z_rest")
        inst.set("R", 2.0)
        ref.set("R", 2.0)
        assert inst.get("V", "z_rest") == ref.get("V", "z_rest")
        assert inst.call("fmi3ExitInitializationMode") == OK
        ref.fmu.exitInitializationMode()
        inst.set("z_meas", math.nan)
        status, flags, last = inst.step(0.0, 0.02)
        assert (status, flags, last) == (WARNING, [False, False, False], 0.02)
        assert inst.log[-1][:2] == (WARNING, "logStatusWarning")
        ref.set("z_meas", math.nan)
        assert ref.status("fmi2DoStep", 0.0, 0.02, 1) == WARNING
        assert inst.log[-1][2] == ref.log[-1][2]            # the same words
        assert inst.get("U[1]", "V") == ref.get("U[1]", "V")
    finally:
        inst.free()
        ref.free()
