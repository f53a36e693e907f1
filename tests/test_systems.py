"""SSP and OSP system descriptions, run by fmpy's SSP runner and by libcosim."""

import importlib.util
import math
import posixpath
import re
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

from cosim.export.systems import (case_names, closed_loop_cases, export_name, export_systems,
                                  jacobi_delay, single_rate_step, system_parameters, write_ssp)
from cosim.host.fmi import ExtractedFmu
from cosim.host.fmus import run_cosim
from cosim.host.schedule import Schedule
from cosim.paper.metrics import convergence_time, rmse
from cosim.paper.scenarios import SCENARIOS
from helpers import CONTROLLER, NONLINEAR, PLANT, RATE
from warm_python import run_warm

IMPULSE = {c.key: c for c in SCENARIOS["impulse"].cases}
OSP_NS = {"o": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}
SSP_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
COMPONENT_FMUS = {"plant": PLANT, "controller": CONTROLLER}


def set_name(scenario, case, run):
    """A case's name in the files, written out here: the scenario's name with ``_`` for ``-``."""
    suffix = f"_run{run:02d}" if scenario.runs > 1 else ""
    return f"{scenario.name}_{case.key}{suffix}".replace("-", "_")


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
        entry = f"resources/{set_name(scenario, case, run)}.ssv"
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
            name = set_name(scenario, case, run)
            root = ElementTree.fromstring(z.read(f"{name}.ssd"))
            validate_tree(_lxml(z.read(f"{name}.ssd")), "SystemStructureDescription.xsd")
            names.add(root.get("name"))
            values, _, _ = component_level_read(ssp, f"{name}.ssd")
            plant, controller = system_parameters(case, seed, "single-rate")
            assert plant.items() <= values["plant"].items(), name
            assert controller.items() <= values["controller"].items(), name
            # The system-level set of the same variant says the same, with hierarchical names.
            system_set = {p.name: p.value for p in read_ssv(str(ssp), f"resources/{name}.ssv")
                          .parameters}
            # (fmpy's runner reads every Boolean as true: the false ones are left to the default.)
            expected = {f"{c}.{n}": v for c, vals in values.items() for n, v in vals.items()
                        if v is not False}
            assert set(system_set) == set(expected), name
            for parameter, value in expected.items():
                if value is True:
                    assert system_set[parameter] == "true", (name, parameter)
                else:
                    assert float(system_set[parameter]) == value, (name, parameter)
        default = ElementTree.fromstring(z.read("SystemStructure.ssd"))
    assert len(names) == len(closed_loop_cases()) and default.get("name") not in names
    assert component_level_read(ssp) == component_level_read(ssp, "impulse_proposed.ssd")


def test_an_unknown_default_case_is_named(fmus, tmp_path):
    with pytest.raises(ValueError, match=r"'impulse', 'nope'.*impulse_proposed"):
        write_ssp(tmp_path / "x.ssp", fmus[PLANT],
                  fmus[CONTROLLER], default=("impulse", "nope"))
    assert not (tmp_path / "x.ssp").exists()


# -- What OMSimulator's importer reads of an SSD ----------------------------------------------
# OMSimulator (github.com/OpenModelica/OMSimulator), read at commit
# 6c2bc6556abb88585452475f40fea429c13dbf2e (master of 2026-03-17: version 3.0 with its Python
# SSP class; the importer's C++ is the v3.0.0 release's but for SSP 2.0 and one error text). Its
# importer is pugixml, which matches prefixed names literally ("oms:FixedStepMaster"), not
# namespaces, so the prefixes count as much as the names. `oms_import` follows it, step by step
# (files under src/OMSimulatorLib/):
#   Scope.cpp:209-214, Scope::importModel: the model is named after the SSD's name attribute and
#     made by Model::NewModel, which refuses a name that is not an ident (Model.cpp:88; the
#     command line then passes a NULL model name on and aborts, exit 134); oms_activateVariant
#     renames the model to the variant's SSD name, refused likewise (Model.cpp:122);
#     "Unknown SSD version" unless the version is Draft20180219, 1.0 or 2.0.
#   ComRef.cpp:40: an ident matches ^[a-zA-Z][a-zA-Z0-9_]*$ (from commit f10e98b2, 2026-03-23,
#     '-' too: 3.0 refuses it, as measured).
#   Model.cpp:871-957, Model::importFromSnapshot: a Draft20180219 SSD warns "Wrong/deprecated
#     content detected" (881); each ssd:System is made by System::NewSystem (an ident,
#     System.cpp:95) of the kind Model::getSystemType (961-1000) reads from its ssd:Annotations;
#     ssd:Units and ssd:Enumerations pass; ssd:DefaultExperiment gives startTime, stopTime and,
#     from ssd:Annotations/ssc:Annotation[@type="org.openmodelica"]/oms:Annotations/
#     oms:SimulationInformation (SSP 1.0 or 2.0), resultFile, loggingInterval, bufferSize and
#     signalFilter (942-950; a signalFilter names a file in the archive, else "Failed to find
#     node", Snapshot.cpp); any other element is "wrong xml schema detected".
#   Each ssd:Annotations read (the DefaultExperiment's, Model.cpp:918-937; the system's twice,
#     in getSystemType, 974-995, and in System::importFromSnapshot, System.cpp:951-971) warns
#     "Wrong/deprecated content detected" if it has no ssc:Annotation child (no ssd:Annotations
#     at all counts: a null node has no children), and again if an org.openmodelica annotation
#     has no oms:Annotations child.
#   System.cpp:820-, System::importFromSnapshot: the components of ssd:Elements, made by
#     ComponentFMUCS::NewComponent, which refuses a name that is not an ident
#     (ComponentFMUCS.cpp:65); nested ssd:Systems likewise.
#   SystemWC.cpp:127-, SystemWC::importFromSSD_SimulationInformation: from oms:FixedStepMaster,
#     description (a fixed-step master is "oms-ma"), stepSize and relativeTolerance.
# The element forms are those of OMSimulator's own files, e.g. its test suite's
# testsuite/resources/toplevelparameter1/SystemStructure.ssd (the form its exporter writes,
# Model::exportToSSD and SystemWC::exportToSSD_SimulationInformation).

OMS_NAMESPACES = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
                  "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
                  "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
                  "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/"
                         "schema/oms.xsd"}
OMS_IDENT = re.compile(r"^[a-zA-Z][a-zA-Z0-9_]*$")             # ComRef.cpp:40
OMS_DEPRECATED = "Wrong/deprecated content detected"
OMS_MASTER_READ = {"description", "stepSize", "relativeTolerance"}
OMS_INFORMATION_READ = {"resultFile", "loggingInterval", "bufferSize", "signalFilter"}
XS_DECIMAL = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)")           # schema/oms.xsd types them so


def _children(node, tag=None):
    return [c for c in getattr(node, "childNodes", ()) if c.nodeType == c.ELEMENT_NODE
            and (tag is None or c.tagName == tag)]


def _child(node, tag):
    """pugixml's ``node.child(tag)``: the first child element of that name, or None."""
    found = _children(node, tag)
    return found[0] if found else None


def _oms_annotations(annotations, log):
    """The ``oms:Annotations`` OMSimulator reads from an ``ssd:Annotations`` (or None).

    Appends to ``log`` the warnings it logs on the way (Model.cpp:918-937).
    """
    annotation = _child(annotations, "ssc:Annotation")
    if annotation is None:
        annotation = _child(annotations, "ssd:Annotation")
        log.append(OMS_DEPRECATED)
    if annotation is None or annotation.getAttribute("type") != "org.openmodelica":
        return None
    oms = _child(annotation, "oms:Annotations")
    if oms is None:
        log.append(OMS_DEPRECATED)
        return annotation
    return oms


def oms_import(ssd_bytes):
    """What OMSimulator 3.0 logs and reads when it imports this SSD (see above).

    Returns ``{"errors": [...], "warnings": [...], "masters": {system: FixedStepMaster
    element or None}, "information": {attribute: value} of the DefaultExperiment's
    oms:SimulationInformation, "names": number of names it checked}``.
    """
    errors, warnings, masters, information = [], [], {}, {}
    checked = [0]

    def ident(name, where):
        checked[0] += 1
        if not OMS_IDENT.match(name):
            errors.append(f'"{name}" is not a valid ident ({where})')

    def system(node, where):
        ident(node.getAttribute("name"), where)
        master, kinds = None, []
        for annotations in _children(node, "ssd:Annotations"):     # Model::getSystemType
            oms = _oms_annotations(annotations, warnings)
            for info in _children(oms, "oms:SimulationInformation"):
                kinds.append(info)
                master = _child(info, "oms:FixedStepMaster")
        masters[node.getAttribute("name")] = master
        if not kinds:
            # Model::getSystemType found no oms:SimulationInformation: no kind of system.
            errors.append(f"[NewSystem] internal error ({node.getAttribute('name')})")
        for child in _children(node):                              # System::importFromSnapshot
            if child.tagName == "ssd:Annotations":
                _oms_annotations(child, warnings)
            elif child.tagName == "ssd:Elements":
                for element in _children(child):
                    if element.tagName == "ssd:System":
                        system(element, "System::NewSystem")
                    elif element.tagName == "ssd:Component":
                        ident(element.getAttribute("name"), "ComponentFMUCS::NewComponent")

    root = minidom.parseString(ssd_bytes).documentElement
    assert root.tagName == "ssd:SystemStructureDescription"
    ident(root.getAttribute("name"), "Model::NewModel, Model::rename")
    version = root.getAttribute("version")
    if version not in ("Draft20180219", "1.0", "2.0"):
        warnings.append(f"Unknown SSD version: {version}")
    if version == "Draft20180219":
        warnings.append(OMS_DEPRECATED)
    for child in _children(root):
        if child.tagName == "ssd:System":
            system(child, "System::NewSystem")
        elif child.tagName == "ssd:DefaultExperiment":
            oms = _oms_annotations(_child(child, "ssd:Annotations"), warnings)
            for info in _children(oms, "oms:SimulationInformation"):
                if version in ("1.0", "2.0"):
                    information = {k: v for k, v in info.attributes.items()}
        elif child.tagName not in ("ssd:Units", "ssd:Enumerations"):
            errors.append(f"wrong xml schema detected: {child.tagName}")
    return {"errors": errors, "warnings": warnings, "masters": masters,
            "information": information, "names": checked[0]}


def _prefixes_are_omsimulators(ssd_bytes):
    root = minidom.parseString(ssd_bytes).documentElement
    return {p: root.getAttribute(f"xmlns:{p}") for p in OMS_NAMESPACES} == OMS_NAMESPACES


def _namespaces(node):
    """``{prefix: namespace}`` of every element under ``node``, as the XML parser resolves them."""
    out = {}
    for c in _children(node):
        out.setdefault(c.prefix, set()).add(c.namespaceURI)
        for k, v in _namespaces(c).items():
            out.setdefault(k, set()).update(v)
    return out


@pytest.fixture(scope="module", params=["python", pytest.param("native", marks=pytest.mark.native),
                                        "nonlinear"])
def any_systems(request):
    """The three system folders the main job writes: default, --fmus native, --plant nonlinear."""
    return request.getfixturevalue({"python": "systems", "native": "native_systems",
                                    "nonlinear": "nonlinear_systems"}[request.param])


def test_omsimulators_importer_accepts_every_ssd_with_no_warning(any_systems):
    ssp, _ = any_systems
    cases = {set_name(scenario, case, run): case for scenario, case, run, _ in closed_loop_cases()}
    with zipfile.ZipFile(ssp) as z:
        ssds = sorted(n for n in z.namelist() if n.endswith(".ssd"))
        assert len(ssds) == 1 + len(closed_loop_cases())
        for name in ssds:
            data = z.read(name)
            got = oms_import(data)
            # The model, its system and both components; no name refused, no warning.
            assert got["names"] == 4 and got["errors"] == [] and got["warnings"] == [], (name, got)
            assert _prefixes_are_omsimulators(data), name
            ns = _namespaces(minidom.parseString(data))
            assert all(ns[p] == {uri} for p, uri in OMS_NAMESPACES.items() if p in ns), ns
            # The master: a fixed step of the case's T_u, what the controller is bound to take.
            (master,) = got["masters"].values()
            assert master is not None, name
            assert set(master.attributes.keys()) == OMS_MASTER_READ, name
            assert master.getAttribute("description") == "oms-ma"
            step = float(master.getAttribute("stepSize"))
            assert XS_DECIMAL.fullmatch(master.getAttribute("stepSize")), name
            assert 0 < float(master.getAttribute("relativeTolerance")) < 1
            values, _, _ = component_level_read(ssp, name)
            assert step == values["controller"]["T_step"] == values["controller"]["T_u"], name
            case = cases.get(name.removesuffix(".ssd"), IMPULSE["proposed"])
            assert step == case.controller["T_u"], name
            # The DefaultExperiment's annotation: what OMSimulator would do without it (its own
            # defaults: the result file <model>_res.mat, Model.cpp:49; loggingInterval 0 and
            # bufferSize 10, Model.h:168-169) and no signal filter file to look up.
            info = got["information"]
            model = minidom.parseString(data).documentElement.getAttribute("name")
            assert info == {"resultFile": f"{model}_res.mat", "loggingInterval": "0.0",
                            "bufferSize": "10"}, (name, info)
            assert set(info) <= OMS_INFORMATION_READ and "signalFilter" not in info
            assert XS_DECIMAL.fullmatch(info["loggingInterval"]) and int(info["bufferSize"]) > 0
            validate_tree(_lxml(data), "SystemStructureDescription.xsd")
        by_variant = {n: float(next(iter(oms_import(z.read(n))["masters"].values()))
                               .getAttribute("stepSize"))
                      for n in ("impulse_proposed.ssd", "impulse_conventional.ssd",
                                "SystemStructure.ssd")}
    assert by_variant == {"impulse_proposed.ssd": 0.005, "impulse_conventional.ssd": 0.02,
                          "SystemStructure.ssd": 0.005}


def test_the_import_check_finds_what_omsimulator_reported_on_the_older_files(systems):
    # The files as they were before: no DefaultExperiment annotation, the scenario's own name
    # with its hyphen. OMSimulator 3.0 printed one warning for each such SSD, and refused the
    # single-rate variants' names; the check must say the same, or it checks nothing.
    ssp, _ = systems
    with zipfile.ZipFile(ssp) as z:
        data = z.read("single_rate_conventional_5ms_discrete.ssd")
    doc = minidom.parseString(data)
    experiment = _child(doc.documentElement, "ssd:DefaultExperiment")
    experiment.removeChild(_child(experiment, "ssd:Annotations"))
    assert oms_import(doc.toxml().encode())["warnings"] == [OMS_DEPRECATED]
    doc.documentElement.setAttribute(
        "name", "PneumaticIsolationTableMPC_single-rate_conventional_5ms_discrete")
    got = oms_import(doc.toxml().encode())
    assert len(got["errors"]) == 1 and "single-rate" in got["errors"][0] \
        and "is not a valid ident" in got["errors"][0]
    # The system's annotation in its older form (no oms:Annotations) is read twice, and warns
    # twice; without it the import fails, as OMSimulator's did before the files had it.
    system = _child(doc.documentElement, "ssd:System")
    annotation = _child(_child(system, "ssd:Annotations"), "ssc:Annotation")
    oms = _child(annotation, "oms:Annotations")
    annotation.appendChild(_child(oms, "oms:SimulationInformation"))
    annotation.removeChild(oms)
    got = oms_import(doc.toxml().encode())
    assert got["warnings"] == [OMS_DEPRECATED] * 3
    assert got["masters"]["closed_loop"].getAttribute("stepSize") == "0.005"
    system.removeChild(_child(system, "ssd:Annotations"))
    got = oms_import(doc.toxml().encode())
    assert got["masters"] == {"closed_loop": None}
    assert got["errors"][-1] == "[NewSystem] internal error (closed_loop)"


# -- Names every importer accepts -------------------------------------------------------------
# A name in the files (system, component, variant, ParameterSet, file and folder names) is a C
# identifier that starts with a letter (OMS_IDENT: OMSimulator's rule, the strictest one met).
# FMU variable names (connectors, parameters: "U[1]", "q[20]") are the FMUs' own and not checked.

SSD_TAG = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"
SSV_TAG = "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}"
OSP_TAG = "{http://opensimulationplatform.com/MSMI/OSPSystemStructure}"


def _stem(path):
    return posixpath.splitext(posixpath.basename(path))[0]


def written_names(ssp, osp):
    """``[(what, name)]`` of every name the written files give, read from the files themselves."""
    names = [("SSP file", _stem(str(ssp)))]
    with zipfile.ZipFile(ssp) as z:
        for entry in z.namelist():
            names.append((f"archive entry {entry}", _stem(entry)))
            names += [(f"folder of {entry}", part) for part in entry.split("/")[:-1]]
            if entry.endswith(".ssd"):
                root = ElementTree.fromstring(z.read(entry))
                names.append((f"{entry}: SSD name", root.get("name")))
                for system in root.iter(f"{SSD_TAG}System"):
                    names.append((f"{entry}: system", system.get("name")))
                for comp in root.iter(f"{SSD_TAG}Component"):
                    names += [(f"{entry}: component", comp.get("name")),
                              (f"{entry}: component source", _stem(comp.get("source")))]
                for c in root.iter(f"{SSD_TAG}Connection"):
                    names += [(f"{entry}: connection end", c.get(k))
                              for k in ("startElement", "endElement") if c.get(k)]
                for b in root.iter(f"{SSD_TAG}ParameterBinding"):
                    names.append((f"{entry}: binding source", _stem(b.get("source"))))
            elif entry.endswith(".ssv"):
                root = ElementTree.fromstring(z.read(entry))
                assert root.tag == f"{SSV_TAG}ParameterSet", entry
                names.append((f"{entry}: ParameterSet name", root.get("name")))
    for path in sorted(osp.rglob("*")):
        rel = path.relative_to(osp)
        names += [(f"osp/{rel}", part) for part in rel.parent.parts]
        names.append((f"osp/{rel}", _stem(path.name)))
        if path.name == "OspSystemStructure.xml":
            root = ElementTree.parse(path).getroot()
            for sim in root.iter(f"{OSP_TAG}Simulator"):
                names += [(f"osp/{rel}: simulator", sim.get("name")),
                          (f"osp/{rel}: simulator source", _stem(sim.get("source")))]
                assert (path.parent / sim.get("source")).is_file(), (rel, sim.get("source"))
            names += [(f"osp/{rel}: connection end", v.get("simulator"))
                      for v in root.iter(f"{OSP_TAG}Variable")]
    return names


def test_every_name_in_the_written_files_is_an_identifier(any_systems):
    ssp, osp = any_systems
    names = written_names(ssp, osp)
    bad = [(what, name) for what, name in names if not OMS_IDENT.match(name or "")]
    assert bad == [], bad[:10]
    # Everything was read: 29 SSDs of 4 names plus their sources, 84 sets, 29 OSP files.
    assert len(names) > 1000
    assert ("single_rate_conventional_5ms_discrete.ssd: SSD name",
            "PneumaticIsolationTableMPC_single_rate_conventional_5ms_discrete") in names
    assert any(what.startswith("osp/single_rate/conventional_20ms_continuous/")
               for what, _ in names)
    # ecos applies a case's sets by their one name: each case's three sets share it.
    set_names = {}
    for what, name in names:
        if what.endswith(": ParameterSet name"):
            set_names.setdefault(name, []).append(what)
    assert len(set_names) == len(closed_loop_cases())
    assert all(len(entries) == 3 for entries in set_names.values()), set_names


def test_the_cases_names_in_the_files_keep_the_scenarios_and_map_only_what_importers_refuse():
    names = case_names()
    assert len(names) == len(closed_loop_cases()) == len(set(names.values()))
    for (scenario, key, run), name in names.items():
        assert name == set_name(SCENARIOS[scenario], next(c for c in SCENARIOS[scenario].cases
                                                           if c.key == key), run)
    assert names[("single-rate", "conventional_5ms_discrete", 1)] == \
        "single_rate_conventional_5ms_discrete"
    assert "single-rate" in SCENARIOS                      # the scenario keeps its own name
    assert export_name("a-b.c d") == "a_b_c_d"
    for bad in ("5ms", "_x", "-"):
        with pytest.raises(ValueError, match=f"scenario {re.escape(repr(bad))}.*start with a "
                                             f"letter"):
            export_name(bad, "scenario")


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
            name = set_name(scenario, case, run)
            root = ElementTree.fromstring(z.read(f"{name}.ssd"))
            sources = [b.get("source") for b in root.iter(f"{{{SSP_NS['ssd']}}}ParameterBinding")]
            assert len(sources) == 3, name                      # system, plant, controller
            for source in sources:
                pset = ElementTree.fromstring(z.read(source))
                assert pset.get("name") == name, (source, pset.get("name"))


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
    proc = run_warm(f"""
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


# Every case of the SSP file under fmpy's SSP runner, once with each build's FMUs packed: both
# run the whole 5 s, the loop closed, and agree to the builds' tolerance (the linear plant's
# limit of scripts/compare_builds.py: 1e-9 of each channel's scale).
BUILD_TOLERANCE = 1e-9
CASE_IDS = [set_name(s, c, r) for s, c, r, _ in closed_loop_cases()]


def _fmpy_ssp_run(ssp, name, step):
    return simulate_ssp(str(ssp), stop_time=5.0, step_size=step,
                        parameter_set=read_ssv(str(ssp), f"resources/{name}.ssv"))


def _refusal(pair, case, seed):
    """Our master's report of why the same FMUs refuse the case (fmpy's runner logs nothing)."""
    from cosim.host.fmi import FmuCallError
    _, controller = system_parameters(case, seed, "single-rate")
    try:
        emulated(pair, case, controller["extra_delay"], controller)
    except FmuCallError as exc:
        return str(exc)
    return "our master runs it"


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(CASE_IDS)), ids=CASE_IDS)
def test_every_ssp_case_runs_under_fmpys_runner_with_either_build_and_both_agree(
        systems, native_systems, pair, index):
    scenario, case, run, seed = closed_loop_cases()[index]
    name = set_name(scenario, case, run)
    _, controller = system_parameters(case, seed, "single-rate")
    step = controller["T_step"]
    native = _fmpy_ssp_run(native_systems[0], name, step)
    try:
        python = _fmpy_ssp_run(systems[0], name, step)
    except Exception as exc:
        pytest.fail(f"{name}: the pythonfmu FMUs under fmpy's SSP runner: {exc}; "
                    f"{_refusal(pair, case, seed)}")
    n = round(5.0 / step)
    assert len(python["time"]) >= n and np.all(np.diff(python["time"][:n]) > 0)
    assert np.abs(python["controller.u"][:n]).max() > 0, name         # the loop is closed
    worst = {}
    for channel in python.dtype.names:
        a, b = python[channel][:n], native[channel][:n]
        scale = max(np.abs(b).max(), 1e-300)
        worst[channel] = np.abs(a - b).max() / scale
    assert max(worst.values()) <= BUILD_TOLERANCE, (name, max(worst.items(), key=lambda kv: kv[1]))


@pytest.fixture(scope="module")
def native_libcosim_runs(native_systems, tmp_path_factory):
    # libcosim with the native FMUs: no FMU runs Python code (libcosimpy is only the driver).
    _, osp = native_systems
    out = tmp_path_factory.mktemp("native_libcosim")
    proc = run_warm(f"""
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
        proc = run_warm(f"""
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
    proc = run_warm(f"""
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
