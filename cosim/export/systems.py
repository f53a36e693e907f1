"""The closed loop as standard system descriptions, from the scenario definitions.

- An SSP 1.0 file (``.ssp``): the plant and controller FMUs, their connections,
  and per closed-loop case of the paper's scenarios a variant ``<case>.ssd``
  whose parameters are bound both on the system (one ``.ssv`` with
  hierarchical names, ``plant.seed``) and on each component (one ``.ssv`` per
  component with its variable names), since importers differ in which level
  they read; ``SystemStructure.ssd`` is the default case. The three sets of a
  case share one ParameterSet name (the case's), so a tool that applies sets
  by name (ecos) applies a whole case at once. Meant for masters that step
  every FMU with one step size (fmpy's SSP runner, OMSimulator, ecos,
  Simulink): every FMU is stepped every ``T_u`` (the controller with
  ``T_step = T_u``) and the controller hands the plant its scalar ``u``. Each
  SSD carries that step in OMSimulator's own annotation of its master
  (``oms:FixedStepMaster``), without which OMSimulator cannot import it, and
  its ``ssd:DefaultExperiment`` carries OMSimulator's annotation of the result
  file, without which OMSimulator warns on every import.
- Open Simulation Platform ``OspSystemStructure.xml`` files for libcosim:
  plant at 5 ms, rate transition at the controller's ``T_u``, controller at
  its own ``T_y``.

Every name the files give (system, component, variant, ParameterSet, file and
folder names) is an identifier: a letter, then letters, digits and underscores
(:data:`IDENTIFIER`). A scenario's or case's own name, which the command line
knows (``single-rate``), appears there as :func:`export_name` makes it
(``single_rate``): OMSimulator refuses a name with a hyphen.

Standard masters exchange values only after every FMU has stepped (Jacobi),
which delays the controller's commands; each file sets the controller's
``extra_delay`` to exactly that delay (see :func:`jacobi_delay`).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import tempfile
from pathlib import Path
from decimal import Decimal
from xml.dom import minidom
from xml.etree.ElementTree import Element, SubElement, tostring

from cosim.host.interface import MEASUREMENTS
from cosim.paper.scenarios import SCENARIOS
from fmu_build.archive import write_archive
from fmu_build.catalogue import controller_fmu, plant_fmu, rate_transition_fmu
from fmu_support.model_description import format_real

__all__ = ["closed_loop_cases", "jacobi_delay", "system_parameters", "single_rate_step",
           "bound_parameters", "write_ssp", "write_osp", "export_systems", "SSP_NAME",
           "OSP_DEFAULT_CASE", "IDENTIFIER", "export_name", "case_names",
           "oms_result_file", "fmi_version", "OSP_FMI3_REFUSED"]

SSP_NAME = "PneumaticIsolationTableMPC.ssp"
_SSD_NAME = "PneumaticIsolationTableMPC"
#: The case an OSP folder's top-level OspSystemStructure.xml runs.
OSP_DEFAULT_CASE = ("impulse", "proposed")

_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
       "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
       "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
_OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
# OMSimulator's vendor annotation: the namespace its own SSDs declare for the prefix oms:
# (src/OMSimulatorLib/Snapshot.cpp), the annotation type and master it reads
# (src/OMSimulatorLib/ssd/Tags.cpp; SystemWC::importFromSSD_SimulationInformation: a fixed-step
# master is "oms-ma", its stepSize and relativeTolerance are read, nothing else).
OMS_NS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
OMS_ANNOTATION_TYPE = "org.openmodelica"
OMS_FIXED_STEP_MASTER = "oms-ma"
#: The relative tolerance the annotation states (OMSimulator's default, ``--tolerance``): it
#: only reaches the FMUs' fmi2SetupExperiment, and both integrate exactly whatever it is.
OMS_RELATIVE_TOLERANCE = 1e-4
#: What the DefaultExperiment's annotation states besides the result file: OMSimulator's own
#: defaults (src/OMSimulatorLib/Model.h: loggingInterval = 0.0, bufferSize = 10), so that the
#: annotation changes nothing but the warning its absence causes.
OMS_LOGGING_INTERVAL = 0.0
OMS_BUFFER_SIZE = 10

#: A name every importer accepts: OMSimulator 3.0 takes a model, system, component or variant
#: name only if it matches ``^[a-zA-Z][a-zA-Z0-9_]*$`` (ComRef::isValidIdent, re_ident in
#: src/OMSimulatorLib/ComRef.cpp), a C identifier that starts with a letter.
IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")

PLANT_RECORDED = ("z", "dz", "p_a", "p_b", "u_act")
CONTROLLER_RECORDED = ("U[1]", "U[2]", "U[3]", "U[4]", "J", "V", "dV", "z_hat", "dz_hat",
                       "p_a_hat", "p_b_hat")


def closed_loop_cases():
    """``[(scenario, case, run, seed)]`` of every closed-loop case (default base seed 0)."""
    out = []
    for scenario in SCENARIOS.values():
        for case in scenario.cases:
            if case.controller is None:
                continue
            for k in range(1, scenario.runs + 1):
                out.append((scenario, case, k, k))
    return out


def jacobi_delay(master, T_y, T_u):
    """Delay a Jacobi master adds between the controller's decision and the plant [s].

    Parameters
    ----------
    master : {"single-rate", "osp"}
        ``single-rate``: every FMU stepped every ``T_u`` (the controller with
        ``T_step = T_u``), values exchanged after each step: one step, ``T_u``.
        ``osp``: controller every ``T_y``, rate transition every ``T_u``, plant
        at the base step (libcosim's fixed-step algorithm): the decision is
        transferred when the controller's step ends, ``T_y`` later, and the
        rate transition passes it on one of its steps after that:
        ``T_y + T_u``.
    T_y, T_u : float
        The controller's measurement and input periods [s]. Both delays are
        multiples of ``T_u``, so the controller can fold them into its model.
    """
    if master == "single-rate":
        return T_u
    if master == "osp":
        return T_y + T_u
    raise ValueError(f"unknown master kind {master!r}")


def system_parameters(case, seed, master):
    """Plant and controller parameters of a case under the given kind of master."""
    T_y, T_u = case.controller["T_y"], case.controller["T_u"]
    plant = {**case.plant, "seed": seed}
    controller = {**case.controller, "extra_delay": jacobi_delay(master, T_y, T_u)}
    if master == "single-rate":
        controller["T_step"] = T_u
    return plant, controller


def single_rate_step(case, controller):
    """The one step size [s] a single-rate master takes for a case: the controller's ``T_step``.

    It is what each SSD's ``oms:FixedStepMaster`` states and what a user gives
    a tool without that annotation (fmpy's ``step_size``, ecos's ``--stepSize``).

    Parameters
    ----------
    case : cosim.paper.scenarios.Case
    controller : dict
        The controller's parameters under a single-rate master
        (:func:`system_parameters`).

    Raises
    ------
    ValueError
        Unless ``T_step`` is finite, positive, the controller's ``T_u`` (the
        period its ``u`` output holds each value) and a whole multiple of the
        case's plant step (``case.schedule.T_plant``, 5 ms: where the
        reference master changes the plant's input).
    """
    step, T_u = controller.get("T_step"), controller["T_u"]
    T_plant = case.schedule.T_plant
    if not (isinstance(step, (int, float)) and not isinstance(step, bool)
            and math.isfinite(step) and step > 0):
        raise ValueError(f"case {case.key}: the single-rate step controller.T_step = {step!r} "
                         f"s must be a finite number > 0")
    if step != T_u:
        raise ValueError(f"case {case.key}: the single-rate step controller.T_step = {step!r} s "
                         f"is not the controller's T_u = {T_u!r} s")
    ratio = step / T_plant
    if not (round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-9 * ratio):
        raise ValueError(f"case {case.key}: the single-rate step {step!r} s is not a whole "
                         f"multiple of the plant's step T_plant = {T_plant!r} s")
    return step


def export_name(name, what="name"):
    """``name`` as the system files write it: an identifier (:data:`IDENTIFIER`).

    Every character other than a letter, a digit or ``_`` becomes ``_``
    (``single-rate`` -> ``single_rate``); the scenarios and their cases keep their
    own names everywhere else (the command line, the results' folders).

    Raises
    ------
    ValueError
        If even so the name does not start with a letter (``what`` says whose it is).
    """
    mapped = re.sub(r"[^A-Za-z0-9_]", "_", str(name))
    if not IDENTIFIER.match(mapped):
        raise ValueError(f"{what} {name!r} gives no name the system files can carry: "
                         f"{mapped!r} does not start with a letter")
    return mapped


def _run_suffix(scenario, run):
    return f"_run{run:02d}" if scenario.runs > 1 else ""


def case_names():
    """``{(scenario name, case key, run): name}``: each closed-loop case's name in the files.

    ``<scenario>_<case>[_runNN]`` with both parts as :func:`export_name` makes
    them (``single_rate_conventional_5ms_discrete``, ``experiment_proposed_run03``):
    the case's ParameterSet name in all its ``.ssv`` files, its variant's file
    name, and (``<scenario>/<case>[_runNN]``) its OSP folder.

    Raises
    ------
    ValueError
        If a name is not an identifier, or two cases would get the same name.
    """
    names, seen = {}, {}
    for scenario, case, run, _ in closed_loop_cases():
        key = (scenario.name, case.key, run)
        name = (export_name(scenario.name, "scenario") + "_"
                + export_name(case.key, f"case of scenario {scenario.name!r}")
                + _run_suffix(scenario, run))
        if name in seen:
            raise ValueError(f"cases {'/'.join(map(str, seen[name]))} and "
                             f"{'/'.join(map(str, key))} would both be named {name!r} in the "
                             f"system files: rename one")
        names[key], seen[name] = name, key
    return names


def _identifier(name, what):
    """``name``, after checking that it is an identifier (:data:`IDENTIFIER`)."""
    if not IDENTIFIER.match(name):
        raise ValueError(f"{what} {name!r} is not an identifier (a letter, then letters, "
                         f"digits and underscores): importers such as OMSimulator refuse it")
    return name


def _decimal(value):
    """``value`` as an xs:decimal (no exponent) that reads back as the same double.

    The digits are ``repr``'s, so any strtod gives the float back; OMSimulator's
    schema (schema/oms.xsd) types its step sizes, tolerances and intervals xs:decimal.
    """
    if not math.isfinite(value):
        raise ValueError(f"{value!r} is not a finite number")
    return format(Decimal(repr(float(value))), "f")


def oms_result_file(ssd_name):
    """The result file OMSimulator writes for an SSD named ``ssd_name`` by default.

    ``<model>_res.mat``, the model being named after the SSD (Model::Model,
    src/OMSimulatorLib/Model.cpp); the DefaultExperiment's annotation states it.
    """
    return f"{ssd_name}_res.mat"


def bound_parameters(master="single-rate"):
    """Names of the parameters the system files bind on each component.

    Every parameter that some closed-loop case sets, so that each case's set
    fully determines them: applying one case's set over another's leaves
    nothing of the first behind.

    Parameters
    ----------
    master : {"single-rate", "osp"}
        Kind of master (see :func:`jacobi_delay`).

    Returns
    -------
    dict
        ``{"plant": [names], "controller": [names]}``, in the order the cases
        first set them.
    """
    names = {"plant": {}, "controller": {}}
    for _, case, _, seed in closed_loop_cases():
        plant, controller = system_parameters(case, seed, master)
        names["plant"].update(dict.fromkeys(plant))
        names["controller"].update(dict.fromkeys(controller))
    return {k: list(v) for k, v in names.items()}


def _pretty(element):
    return minidom.parseString(tostring(element, encoding="unicode")).toprettyxml(
        indent="  ", encoding="UTF-8")


_XML_TYPES = {"Real", "Integer", "Boolean"}
#: The SSP 1.0 parameter type of each FMI 3.0 variable type the FMUs have (SSP 1.0 names
#: FMI 2.0's types; an Enumeration is bound by its number, as FMI 2.0 FMUs write it).
_FMI3_TYPES = {"Float64": "Real", "Int32": "Integer", "Enumeration": "Integer",
               "Boolean": "Boolean"}


def _typed_value(parent, value, prefix="", kind=None):
    """``<Real value=...>`` (or Integer, Boolean) under ``parent``.

    ``kind`` is the FMI type of the variable; by default it follows the Python type.
    """
    if kind is None:
        kind = ("Boolean" if isinstance(value, bool) else
                "Integer" if isinstance(value, int) else "Real")
    if kind == "Boolean":
        SubElement(parent, prefix + "Boolean", {"value": "true" if value else "false"})
    elif kind == "Integer":
        SubElement(parent, prefix + "Integer", {"value": str(int(value))})
    elif kind == "Real":
        SubElement(parent, prefix + "Real", {"value": format_real(float(value))})
    else:
        raise ValueError(f"parameter type {kind!r} is not one of {sorted(_XML_TYPES)}")


def _ssv(name, values, kinds):
    """A parameter-set file; ``values`` and ``kinds`` by parameter name."""
    root = Element("ssv:ParameterSet", {"xmlns:ssv": _NS["ssv"], "xmlns:ssc": _NS["ssc"],
                                        "version": "1.0",
                                        "name": _identifier(name, "ParameterSet name")})
    params = SubElement(root, "ssv:Parameters")
    for full_name, value in values.items():
        _typed_value(SubElement(params, "ssv:Parameter", {"name": full_name}), value, "ssv:",
                     kinds[full_name])
    return _pretty(root)


def _connector(parent, name, kind, unit=None):
    c = SubElement(parent, "ssd:Connector", {"name": name, "kind": kind})
    SubElement(c, "ssc:Real", {"unit": unit} if unit else {})


def _elements(variable):
    """``[(name, start text or None)]`` of one model variable: itself, or an FMI 3.0
    array's elements by their FMI 2.0 names ``NAME[1]``, ``NAME[2]``, ...

    SSP 1.0 has no word for an array element; the system files bind the elements by the
    names the FMI 2.0 FMUs give them (and the cosim master's FMI 3.0 loop reads).
    """
    start = None if variable.start is None else str(variable.start)
    if not variable.dimensions:
        return [(variable.name, start)]
    size = 1
    for dimension in variable.dimensions:
        size *= int(dimension.start)
    starts = start.split() if start is not None else [None] * size
    if len(starts) == 1:
        starts *= size
    return [(f"{variable.name}[{i + 1}]", text) for i, text in enumerate(starts)]


class _FmuVariables:
    """Units, types and start values of an FMU's variables, by name.

    The types are FMI 2.0's (an FMI 3.0 FMU's mapped by :data:`_FMI3_TYPES`), as
    SSP 1.0 parameter sets name them.
    """

    def __init__(self, fmu_path):
        from fmpy import read_model_description
        md = read_model_description(str(fmu_path))
        self.path = Path(fmu_path)
        self.fmi_version = md.fmiVersion
        self.unit, self.kind, self.start = {}, {}, {}
        for v in md.modelVariables:
            kind = _FMI3_TYPES.get(v.type, v.type) if md.fmiVersion == "3.0" else v.type
            for name, text in _elements(v):
                self.unit[name], self.kind[name] = v.unit, kind
                if v.causality == "parameter" and text is not None:
                    self.start[name] = (text == "true" if kind == "Boolean" else
                                        int(text) if kind == "Integer" else float(text))

    def component_values(self, component, names, values):
        """``{name: value}`` for ``names``: ``values`` where given, else the FMU's start."""
        out = {}
        for name in names:
            if name not in self.kind:
                raise ValueError(f"{component} parameter {name!r} is not a variable of "
                                 f"{self.path.name}")
            if self.kind[name] not in _XML_TYPES:
                raise ValueError(f"{component} parameter {name!r} has type {self.kind[name]}, "
                                 f"expected one of {sorted(_XML_TYPES)}")
            if name in values:
                out[name] = values[name]
            elif name in self.start:
                out[name] = self.start[name]
            else:
                raise ValueError(f"{component} parameter {name!r} has no start value in "
                                 f"{self.path.name} and the case sets none")
        return out


def _parameter_sets(name, plant, controller, variables):
    """``{archive entry: ssv bytes}`` of one case.

    ``resources/<name>_plant.ssv`` and ``resources/<name>_controller.ssv`` carry
    bare variable names and are bound on the components; ``resources/<name>.ssv``
    has the same values with hierarchical names (``plant.seed``), bound on the
    system, and is the set fmpy's SSP runner takes as ``parameter_set``. All
    three are named ``name``: ecos gathers the component-level sets of one name
    into one set it applies by that name. The files lie flat in ``resources/``:
    OMSimulator, activating a variant, looks every imported set up there by its
    file name alone.
    """
    names = bound_parameters()
    per_component = {c: variables[c].component_values(c, names[c], values)
                     for c, values in (("plant", plant), ("controller", controller))}
    files, system_values, system_kinds = {}, {}, {}
    for component, values in per_component.items():
        kinds = variables[component].kind
        files[_component_set(name, component)] = _ssv(name, values, kinds)
        for k, v in values.items():
            # fmpy's SSP runner turns every Boolean text into True, "false" included; the
            # Booleans default to false, so the system-level set has only the true ones.
            if v is not False:
                system_values[f"{component}.{k}"] = v
                system_kinds[f"{component}.{k}"] = kinds[k]
    files[f"resources/{name}.ssv"] = _ssv(name, system_values, system_kinds)
    return files


def _component_set(name, component):
    return f"resources/{name}_{component}.ssv"


def _binding(parent, source):
    SubElement(SubElement(parent, "ssd:ParameterBindings"), "ssd:ParameterBinding",
               {"source": source})


def _oms_annotation(system, step):
    """OMSimulator's annotation of its master on ``system``: a fixed step of ``step`` [s].

    OMSimulator reads the kind of a system only from it (without it the
    import fails: ``[NewSystem] internal error``) and steps every FMU with its
    ``stepSize``, exchanging values after each step.
    """
    annotation = SubElement(SubElement(system, "ssd:Annotations"), "ssc:Annotation",
                            {"type": OMS_ANNOTATION_TYPE})
    info = SubElement(SubElement(annotation, "oms:Annotations"), "oms:SimulationInformation")
    SubElement(info, "oms:FixedStepMaster", {
        "description": OMS_FIXED_STEP_MASTER, "stepSize": _decimal(step),
        "relativeTolerance": _decimal(OMS_RELATIVE_TOLERANCE)})


def _oms_default_experiment(root, ssd_name, start, stop):
    """``ssd:DefaultExperiment`` with OMSimulator's annotation of its result file.

    OMSimulator's importer (Model::importFromSnapshot, src/OMSimulatorLib/Model.cpp)
    logs "Wrong/deprecated content detected" unless the DefaultExperiment holds
    ``ssd:Annotations/ssc:Annotation`` (and again unless that, if of type
    ``org.openmodelica``, holds ``oms:Annotations``); from the
    ``oms:SimulationInformation`` in it, it takes ``resultFile``,
    ``loggingInterval``, ``bufferSize`` and ``signalFilter``. The values stated are
    OMSimulator's own defaults; ``signalFilter`` is left out, because a named filter
    file it cannot find is an error, and without one it records every signal.
    """
    experiment = SubElement(root, "ssd:DefaultExperiment", {"startTime": format_real(start),
                                                             "stopTime": format_real(stop)})
    annotation = SubElement(SubElement(experiment, "ssd:Annotations"), "ssc:Annotation",
                            {"type": OMS_ANNOTATION_TYPE})
    SubElement(SubElement(annotation, "oms:Annotations"), "oms:SimulationInformation", {
        "resultFile": oms_result_file(ssd_name),
        "loggingInterval": _decimal(OMS_LOGGING_INTERVAL),
        "bufferSize": str(OMS_BUFFER_SIZE)})


def _ssd(ssd_name, set_name, step, plant_fmu, controller_fmu, variables):
    """The system structure with the parameter set ``set_name`` bound on every level.

    ``step`` [s] is the single-rate master's step (:func:`single_rate_step`).
    """
    # The prefixes are OMSimulator's (it matches prefixed names, not namespaces).
    root = Element("ssd:SystemStructureDescription", {
        "xmlns:ssd": _NS["ssd"], "xmlns:ssc": _NS["ssc"], "xmlns:ssv": _NS["ssv"],
        "xmlns:oms": OMS_NS, "version": "1.0", "name": _identifier(ssd_name, "SSD name")})
    system = SubElement(root, "ssd:System", {
        "name": "closed_loop",
        "description": f"Pneumatic isolation table and multirate MPC controller, parameter set "
                       f"{set_name}. Step every component with the step size controller.T_step "
                       "of the parameter set (0.005 s; 0.02 s for the conventional law at "
                       "20 ms); its controller.extra_delay is the one step this adds"})
    _binding(system, f"resources/{set_name}.ssv")
    elements = SubElement(system, "ssd:Elements")
    plant_units, ctrl_units = variables["plant"].unit, variables["controller"].unit
    plant = SubElement(elements, "ssd:Component", {
        "name": "plant", "type": "application/x-fmu-sharedlibrary",
        "source": f"resources/{Path(plant_fmu).name}"})
    pc = SubElement(plant, "ssd:Connectors")
    _connector(pc, "u", "input", plant_units["u"])
    for n in MEASUREMENTS + PLANT_RECORDED:
        _connector(pc, n, "output", plant_units[n])
    # Importers that read only component-level bindings find the same values here. No
    # parameter connectors are needed: a component's binding matches FMU variable names.
    _binding(plant, _component_set(set_name, "plant"))
    ctrl = SubElement(elements, "ssd:Component", {
        "name": "controller", "type": "application/x-fmu-sharedlibrary",
        "source": f"resources/{Path(controller_fmu).name}"})
    cc = SubElement(ctrl, "ssd:Connectors")
    for n in MEASUREMENTS:
        _connector(cc, n, "input", ctrl_units[n])
    for n in ("u",) + CONTROLLER_RECORDED:
        _connector(cc, n, "output", ctrl_units[n])
    _binding(ctrl, _component_set(set_name, "controller"))
    connections = SubElement(system, "ssd:Connections")
    for n in MEASUREMENTS:
        SubElement(connections, "ssd:Connection", {"startElement": "plant", "startConnector": n,
                                                   "endElement": "controller", "endConnector": n})
    SubElement(connections, "ssd:Connection", {"startElement": "controller", "startConnector": "u",
                                               "endElement": "plant", "endConnector": "u"})
    _oms_annotation(system, step)
    units = SubElement(root, "ssd:Units")
    for unit, exps in (("m", {"m": "1"}), ("m/s", {"m": "1", "s": "-1"}),
                       ("Pa", {"kg": "1", "m": "-1", "s": "-2"}), ("kg/s", {"kg": "1", "s": "-1"}),
                       ("1", {})):
        u = SubElement(units, "ssc:Unit", {"name": unit})
        SubElement(u, "ssc:BaseUnit", exps)
    _oms_default_experiment(root, ssd_name, 0.0, 5.0)
    return _pretty(root)


def write_ssp(path, plant_fmu, controller_fmu, default=("impulse", "proposed")):
    """Write the SSP file with a parameter set and a variant per closed-loop case.

    The archive holds, for every case ``<set>`` (its name from :func:`case_names`:
    ``impulse_proposed``, ``single_rate_conventional_5ms_discrete``,
    ``experiment_conventional_run03``, ...):

    - ``<set>.ssd``: a variant of the system (SSP 1.0 allows several SSDs at
      the root) binding that case's parameters on the system and on each
      component, with OMSimulator's annotation of the case's step
      (:func:`single_rate_step`);
    - ``resources/<set>_plant.ssv``, ``resources/<set>_controller.ssv``: the
      component-level sets (bare variable names);
    - ``resources/<set>.ssv``: the system-level set (``plant.seed``, ...).

    All three sets are named ``<set>``; each SSD's DefaultExperiment carries
    OMSimulator's annotation of its result file. ``SystemStructure.ssd``, the default
    variant (the only SSD that OMSimulator's command line, ecos and fmpy's
    runner read), binds the ``default`` case.

    Parameters
    ----------
    path : path-like
        The ``.ssp`` file to write.
    plant_fmu, controller_fmu : path-like
        The FMUs to pack.
    default : (str, str)
        Scenario and case (its first run) that ``SystemStructure.ssd`` binds.

    Returns
    -------
    list of str
        The system-level parameter-set files in the archive.
    """
    path = Path(path)
    variables = {"plant": _FmuVariables(plant_fmu), "controller": _FmuVariables(controller_fmu)}
    sets, names = [], case_names()
    for scenario, case, run, seed in closed_loop_cases():
        plant, controller = system_parameters(case, seed, "single-rate")
        sets.append((names[(scenario.name, case.key, run)], plant, controller,
                     single_rate_step(case, controller),
                     (scenario.name, case.key) == tuple(default) and run == 1))
    defaults = [(name, step) for name, _, _, step, is_default in sets if is_default]
    if not defaults:
        raise ValueError(f"default {default!r} is not a closed-loop (scenario, case); choose one "
                         f"of {sorted({s[0] for s in sets})}")
    entries = {"SystemStructure.ssd": _ssd(_SSD_NAME, *defaults[0], plant_fmu, controller_fmu,
                                           variables),
               f"resources/{Path(plant_fmu).name}": Path(plant_fmu).read_bytes(),
               f"resources/{Path(controller_fmu).name}": Path(controller_fmu).read_bytes()}
    for name, plant, controller, step, _ in sets:
        entries[f"{name}.ssd"] = _ssd(f"{_SSD_NAME}_{name}", name, step, plant_fmu,
                                      controller_fmu, variables)
        entries.update(_parameter_sets(name, plant, controller, variables))
    write_archive(path, entries)
    return [f"resources/{s[0]}.ssv" for s in sets]


def _osp_initial_values(parent, values):
    iv = SubElement(parent, "InitialValues")
    for name, value in values.items():
        _typed_value(SubElement(iv, "InitialValue", {"variable": name}), value)


def _osp_xml(case, seed, fmu_refs, n_outputs):
    plant, controller = system_parameters(case, seed, "osp")
    T_step, T_y, T_u = case.schedule.T_plant, controller["T_y"], controller["T_u"]
    root = Element("OspSystemStructure", {"xmlns": _OSP_NS, "version": "0.1"})
    SubElement(root, "StartTime").text = format_real(case.schedule.start_time)
    SubElement(root, "BaseStepSize").text = format_real(T_step)
    SubElement(root, "Algorithm").text = "fixedStep"
    sims = SubElement(root, "Simulators")
    for name, ref, step, values in (("plant", fmu_refs["plant"], T_step, plant),
                                    ("controller", fmu_refs["controller"], T_y, controller),
                                    ("rate_transition", fmu_refs["rate_transition"], T_u,
                                     {"T_y": T_y})):
        s = SubElement(sims, "Simulator", {"name": name, "source": ref,
                                           "stepSize": format_real(step)})
        _osp_initial_values(s, values)
    conns = SubElement(root, "Connections")

    def connect(a, an, b, bn):
        c = SubElement(conns, "VariableConnection")
        SubElement(c, "Variable", {"simulator": a, "name": an})
        SubElement(c, "Variable", {"simulator": b, "name": bn})
    for n in MEASUREMENTS:
        connect("plant", n, "controller", n)
    for j in range(1, n_outputs + 1):
        connect("controller", f"U[{j}]", "rate_transition", f"U[{j}]")
    connect("rate_transition", "u", "plant", "u")
    return _pretty(root)


def _extracted(path):
    """The FMU at ``path`` extracted, by the host of its FMI version (2.0 or 3.0)."""
    from fmpy import read_model_description
    if read_model_description(str(path)).fmiVersion == "3.0":
        from cosim.host.fmi3 import ExtractedFmu3
        return ExtractedFmu3(path)
    from cosim.host.fmi import ExtractedFmu
    return ExtractedFmu(path)


def write_osp(folder, plant_fmu, controller_fmu, rate_transition_fmu):
    """Write the FMUs and one OspSystemStructure.xml per closed-loop case into ``folder``.

    ``folder/OspSystemStructure.xml`` runs :data:`OSP_DEFAULT_CASE`; every case
    has its own in ``folder/<scenario>/<case>[_runNN]/``, both names as
    :func:`export_name` writes them (``single_rate/conventional_5ms_discrete/``).

    Returns
    -------
    dict
        ``{(scenario, case key, run): path of its OspSystemStructure.xml}``.
    """
    from cosim.host.interface import controller_outputs
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for f in (plant_fmu, controller_fmu, rate_transition_fmu):
        shutil.copy2(f, folder / Path(f).name)
    c = _extracted(controller_fmu)
    try:
        n_outputs = controller_outputs(c)
    finally:
        c.cleanup()
    written = {}
    case_names()                                    # every case has a name of its own
    for scenario, case, run, seed in closed_loop_cases():
        sub = (folder / export_name(scenario.name, "scenario")
               / (export_name(case.key, "case") + _run_suffix(scenario, run)))
        sub.mkdir(parents=True, exist_ok=True)
        refs = {k: os.path.relpath(folder / Path(f).name, sub) for k, f in
                (("plant", plant_fmu), ("controller", controller_fmu),
                 ("rate_transition", rate_transition_fmu))}
        (sub / "OspSystemStructure.xml").write_bytes(_osp_xml(case, seed, refs, n_outputs))
        written[(scenario.name, case.key, run)] = sub / "OspSystemStructure.xml"
        if (scenario.name, case.key) == OSP_DEFAULT_CASE and run == 1:
            refs = {k: Path(f).name for k, f in (("plant", plant_fmu), ("controller", controller_fmu),
                                                 ("rate_transition", rate_transition_fmu))}
            (folder / "OspSystemStructure.xml").write_bytes(_osp_xml(case, seed, refs, n_outputs))
    return written


#: Why ``cosim export`` writes no OSP files of FMI 3.0 FMUs (measured with libcosimpy 0.0.6).
OSP_FMI3_REFUSED = ("libcosim (libcosimpy 0.0.6) refuses FMI 3.0 FMUs: \"Unsupported feature: "
                    "Unsupported FMI version for FMU\"")


def fmi_version(path):
    """The FMI version of the FMU at ``path`` (``"2.0"``, ``"3.0"``), from its model description."""
    from fmpy import read_model_description
    return read_model_description(str(path)).fmiVersion


def export_systems(out, fmus):
    """Write ``out/PneumaticIsolationTableMPC.ssp`` and ``out/osp/``; return their paths.

    Parameters
    ----------
    out : path-like
    fmus : dict
        ``{model name: path}`` of the plant (under the linear plant's name, whichever
        plant it is), the controller and the rate transition, of either build
        (pythonfmu, or native C: the files are the same, they pack the FMUs given),
        FMI 2.0 or FMI 3.0 (the native build of ``scripts/build_fmus.py --fmi 3``).

    Returns
    -------
    (Path, Path or None)
        The SSP file and the OSP folder; no OSP folder (None) for FMI 3.0 FMUs, which
        libcosim does not load (:data:`OSP_FMI3_REFUSED`): their SSP differs from the
        FMI 2.0 one only in the FMUs it packs.
    """
    out = Path(out)
    plant, controller = fmus[plant_fmu("linear").model], fmus[controller_fmu().model]
    versions = {fmi_version(plant), fmi_version(controller)}
    if len(versions) > 1:
        raise ValueError(f"{Path(plant).name} and {Path(controller).name} are of different "
                         f"FMI versions ({' and '.join(sorted(versions))}): pack FMUs of one")
    out.mkdir(parents=True, exist_ok=True)
    ssp = out / SSP_NAME
    write_ssp(ssp, plant, controller)
    if versions == {"3.0"}:
        return ssp, None
    with tempfile.TemporaryDirectory(dir=out) as tmp:
        write_osp(Path(tmp) / "osp", plant, controller, fmus[rate_transition_fmu().model])
        shutil.rmtree(out / "osp", ignore_errors=True)
        os.replace(Path(tmp) / "osp", out / "osp")
    return ssp, out / "osp"
