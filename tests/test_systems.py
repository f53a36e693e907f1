"""SSP and OSP system descriptions, run by fmpy's SSP runner and by libcosim."""

import importlib.util
import math
import posixpath
import shutil
import zipfile
from xml.dom import minidom
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd, read_ssv, validate_tree

from cosim.export.systems import (closed_loop_cases, export_systems, jacobi_delay,
                                  single_rate_step, system_parameters, write_ssp)
from cosim.host.fmi import ExtractedFmu
from cosim.host.fmus import run_cosim
from cosim.host.schedule import Schedule
from cosim.paper.metrics import convergence_time, rmse
from cosim.paper.scenarios import SCENARIOS
from helpers import CONTROLLER, NONLINEAR, PLANT, RATE, run_python

IMPULSE = {c.key: c for c in SCENARIOS["impulse"].cases}
OSP_NS = {"o": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}
SSP_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
COMPONENT_FMUS = {"plant": PLANT, "controller": CONTROLLER}


# An independent minimal SSP importer, like the hosts that read only what is bound to each
# component: zipfile + ElementTree, no project code, no fmpy.ssp. The SSD's system-level
# ParameterBindings are deliberately ignored.

def _ssv_value(typed):
    kind, value = typed.tag.rsplit("}", 1)[1], typed.get("value")
    if kind == "Real":
        return float(value)
    if kind == "Integer":
        return int(value)
    if kind == "Boolean":
        if value not in ("true", "false", "1", "0"):
            raise ValueError(f"bad xs:boolean {value!r}")
        return value in ("true", "1")
    raise ValueError(f"unsupported parameter type {kind}")


def component_level_read(ssp, ssd="SystemStructure.ssd"):
    """``({component: {parameter: value}}, {component: FMU entry}, [(from, to)])``.

    Values come from each component's own ssd:ParameterBindings only (sources in the
    archive, resolved against the SSD at the archive root, names prefixed by the
    binding's ``prefix``; later bindings win, as the standard says).
    """
    with zipfile.ZipFile(ssp) as z:
        root = ElementTree.fromstring(z.read(ssd))
        system = root.find("ssd:System", SSP_NS)
        values, sources = {}, {}
        for comp in system.iterfind("ssd:Elements/ssd:Component", SSP_NS):
            name = comp.get("name")
            sources[name] = comp.get("source")
            values[name] = {}
            for b in comp.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", SSP_NS):
                assert b.get("sourceBase", "SSD") == "SSD"
                if b.get("source") is not None:
                    pset = ElementTree.fromstring(z.read(posixpath.normpath(b.get("source"))))
                else:
                    pset = b.find("ssd:ParameterValues/ssv:ParameterSet", SSP_NS)
                for p in pset.iterfind("ssv:Parameters/ssv:Parameter", SSP_NS):
                    (typed,) = list(p)
                    values[name][b.get("prefix", "") + p.get("name")] = _ssv_value(typed)
        wires = [((c.get("startElement"), c.get("startConnector")),
                  (c.get("endElement"), c.get("endConnector")))
                 for c in system.iterfind("ssd:Connections/ssd:Connection", SSP_NS)]
    return values, sources, wires


def _lxml(data):
    from lxml import etree
    return etree.fromstring(data)


def run_component_level(ssp, tmp_path, stop_time, control=True):
    """Run the SSD like such an importer: fmpy FMU instances, only the component-level
    values applied, every FMU stepped every controller ``T_step``, values exchanged after
    all have stepped (Jacobi). ``control=False`` holds the plant's ``u`` at 0.

    Returns ``{"time": ..., "<component>.<output>": ...}``, sampled after each step.
    """
    values, sources, wires = component_level_read(ssp)
    with zipfile.ZipFile(ssp) as z:
        z.extractall(tmp_path)
    fmus, md = {}, {}
    for name, source in sources.items():
        path = str(tmp_path / source)
        md[name] = read_model_description(path)
        fmus[name] = FMU2Slave(guid=md[name].guid, unzipDirectory=extract(path),
                               modelIdentifier=md[name].coSimulation.modelIdentifier,
                               instanceName=name)
    vr = {name: {v.name: v for v in m.modelVariables} for name, m in md.items()}
    setter = {"Real": "setReal", "Integer": "setInteger", "Boolean": "setBoolean"}
    getter = {"Real": "getReal", "Integer": "getInteger", "Boolean": "getBoolean"}
    for name, fmu in fmus.items():
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        for pname, value in values[name].items():
            v = vr[name][pname]
            getattr(fmu, setter[v.type])([v.valueReference], [value])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
    # The step the system's description names; 5 ms (the plant's) if nothing is bound.
    step = values["controller"].get("T_step", 0.005)
    signal = {end: 0.0 for _, end in wires}
    recorded = [(c, v.name) for c in fmus for v in md[c].modelVariables if v.causality == "output"]
    rows = []
    try:
        for k in range(int(round(stop_time / step))):
            t = k * step
            for name, fmu in fmus.items():
                for (comp, conn), value in signal.items():
                    if comp == name:
                        v = vr[comp][conn]
                        getattr(fmu, setter[v.type])([v.valueReference], [value])
                fmu.doStep(currentCommunicationPoint=t, communicationStepSize=step)
            out = {(c, n): getattr(fmus[c], getter[vr[c][n].type])([vr[c][n].valueReference])[0]
                   for c, n in recorded}
            for start, end in wires:
                signal[end] = out[start] if control or end != ("plant", "u") else 0.0
            rows.append([t + step] + [out[r] for r in recorded])
    finally:
        for fmu in fmus.values():
            fmu.terminate()
            fmu.freeInstance()
            shutil.rmtree(fmu.unzipDirectory, ignore_errors=True)
    data = np.array(rows, dtype=float)
    result = {"time": data[:, 0]}
    result.update({f"{c}.{n}": data[:, j + 1] for j, (c, n) in enumerate(recorded)})
    return result


@pytest.fixture(scope="module")
def systems(fmus, tmp_path_factory):
    return export_systems(tmp_path_factory.mktemp("system"), fmus)


@pytest.fixture(scope="module")
def pair(fmus):
    plant = ExtractedFmu(fmus[PLANT])
    controller = ExtractedFmu(fmus[CONTROLLER])
    yield plant, controller
    plant.cleanup()
    controller.cleanup()


def emulated(pair, case, master_delay, controller_params):
    """Our controller-first master, delaying the commands like another master would."""
    plant_params = {**case.plant, "seed": 1}
    params = {k: v for k, v in controller_params.items() if k != "T_step"}
    return run_cosim(Schedule(master_delay=master_delay), pair[0], pair[1], plant_params, params)


def test_ssp_is_valid_and_has_a_parameter_set_per_case(systems):
    ssp, _ = systems
    read_ssd(str(ssp), validate=True)                    # against the SSP 1.0 schema
    with zipfile.ZipFile(ssp) as z:
        names = set(z.namelist())
    cases = closed_loop_cases()
    assert len(cases) == 4 + 3 + 1 + 20
    for scenario, case, run, _ in cases:
        suffix = f"_run{run:02d}" if scenario.runs > 1 else ""
        entry = f"resources/{scenario.name}_{case.key}{suffix}.ssv"
        assert entry in names
        params = {p.name: p.value for p in read_ssv(str(ssp), entry, validate=True).parameters}
        T_u = case.controller["T_u"]
        assert float(params["controller.T_step"]) == T_u
        assert float(params["controller.extra_delay"]) == T_u
    assert {"resources/PneumaticIsolationTable.fmu", "resources/MultirateMPCController.fmu"} <= names


def test_a_component_level_reader_finds_every_parameter_of_the_default_case(systems, fmus):
    ssp, _ = systems
    values, sources, _ = component_level_read(ssp)
    assert sources == {c: f"resources/{m}.fmu" for c, m in COMPONENT_FMUS.items()}
    plant, controller = system_parameters(IMPULSE["proposed"], 1, "single-rate")
    # Every parameter any case of the file sets is bound, so one set fully replaces another.
    every = {"plant": set(), "controller": set()}
    for _, case, run, seed in closed_loop_cases():
        p, c = system_parameters(case, seed, "single-rate")
        every["plant"] |= set(p)
        every["controller"] |= set(c)
    assert {"seed", "sensor_noise"} <= every["plant"]
    assert {"T_y", "T_u", "T_step", "extra_delay", "method", "q[1]", "q[20]", "dV_threshold",
            "kalman", "continuous_actuator"} <= every["controller"]
    for component, expected in (("plant", plant), ("controller", controller)):
        got = values[component]
        assert set(got) == every[component], component
        start = {v.name: v for v in read_model_description(str(fmus[COMPONENT_FMUS[component]]))
                 .modelVariables}
        for name, value in got.items():
            assert start[name].causality == "parameter", name
            want = expected.get(name)
            if want is None:                             # not set by this case: the FMU's default
                want = {"Real": float, "Integer": int}.get(start[name].type, str)(start[name].start)
                want = {"true": True, "false": False}.get(want, want)
            assert value == want and type(value) is type(want), (component, name, value, want)
    assert values["controller"]["T_step"] == 0.005 and values["controller"]["extra_delay"] == 0.005
    assert values["controller"]["T_y"] == 0.02 and values["plant"]["seed"] == 1


def test_every_case_has_a_variant_that_binds_it_on_the_components(systems):
    ssp, _ = systems
    names = set()
    with zipfile.ZipFile(ssp) as z:
        for scenario, case, run, seed in closed_loop_cases():
            suffix = f"_run{run:02d}" if scenario.runs > 1 else ""
            set_name = f"{scenario.name}_{case.key}{suffix}"
            root = ElementTree.fromstring(z.read(f"{set_name}.ssd"))
            validate_tree(_lxml(z.read(f"{set_name}.ssd")), "SystemStructureDescription.xsd")
            names.add(root.get("name"))
            values, _, _ = component_level_read(ssp, f"{set_name}.ssd")
            plant, controller = system_parameters(case, seed, "single-rate")
            assert plant.items() <= values["plant"].items(), set_name
            assert controller.items() <= values["controller"].items(), set_name
            # The system-level set of the same variant says the same, with hierarchical names.
            system_set = {p.name: p.value for p in read_ssv(str(ssp), f"resources/{set_name}.ssv")
                          .parameters}
            # (fmpy's runner reads every Boolean as true: the false ones are left to the default.)
            expected = {f"{c}.{n}": v for c, vals in values.items() for n, v in vals.items()
                        if v is not False}
            assert set(system_set) == set(expected), set_name
            for name, value in expected.items():
                if value is True:
                    assert system_set[name] == "true", (set_name, name)
                else:
                    assert float(system_set[name]) == value, (set_name, name)
        default = ElementTree.fromstring(z.read("SystemStructure.ssd"))
    assert len(names) == len(closed_loop_cases()) and default.get("name") not in names
    assert component_level_read(ssp) == component_level_read(ssp, "impulse_proposed.ssd")


def test_an_unknown_default_case_is_named(fmus, tmp_path):
    with pytest.raises(ValueError, match=r"'impulse', 'nope'.*impulse_proposed"):
        write_ssp(tmp_path / "x.ssp", fmus[PLANT],
                  fmus[CONTROLLER], default=("impulse", "nope"))
    assert not (tmp_path / "x.ssp").exists()


# -- OMSimulator's annotation of the master ---------------------------------------------------
# OMSimulator (github.com/OpenModelica/OMSimulator) imports an SSD's system only with its own
# annotation of the master: Model::getSystemType (src/OMSimulatorLib/Model.cpp) reads the kind
# of system from nothing else, and without it System::NewSystem logs "internal error" and the
# command line aborts. Its importer is pugixml, which matches prefixed names literally
# ("oms:FixedStepMaster"), not namespaces, so the prefixes count as much as the names. The
# structure below is the one of OMSimulator's own files at commit
# 2940ef11c2316c167bc78618d89de085b7cac52f, read from (not copied: none of them is vendored)
#   testsuite/tests/resources/toplevelparameter1/SystemStructure.ssd (in the form OMSimulator's
#     exporter writes, SystemWC::exportToSSD_SimulationInformation: description, stepSize,
#     relativeTolerance),
#   testsuite/tests/resources/ParkerSimPack/SystemStructure.ssd and .../LOC/SystemStructure.ssd
#     (the same element with absoluteTolerance too),
# and what its importer reads of it: SystemWC::importFromSSD_SimulationInformation
# (src/OMSimulatorLib/SystemWC.cpp) takes description (a fixed-step master is "oms-ma"),
# stepSize and relativeTolerance; absoluteTolerance is never read.

OMS_FILES = ("testsuite/tests/resources/toplevelparameter1/SystemStructure.ssd",
             "testsuite/tests/resources/ParkerSimPack/SystemStructure.ssd",
             "testsuite/tests/resources/LOC/SystemStructure.ssd")
OMS_NAMESPACES = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
                  "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
                  "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
                  "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/"
                         "schema/oms.xsd"}
OMS_MASTER_PATH = ("ssd:SystemStructureDescription", "ssd:System", "ssd:Annotations",
                   ("ssc:Annotation", {"type": "org.openmodelica"}), "oms:Annotations",
                   "oms:SimulationInformation", "oms:FixedStepMaster")
OMS_MASTER_READ = {"description", "stepSize", "relativeTolerance"}
OMS_MASTER_SEEN = OMS_MASTER_READ | {"absoluteTolerance"}


def _children(node, tag):
    return [c for c in node.childNodes if c.nodeType == c.ELEMENT_NODE and c.tagName == tag]


def oms_fixed_step_master(ssd_bytes):
    """The ``oms:FixedStepMaster`` element as OMSimulator's importer finds it, or fail.

    Follows :data:`OMS_MASTER_PATH` by prefixed names (as pugixml does), checking each
    element's namespace too.
    """
    node = minidom.parseString(ssd_bytes)
    for step in OMS_MASTER_PATH:
        tag, attrs = step if isinstance(step, tuple) else (step, {})
        found = [c for c in _children(node, tag)
                 if all(c.getAttribute(k) == v for k, v in attrs.items())]
        assert len(found) == 1, (f"{tag} {attrs or ''} under {getattr(node, 'tagName', '/')}, "
                                 f"as in OMSimulator's {', '.join(OMS_FILES)}")
        node = found[0]
        prefix = tag.split(":")[0]
        assert node.namespaceURI == OMS_NAMESPACES[prefix], (tag, node.namespaceURI)
    return node


def test_every_ssd_carries_omsimulators_master_annotation_with_the_cases_step(systems):
    ssp, _ = systems
    cases = {f"{scenario.name}_{case.key}" + (f"_run{run:02d}" if scenario.runs > 1 else ""): case
             for scenario, case, run, _ in closed_loop_cases()}
    with zipfile.ZipFile(ssp) as z:
        ssds = sorted(n for n in z.namelist() if n.endswith(".ssd"))
        assert len(ssds) == 1 + len(closed_loop_cases())
        for name in ssds:
            data = z.read(name)
            root = minidom.parseString(data).documentElement
            for prefix, uri in OMS_NAMESPACES.items():         # the prefixes OMSimulator uses
                assert root.getAttribute(f"xmlns:{prefix}") == uri, (name, prefix)
            master = oms_fixed_step_master(data)
            attrs = set(master.attributes.keys())
            assert OMS_MASTER_READ <= attrs <= OMS_MASTER_SEEN, (name, attrs)
            assert master.getAttribute("description") == "oms-ma"
            step = float(master.getAttribute("stepSize"))
            assert 0 < float(master.getAttribute("relativeTolerance")) < 1
            # The step is the one the controller is bound to take (its component-level
            # T_step, read from the file like an importer) ...
            values, _, _ = component_level_read(ssp, name)
            assert step == values["controller"]["T_step"] == values["controller"]["T_u"], name
            # ... and its case's valve period: 5 ms, or 20 ms for the conventional law at 20 ms.
            case = cases.get(name.removesuffix(".ssd"), IMPULSE["proposed"])
            assert step == case.controller["T_u"], name
            validate_tree(_lxml(data), "SystemStructureDescription.xsd")
    by_variant = {}
    with zipfile.ZipFile(ssp) as z:
        for name in ("impulse_proposed.ssd", "impulse_conventional.ssd", "SystemStructure.ssd"):
            by_variant[name] = float(oms_fixed_step_master(z.read(name)).getAttribute("stepSize"))
    assert by_variant == {"impulse_proposed.ssd": 0.005, "impulse_conventional.ssd": 0.02,
                          "SystemStructure.ssd": 0.005}


def test_the_single_rate_step_is_refused_unless_the_controller_and_the_plant_can_take_it():
    case = IMPULSE["proposed"]
    _, controller = system_parameters(case, 1, "single-rate")
    assert single_rate_step(case, controller) == 0.005
    conventional = IMPULSE["conventional"]
    assert single_rate_step(conventional, system_parameters(conventional, 1, "single-rate")[1]) \
        == 0.02
    bad = [({"T_step": 0.02}, "is not the controller's T_u = 0.005"),
           ({"T_step": 0.0075, "T_u": 0.0075}, "not a whole multiple of the plant's step"),
           ({"T_step": 0.0025, "T_u": 0.0025}, "not a whole multiple of the plant's step"),
           ({"T_step": math.nan}, "finite number > 0"),
           ({"T_step": -0.005}, "finite number > 0"),
           ({"T_step": None}, "finite number > 0")]
    for change, message in bad:
        with pytest.raises(ValueError, match=f"case proposed: .*{message}"):
            single_rate_step(case, {**controller, **change})


def test_a_cases_parameter_sets_share_its_name_and_lie_flat_in_resources(systems):
    ssp, _ = systems
    with zipfile.ZipFile(ssp) as z:
        entries = [n for n in z.namelist() if n.endswith(".ssv")]
        assert all(posixpath.dirname(n) == "resources" for n in entries), entries
        for scenario, case, run, _ in closed_loop_cases():
            set_name = f"{scenario.name}_{case.key}" + (f"_run{run:02d}" if scenario.runs > 1
                                                          else "")
            root = ElementTree.fromstring(z.read(f"{set_name}.ssd"))
            sources = [b.get("source") for b in root.iter(f"{{{SSP_NS['ssd']}}}ParameterBinding")]
            assert len(sources) == 3, set_name                  # system, plant, controller
            for source in sources:
                pset = ElementTree.fromstring(z.read(source))
                assert pset.get("name") == set_name, (source, pset.get("name"))


@pytest.mark.slow
def test_the_component_level_values_run_the_closed_loop_like_fmpys_ssp_runner(systems, tmp_path):
    ssp, _ = systems
    mine = run_component_level(ssp, tmp_path / "on", 5.0)
    assert np.abs(mine["controller.u"]).max() > 0        # the controller commands air
    fmpy_run = simulate_ssp(str(ssp), stop_time=5.0, step_size=0.005,
                            parameter_set=read_ssv(str(ssp), "resources/impulse_proposed.ssv"))
    n = len(mine["time"])
    assert n == 1000 and np.allclose(fmpy_run["time"][:n] + 0.005, mine["time"], atol=1e-9)
    for name in ("plant.z", "plant.p_a", "plant.u_act", "controller.u"):
        scale = max(np.abs(fmpy_run[name][:n]).max(), 1e-300)
        assert np.abs(mine[name] - fmpy_run[name][:n]).max() <= 1e-9 * scale, name
    # It really controls: the impulse at 1 s settles much faster than with the loop open.
    free = run_component_level(ssp, tmp_path / "off", 5.0, control=False)
    assert np.all(free["plant.u_act"] == 0)
    t_on = convergence_time(mine["time"], mine["plant.z"], 1.0)
    t_off = convergence_time(free["time"], free["plant.z"], 1.0)
    assert t_on < 0.5 * t_off, (t_on, t_off)


@pytest.mark.slow
def test_fmpys_ssp_runner_adds_exactly_one_step_of_delay(systems, pair):
    ssp, _ = systems
    ps = read_ssv(str(ssp), "resources/impulse_proposed.ssv")
    res = simulate_ssp(str(ssp), stop_time=5.0, step_size=0.005, parameter_set=ps)
    z = res["plant.z"][:1000]                            # after each step: z at t + 5 ms
    case = IMPULSE["proposed"]
    _, controller = system_parameters(case, 1, "single-rate")
    right = emulated(pair, case, jacobi_delay("single-rate", 0.02, 0.005), controller)
    assert controller["extra_delay"] == 0.005
    scale = np.abs(right["z"]).max()
    assert np.abs(z - right["z"][1:1001]).max() <= 1e-9 * scale
    # The measurement discriminates: without the delay the trajectories differ clearly.
    wrong = emulated(pair, case, 0.0, controller)
    assert np.abs(z - wrong["z"][1:1001]).max() > 1e-3 * scale


def test_osp_files_carry_the_step_sizes_and_the_delay(systems):
    _, osp = systems
    root = ElementTree.parse(osp / "OspSystemStructure.xml").getroot()
    steps = {s.get("name"): float(s.get("stepSize")) for s in root.iter(f"{{{OSP_NS['o']}}}Simulator")}
    assert steps == {"plant": 0.005, "controller": 0.02, "rate_transition": 0.005}
    conv = ElementTree.parse(osp / "impulse" / "conventional" / "OspSystemStructure.xml").getroot()
    steps = {s.get("name"): float(s.get("stepSize")) for s in conv.iter(f"{{{OSP_NS['o']}}}Simulator")}
    assert steps == {"plant": 0.005, "controller": 0.02, "rate_transition": 0.02}
    values = {iv.get("variable"): iv[0].get("value") for iv in
              root.find("o:Simulators/o:Simulator[@name='controller']/o:InitialValues", OSP_NS)}
    assert float(values["extra_delay"]) == pytest.approx(0.025)
    assert (osp / "impulse" / "conventional" / "OspSystemStructure.xml").is_file()


@pytest.fixture(scope="module")
def libcosim_runs(systems, tmp_path_factory):
    # libcosim aborts its process on an FMU error (an uncaught C++ exception), so it runs
    # in a child process: a failure there fails these tests, not the whole session.
    _, osp = systems
    out = tmp_path_factory.mktemp("libcosim")
    proc = run_python(f"""
        import numpy as np
        from cosim.export.libcosim import run_libcosim
        for key in ("proposed", "conventional"):
            r = run_libcosim({str(osp / "impulse")!r} + "/" + key, 5.0)
            np.savez({str(out)!r} + "/" + key + ".npz", **r)
    """, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return {key: dict(np.load(out / f"{key}.npz")) for key in ("proposed", "conventional")}


@pytest.mark.slow
@pytest.mark.parametrize("key", ["proposed", "conventional"])
def test_libcosim_equals_fmpy_master_with_the_same_total_delay(libcosim_runs, pair, key):
    case = IMPULSE[key]
    _, controller = system_parameters(case, 1, "osp")
    delay = jacobi_delay("osp", case.controller["T_y"], case.controller["T_u"])
    assert delay == pytest.approx({"proposed": 0.025, "conventional": 0.040}[key])
    assert controller["extra_delay"] == delay
    ref = emulated(pair, case, delay, controller)
    got = libcosim_runs[key]
    for name in ("z", "p_a", "u_act"):
        scale = max(np.abs(ref[name]).max(), 1e-300)
        assert np.abs(got[name] - ref[name][1:]).max() <= 1e-9 * scale, name


@pytest.mark.slow
def test_proposed_still_beats_conventional_under_libcosim(libcosim_runs):
    p, c = libcosim_runs["proposed"], libcosim_runs["conventional"]
    assert rmse(p["time"], p["z"]) < rmse(c["time"], c["z"])
    assert convergence_time(p["time"], p["z"], 1.0) < convergence_time(c["time"], c["z"], 1.0)


# -- the same files with the native (C) FMUs --------------------------------------------------

@pytest.fixture(scope="module")
def native_systems(native_fmus, tmp_path_factory):
    return export_systems(tmp_path_factory.mktemp("native_system"), native_fmus)


@pytest.fixture(scope="module")
def native_pair(native_fmus):
    plant = ExtractedFmu(native_fmus[PLANT])
    controller = ExtractedFmu(native_fmus[CONTROLLER])
    yield plant, controller
    plant.cleanup()
    controller.cleanup()


def _needs_python(fmu_bytes_or_path):
    with zipfile.ZipFile(fmu_bytes_or_path) as z:
        cs = ElementTree.fromstring(z.read("modelDescription.xml")).find("CoSimulation")
    return cs.get("needsExecutionTool")


def test_native_export_packs_the_native_fmus(native_systems, tmp_path):
    ssp, osp = native_systems
    with zipfile.ZipFile(ssp) as z:
        z.extractall(tmp_path)
    for name in COMPONENT_FMUS.values():
        assert _needs_python(tmp_path / "resources" / f"{name}.fmu") == "false", name
    for name in (PLANT, CONTROLLER, RATE):
        assert _needs_python(osp / f"{name}.fmu") == "false", name


def test_native_ssp_under_fmpys_runner_equals_our_master_with_one_step_of_delay(
        native_systems, native_pair):
    ssp, _ = native_systems
    ps = read_ssv(str(ssp), "resources/impulse_proposed.ssv")
    z = simulate_ssp(str(ssp), stop_time=5.0, step_size=0.005, parameter_set=ps)["plant.z"][:1000]
    case = IMPULSE["proposed"]
    _, controller = system_parameters(case, 1, "single-rate")
    right = emulated(native_pair, case, jacobi_delay("single-rate", 0.02, 0.005), controller)
    scale = np.abs(right["z"]).max()
    assert np.abs(z - right["z"][1:1001]).max() <= 1e-9 * scale


@pytest.fixture(scope="module")
def native_libcosim_runs(native_systems, tmp_path_factory):
    # libcosim with the native FMUs: no FMU runs Python code (libcosimpy is only the driver).
    _, osp = native_systems
    out = tmp_path_factory.mktemp("native_libcosim")
    proc = run_python(f"""
        import numpy as np
        from cosim.export.libcosim import run_libcosim
        for key in ("proposed", "conventional"):
            r = run_libcosim({str(osp / "impulse")!r} + "/" + key, 5.0)
            np.savez({str(out)!r} + "/" + key + ".npz", **r)
    """, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return {key: dict(np.load(out / f"{key}.npz")) for key in ("proposed", "conventional")}


@pytest.mark.slow
@pytest.mark.parametrize("key", ["proposed", "conventional"])
def test_native_osp_under_libcosim_equals_our_master_with_the_same_total_delay(
        native_libcosim_runs, native_pair, key):
    case = IMPULSE[key]
    _, controller = system_parameters(case, 1, "osp")
    delay = jacobi_delay("osp", case.controller["T_y"], case.controller["T_u"])
    ref = emulated(native_pair, case, delay, controller)
    got = native_libcosim_runs[key]
    assert len(got["z"]) == 1000 and np.abs(ref["u_act"]).max() > 0
    for name in ("z", "p_a", "u_act"):
        scale = max(np.abs(ref[name]).max(), 1e-300)
        assert np.abs(got[name] - ref[name][1:]).max() <= 1e-9 * scale, name
    # ... and the loop delay is the one the file declares: without it the runs differ.
    wrong = emulated(native_pair, case, 0.0, controller)
    assert np.abs(got["z"] - wrong["z"][1:]).max() > 1e-3 * np.abs(ref["z"]).max()


@pytest.mark.slow
def test_proposed_still_beats_conventional_under_libcosim_with_native_fmus(native_libcosim_runs):
    p, c = native_libcosim_runs["proposed"], native_libcosim_runs["conventional"]
    assert rmse(p["time"], p["z"]) < rmse(c["time"], c["z"])
    assert convergence_time(p["time"], p["z"], 1.0) < convergence_time(c["time"], c["z"], 1.0)


# -- ecos (ecospy 0.7.2): the native SSP file, a case applied by its parameter set's name ------
# ecos reads only the components' bindings of SystemStructure.ssd and gathers the sets of one
# ParameterSet name into one set, applied by name (ecos simulate --parameterSet NAME, or
# EcosSimulation.init(parameter_set=NAME)); with no name, or an unknown one, it applies none
# and says so only in its debug log. Another case runs from the archive unpacked with that
# case's variant as SystemStructure.ssd (ecos takes a folder too), as docs/importing.md says.

ECOS_SIGNALS = ("plant::z", "plant::p_a", "plant::u_act", "controller::u")
ECOS_RUNS = {"proposed": ("impulse_proposed", None, 0.005),
             "conventional": ("impulse_conventional", "impulse_conventional.ssd", 0.02),
             "unknown": ("impulse_propsed", None, 0.005)}


@pytest.fixture(scope="module")
def ecos_runs(native_systems, tmp_path_factory):
    # ecos is C++ (libecosc through ctypes): it runs in a child process, so that an abort
    # there fails these tests and not the session.
    if importlib.util.find_spec("ecospy") is None:
        pytest.fail("ecos is not installed: pip install 'ecospy==0.7.2' (in the test extra: "
                    "pip install -e '.[test]'); it needs libtbb12 (apt-get install libtbb12)")
    ssp, _ = native_systems
    out = tmp_path_factory.mktemp("ecos")
    paths = {}
    for key, (_, variant, _) in ECOS_RUNS.items():
        paths[key] = ssp
        if variant is not None:
            folder = out / variant.removesuffix(".ssd")
            with zipfile.ZipFile(ssp) as z:
                z.extractall(folder)
            shutil.copyfile(folder / variant, folder / "SystemStructure.ssd")
            paths[key] = folder
    runs = {}
    for key, (pset, _, step) in ECOS_RUNS.items():
        proc = run_python(f"""
            import numpy as np
            from ecospy import EcosLib, EcosSimulation
            EcosLib.set_log_level("debug")
            rows = []
            with EcosSimulation(ssp_path={str(paths[key])!r}, step_size={step!r}) as sim:
                sim.init(parameter_set={pset!r})
                for _ in range({round(5.0 / step)}):
                    sim.step()
                    rows.append([sim.get_time()] + [sim.get_real(n) for n in {ECOS_SIGNALS!r}])
                sim.terminate()
            np.save({str(out / key)!r} + ".npy", np.array(rows))
        """, timeout=300)
        assert proc.returncode == 0, (proc.stdout[-2000:], proc.stderr[-3000:])
        data = np.load(out / f"{key}.npy")
        runs[key] = {"time": data[:, 0], "log": proc.stdout,
                     **{n.split("::")[1]: data[:, j + 1] for j, n in enumerate(ECOS_SIGNALS)}}
    return runs


@pytest.mark.parametrize("key", ["proposed", "conventional"])
def test_ecos_applies_a_case_by_its_name_and_equals_our_master_with_the_same_total_delay(
        ecos_runs, native_pair, key):
    got, (pset, _, step) = ecos_runs[key], ECOS_RUNS[key]
    # One name applies the plant's and the controller's sets: both instances.
    assert f"Parameterset '{pset}' applied to 2 instances" in got["log"]
    case = IMPULSE[key]
    _, controller = system_parameters(case, 1, "single-rate")
    assert controller["T_step"] == step
    ref = emulated(native_pair, case, jacobi_delay("single-rate", case.controller["T_y"],
                                                   case.controller["T_u"]), controller)
    assert len(got["time"]) == round(5.0 / step) and np.abs(got["u"]).max() > 0
    at = np.rint(got["time"] / case.schedule.T_plant).astype(int)   # ecos: after each step
    assert np.allclose(ref["time"][at], got["time"], rtol=0, atol=1e-9)
    for name in ("z", "p_a", "u_act"):
        scale = max(np.abs(ref[name]).max(), 1e-300)
        assert np.abs(got[name] - ref[name][at]).max() <= 1e-12 * scale, name
    # The delay is the one the file declares: without it the trajectories differ clearly.
    wrong = emulated(native_pair, case, 0.0, controller)
    assert np.abs(got["z"] - wrong["z"][at]).max() > 1e-3 * np.abs(ref["z"]).max()


def test_ecos_given_an_unknown_set_name_applies_nothing_and_the_loop_runs_open(ecos_runs):
    got, right = ecos_runs["unknown"], ecos_runs["proposed"]
    assert "Parameterset 'impulse_propsed' applied to 0 instances" in got["log"]
    # The controller keeps its default T_step (0: it steps by T_y, 20 ms), refuses every 5 ms
    # step and commands nothing: the impulse's displacement stays.
    assert np.all(got["u"] == 0) and np.all(got["u_act"] == 0)
    assert rmse(got["time"], got["z"]) > 2 * rmse(right["time"], right["z"])


# -- the same files with the nonlinear plant (cosim export --plant nonlinear) ------------------



@pytest.fixture(scope="module")
def nonlinear_systems(fmus, tmp_path_factory):
    # What `cosim export --plant nonlinear` packs: the nonlinear FMU in the plant's place.
    chosen = {**fmus, PLANT: fmus[NONLINEAR]}
    return export_systems(tmp_path_factory.mktemp("nonlinear_system"), chosen)


@pytest.fixture(scope="module")
def nonlinear_pair(fmus):
    plant = ExtractedFmu(fmus[NONLINEAR])
    controller = ExtractedFmu(fmus[CONTROLLER])
    yield plant, controller
    plant.cleanup()
    controller.cleanup()


def test_nonlinear_ssp_packs_the_nonlinear_plant(nonlinear_systems, fmus):
    ssp, _ = nonlinear_systems
    read_ssd(str(ssp), validate=True)
    values, sources, wires = component_level_read(ssp)
    assert sources == {"plant": f"resources/{NONLINEAR}.fmu",
                       "controller": "resources/MultirateMPCController.fmu"}
    with zipfile.ZipFile(ssp) as z:
        packed = z.read(f"resources/{NONLINEAR}.fmu")
        assert "resources/PneumaticIsolationTable.fmu" not in z.namelist()
    with open(fmus[NONLINEAR], "rb") as f:
        assert packed == f.read()
    assert values["plant"] == {"seed": 1, "sensor_noise": False}
    assert (("controller", "u"), ("plant", "u")) in wires


@pytest.mark.slow
def test_nonlinear_ssp_under_fmpys_runner_equals_our_master_with_one_step_of_delay(
        nonlinear_systems, nonlinear_pair, pair):
    ssp, _ = nonlinear_systems
    ps = read_ssv(str(ssp), "resources/impulse_proposed.ssv")
    res = simulate_ssp(str(ssp), stop_time=5.0, step_size=0.005, parameter_set=ps)
    case = IMPULSE["proposed"]
    _, controller = system_parameters(case, 1, "single-rate")
    right = emulated(nonlinear_pair, case, jacobi_delay("single-rate", 0.02, 0.005), controller)
    assert np.abs(right["u_act"]).max() > 0                  # the loop is closed
    for name in ("z", "p_a", "u_act"):
        got = res[f"plant.{name}"][:1000]                    # after each step: at t + 5 ms
        scale = max(np.abs(right[name]).max(), 1e-300)
        assert np.abs(got - right[name][1:1001]).max() <= 1e-9 * scale, name
    # The same file with the linear plant runs another plant: the trajectories differ.
    linear = emulated(pair, case, jacobi_delay("single-rate", 0.02, 0.005), controller)
    z = res["plant.z"][:1000]
    assert np.abs(z - linear["z"][1:1001]).max() > 1e-3 * np.abs(right["z"]).max()


def test_nonlinear_osp_files_name_the_nonlinear_plant(nonlinear_systems, fmus):
    _, osp = nonlinear_systems
    assert (osp / f"{NONLINEAR}.fmu").read_bytes() == fmus[NONLINEAR].read_bytes()
    assert not (osp / "PneumaticIsolationTable.fmu").exists()
    files = [osp / "OspSystemStructure.xml", *sorted(osp.glob("*/*/OspSystemStructure.xml"))]
    assert len(files) == 1 + len(closed_loop_cases())
    for path in files:
        root = ElementTree.parse(path).getroot()
        source = root.find("o:Simulators/o:Simulator[@name='plant']", OSP_NS).get("source")
        assert posixpath.basename(source) == f"{NONLINEAR}.fmu", path
        assert (path.parent / source).resolve() == (osp / f"{NONLINEAR}.fmu").resolve()


@pytest.mark.slow
def test_nonlinear_osp_under_libcosim_equals_our_master_with_the_same_total_delay(
        nonlinear_systems, nonlinear_pair, tmp_path):
    _, osp = nonlinear_systems
    proc = run_python(f"""
        import numpy as np
        from cosim.export.libcosim import run_libcosim
        r = run_libcosim({str(osp / "impulse" / "proposed")!r}, 5.0)
        np.savez({str(tmp_path / "proposed.npz")!r}, **r)
    """, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = dict(np.load(tmp_path / "proposed.npz"))
    case = IMPULSE["proposed"]
    _, controller = system_parameters(case, 1, "osp")
    ref = emulated(nonlinear_pair, case, jacobi_delay("osp", 0.02, 0.005), controller)
    assert len(got["z"]) == 1000 and np.abs(ref["u_act"]).max() > 0
    for name in ("z", "p_a", "u_act"):
        scale = max(np.abs(ref[name]).max(), 1e-300)
        assert np.abs(got[name] - ref[name][1:]).max() <= 1e-9 * scale, name
