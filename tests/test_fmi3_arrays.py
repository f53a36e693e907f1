"""The FMI 3.0 arrays: the families ``U[1..N]`` and ``q[1..20]`` of the tables as arrays.

What is compared: the table itself (the elements' starts, units, bounds), the FMI 2.0
native FMU (each element set and read as its own scalar) and the independent count of
the values a call names. fmi3Get/SetFloat64 on an array's value reference read and
write every element; a wrong nValues, an element's value reference and a bad element are
fmi3Error naming the call, the variable and what was expected, the instance unchanged.
"""

import ctypes
import math
import zipfile
from xml.etree import ElementTree

import pytest

from closed_loop_fmu.variables import VARIABLES as LOOP_VARIABLES
from controller_fmu.variables import N_BUILT, N_Q
from controller_fmu.variables import VARIABLES as CONTROLLER_VARIABLES
from cosim.host.fmi3 import Fmu3Instance
from fmu_build.fmi3_description import array_families, dimensions, model_description3_element
from fmu_support.variables import check_nonnegative, in_range, real_output, real_parameter
from helpers import CLOSED_LOOP, CONTROLLER, NONLINEAR, PLANT, RATE
from plant_fmu.variables import LINEAR_VARIABLES, NONLINEAR_VARIABLES
from rate_transition_fmu.slave import VARIABLES as RATE_VARIABLES
from test_fmi3 import ERROR, OK, Fmi3

pytestmark = pytest.mark.native


def _families(variables):
    arrays, scalars = array_families(variables)
    return {name: (f.value_reference, f.size) for name, f in arrays.items()}, scalars


def _vr(variables, name):
    return next(vr for vr, v in enumerate(variables) if v.name == name)


# -- which families are arrays (the tables, no FMU) -------------------------------------------

def test_the_families_of_every_table_that_are_arrays_and_those_that_stay_scalars():
    arrays, scalars = _families(CONTROLLER_VARIABLES)
    assert arrays == {"U": (_vr(CONTROLLER_VARIABLES, "U[1]"), N_BUILT),
                      "q": (_vr(CONTROLLER_VARIABLES, "q[1]"), N_Q)}
    # R_e and R_v: one unit per measured state, which one FMI 3.0 array cannot declare
    assert set(scalars) == {"R_e", "R_v"}
    assert "different units (m2, m2/s2, Pa2, Pa2)" in scalars["R_e"]
    arrays, scalars = _families(LOOP_VARIABLES)
    assert arrays == {"U": (_vr(LOOP_VARIABLES, "U[1]"), N_BUILT),
                      "q": (_vr(LOOP_VARIABLES, "q[1]"), N_Q)} and set(scalars) == {"R_e", "R_v"}
    assert _families(RATE_VARIABLES) == ({"U": (0, sum(v.name.startswith("U[")
                                                       for v in RATE_VARIABLES))}, {})
    assert _families(LINEAR_VARIABLES) == _families(NONLINEAR_VARIABLES) == ({}, {})
    dims = dimensions(CONTROLLER_VARIABLES)
    u = _vr(CONTROLLER_VARIABLES, "U[1]")
    assert dims[u:u + N_BUILT] == [N_BUILT] + [-1] * (N_BUILT - 1)
    assert dims.count(0) == len(CONTROLLER_VARIABLES) - N_BUILT - N_Q


def test_a_family_declared_unlike_or_out_of_order_stays_scalars_and_an_array_needs_a_text():
    a = real_parameter("a[1]", 1.0, "1", "first", check=check_nonnegative)
    table = (a, real_parameter("a[2]", 2.0, "1", "second", check=in_range(0.0, 5.0)),
             real_parameter("b[2]", 1.0, "1", "x"), real_parameter("b[1]", 1.0, "1", "y"),
             real_parameter("c[1]", 1.0, "1", "x"), real_output("z", "1", "gap"),
             real_parameter("c[2]", 1.0, "1", "y"),
             real_parameter("d[1]", 1.0, "1", "x"), real_parameter("d[2]", 3.0, "1", "y"))
    arrays, scalars = _families(table)
    assert arrays == {"d": (7, 2)}
    assert scalars == {"a": "its elements are declared differently",
                       "b": "its elements are not 1..N at consecutive value references",
                       "c": "its elements are not 1..N at consecutive value references"}
    kwargs = dict(model_name="M", description="m", variables=table, version="1",
                  generation_tool="t", default_experiment={"stopTime": 1.0}, log_categories={})
    with pytest.raises(ValueError, match="array d: no description"):
        model_description3_element(**kwargs)
    root = model_description3_element(**kwargs, array_descriptions={"d": "both"})
    (d,) = [e for e in root.iter("Float64") if e.get("name") == "d"]
    assert (d.get("valueReference"), d.get("start"), d.get("description")) == ("7", "1.0 3.0",
                                                                               "both")
    assert [x.attrib for x in d] == [{"start": "2"}]
    assert not [e for e in root.iter("Float64") if e.get("name") in ("d[1]", "d[2]")]
    assert "a[2]" in {e.get("name") for e in root.iter("Float64")}


# -- the descriptions and the generated fmi3_config.h ----------------------------------------

@pytest.mark.parametrize("model", [CONTROLLER, CLOSED_LOOP, RATE])
def test_the_fmu_declares_each_array_once_with_its_dimension_starts_and_structure(fmi3_fmus,
                                                                                  model):
    table = {CONTROLLER: CONTROLLER_VARIABLES, CLOSED_LOOP: LOOP_VARIABLES,
             RATE: RATE_VARIABLES}[model]
    with zipfile.ZipFile(fmi3_fmus[model]) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
        config = z.read("sources/fmi3_config.h").decode()
    declared = {e.get("name"): e for e in root.find("ModelVariables")}
    arrays = array_families(table)[0]
    assert arrays
    for name, family in arrays.items():
        e = declared[name]
        assert e.get("valueReference") == str(family.value_reference)
        assert [d.attrib for d in e.findall("Dimension")] == [{"start": str(family.size)}]
        first = family.elements[0]
        assert (e.get("causality"), e.get("variability"), e.get("unit")) == (
            first.causality, first.variability, first.unit)
        if first.settable:
            assert [float(x) for x in e.get("start").split()] == [v.start for v in
                                                                   family.elements]
        else:
            assert e.get("start") is None
        assert not any(f"{name}[{i}]" in declared for i in range(1, family.size + 1))
    # The table's variables, an array for each family, time, and the clocks (the controller's).
    vrs = [int(e.get("valueReference")) for e in declared.values()]
    clocks = sum(e.tag == "Clock" for e in declared.values())
    assert len(vrs) == len(set(vrs)) == (len(table) + 1 + clocks
                                         - sum(f.size - 1 for f in arrays.values()))
    structure = root.find("ModelStructure")
    outputs = [int(o.get("valueReference")) for o in structure.findall("Output")]
    assert len(outputs) == len(set(outputs))
    assert sorted(outputs) == sorted(int(e.get("valueReference")) for e in declared.values()
                                     if e.get("causality") == "output")
    for unknown in structure.findall("InitialUnknown"):
        deps = [int(x) for x in unknown.get("dependencies").split()]
        assert len(deps) == len(set(deps)) and set(deps) <= set(vrs)
    if model == CLOSED_LOOP:        # the commands depend on all the weights: on q, once
        u = next(x for x in structure.findall("InitialUnknown")
                 if x.get("valueReference") == str(arrays["U"].value_reference))
        assert str(arrays["q"].value_reference) in u.get("dependencies").split()
    line = next(x for x in config.splitlines() if x.startswith("#define FMU3_DIMENSION "))
    assert [int(x) for x in line.split(" ", 2)[2].split(", ")] == dimensions(table)


# -- get and set through the FMU ---------------------------------------------------------------

@pytest.fixture
def controller3(fmi3_fmus, tmp_path):
    inst = Fmi3(fmi3_fmus[CONTROLLER], tmp_path)
    yield inst
    inst.free()


def _floats(inst, names_or_vrs, n_values, fill=7.0):
    vrs = [inst.vars[x].valueReference if isinstance(x, str) else x for x in names_or_vrs]
    vr = (ctypes.c_uint32 * len(vrs))(*vrs)
    out = (ctypes.c_double * max(n_values, 1))(*([fill] * max(n_values, 1)))
    return inst.call("fmi3GetFloat64", vr, len(vrs), out, n_values), list(out)


def test_an_array_set_whole_is_read_back_whole_and_acts_like_the_fmi2_elements(
        fmi3_fmus, native_fmus, tmp_path, controller3):
    from test_native_fmi import Native
    defaults = [v.start for v in CONTROLLER_VARIABLES if v.name.startswith("q[")]
    q = [x * (1.0 + 0.5 * (k % 3)) for k, x in enumerate(defaults)]    # not the defaults
    ref = Native(native_fmus[CONTROLLER], tmp_path, name="fmi2")
    try:
        controller3.set("q", q)
        controller3.start(stop=1.0)
        ref.start({f"q[{j}]": x for j, x in enumerate(q, 1)}, stop=1.0)
        status, got = _floats(controller3, ["q"], N_Q)
        assert status == OK and got == q
        u_names = [f"U[{j}]" for j in range(1, N_BUILT + 1)]
        moved = False
        for k, z in enumerate((2e-3, -1e-3, 3e-3, 0.0, -2e-3)):
            for name, x in (("z_meas", z), ("dz_meas", 10 * z)):
                controller3.set(name, x)
                ref.set(name, x)
            assert controller3.step(k * 0.02, 0.02)[0] == OK
            assert ref.status("fmi2DoStep", k * 0.02, 0.02, 1) == OK
            status, u = _floats(controller3, ["U", "V"], N_BUILT + 1)
            assert status == OK and u == ref.get(*u_names, "V")
            assert u[:N_BUILT] == controller3.get(*u_names)
            moved = moved or any(u[:N_BUILT])
        assert moved                                        # the commands did something
    finally:
        ref.free()


def test_a_wrong_nvalues_names_the_call_the_array_and_the_count_and_writes_nothing(
        controller3):
    controller3.start(stop=1.0)
    n = N_BUILT
    for n_values in (1, n - 1, n + 1, 0):
        status, out = _floats(controller3, ["U"], n_values)
        assert status == ERROR
        assert (f"fmi3GetFloat64: nValues = {n_values}, but the 1 value references have {n} "
                f"values (U: an array of {n}; a scalar has 1): nValues must be {n}"
                in controller3.last()), controller3.last()
        assert set(out) == {7.0}                            # nothing written
    status, _ = _floats(controller3, ["V", "U", "J"], n + 1)
    assert status == ERROR and f"nValues must be {n + 2}" in controller3.last()
    status, out = _floats(controller3, ["V", "U", "J", "U"], 2 * n + 2)   # U twice: fine
    assert status == OK and out[1:n + 1] == out[n + 2:2 * n + 2]
    # a set with too few values: refused, q unchanged
    q = controller3.vars["q"]
    before = _floats(controller3, ["q"], N_Q)[1]
    assert controller3.set_status("q", [1.0] * (N_Q - 1)) == ERROR
    assert (f"fmi3SetFloat64: nValues = {N_Q - 1}, but the 1 value references have {N_Q} "
            f"values (q: an array of {N_Q}" in controller3.last())
    assert _floats(controller3, ["q"], N_Q)[1] == before
    assert q.valueReference == _vr(CONTROLLER_VARIABLES, "q[1]")


def test_an_element_reference_a_bad_element_and_a_wrong_type_are_refused_by_name(
        fmi3_fmus, tmp_path, controller3):
    u = controller3.vars["U"].valueReference
    q = controller3.vars["q"].valueReference
    # U[2]'s FMI 2 value reference is no variable of the FMI 3 FMU
    vr = (ctypes.c_uint32 * 1)(u + 1)
    assert controller3.call("fmi3SetFloat64", vr, 1, (ctypes.c_double * 1)(0.0), 1) == ERROR
    assert (f"fmi3SetFloat64: no variable with valueReference {u + 1} (U[2] is an element of "
            f"an array: address the array by its value reference)") in controller3.last()
    # one bad element: the whole set refused in the FMI 2 words, nothing stored
    bad = [1.0] * N_Q
    bad[6] = -1.0
    assert controller3.set_status("q", bad) == ERROR
    assert "fmi3SetFloat64: q[7] = -1.0 must be finite and >= 0" in controller3.last()
    bad[6] = math.nan
    assert controller3.set_status("q", bad) == ERROR and "q[7] = nan is not finite" in \
        controller3.last()
    assert controller3.set_status("U", [0.0] * N_BUILT) == ERROR
    assert "U[1] is an output and cannot be set" in controller3.last()
    controller3.start(stop=1.0)
    out = (ctypes.c_int32 * N_BUILT)()
    assert controller3.call("fmi3GetInt32", (ctypes.c_uint32 * 1)(u), 1, out, N_BUILT) == ERROR
    assert f"valueReference {u} is U, of type Float64, not Int32" in controller3.last()
    assert _floats(controller3, ["q"], N_Q)[1] == [v.start for v in CONTROLLER_VARIABLES
                                                   if v.name.startswith("q[")]
    assert controller3.set_status("q", [1.0] * N_Q) == ERROR       # fixed: not in Step Mode
    assert "q[1] is a fixed parameter; set it before fmi3ExitInitializationMode" in \
        controller3.last()
    assert q == _vr(CONTROLLER_VARIABLES, "q[1]")
    assert "fmi2" not in controller3.messages()


def test_the_rate_transition_takes_its_commands_as_one_array(fmi3_fmus, tmp_path):
    inst = Fmi3(fmi3_fmus[RATE], tmp_path)
    try:
        n = int(inst.vars["U"].dimensions[0].start)
        commands = [1e-4 * (j + 1) * (-1) ** j for j in range(n)]
        inst.start({"U": commands}, stop=1.0)
        seen = []
        for k in range(n):
            assert inst.step(k * 0.005, 0.005)[0] == OK
            seen.append(inst.get("u")[0])
        assert seen == commands                 # element by element, one per step
    finally:
        inst.free()


# -- the co-simulation master's names of the elements ----------------------------------------

def test_the_master_sets_elements_by_their_fmi2_names_keeping_the_others(fmi3_fmus):
    inst = Fmu3Instance(fmi3_fmus[CONTROLLER], "controller")
    try:
        assert "q" not in inst.variables and f"q[{N_Q}]" in inst.variables
        inst._slave.instantiate(loggingOn=True, logMessage=inst._log_callback)
        inst._alive = True
        inst.set({"q[3]": 0.5})
        inst.set({"q[5]": 2.5, "R": 2.0})            # a second set keeps q[3]
        inst._raw["fmi3EnterInitializationMode"](inst._slave.component, False, 0.0, 0.0,
                                                 True, 1.0)
        names = ["q[5]", "V", "q[3]", "q[1]", "U[1]", f"U[{N_BUILT}]"]
        got = inst.getter(names)()
        assert got[0] == 2.5 and got[2] == 0.5
        assert got[3] == next(v.start for v in CONTROLLER_VARIABLES if v.name == "q[1]")
        with pytest.raises(TypeError, match="method is a Enumeration, not Float64"):
            inst.real_setter(["method"])
    finally:
        inst.free()


def test_the_plants_have_no_arrays(fmi3_fmus):
    for model in (PLANT, NONLINEAR):
        with zipfile.ZipFile(fmi3_fmus[model]) as z:
            root = ElementTree.fromstring(z.read("modelDescription.xml"))
        assert not list(root.iter("Dimension"))
