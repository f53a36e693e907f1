"""The closed loop as standard system descriptions, from the scenario definitions.

- An SSP 1.0 file (``.ssp``): the plant and controller FMUs, their connections,
  and one parameter set (``.ssv``) per closed-loop case of the paper's
  scenarios. Meant for masters that step every FMU with one step size
  (fmpy's SSP runner, OMSimulator, Simulink): every FMU is stepped every
  ``T_u`` (the controller with ``T_step = T_u``) and the controller hands the
  plant its scalar ``u``.
- Open Simulation Platform ``OspSystemStructure.xml`` files for libcosim:
  plant at 5 ms, rate transition at the controller's ``T_u``, controller at
  its own ``T_y``.

Standard masters exchange values only after every FMU has stepped (Jacobi),
which delays the controller's commands; each file sets the controller's
``extra_delay`` to exactly that delay (see :func:`jacobi_delay`).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import zipfile
from pathlib import Path
from xml.dom import minidom
from xml.etree.ElementTree import Element, SubElement, tostring

from fmu_support.model_description import format_real

from .inprocess import MEASUREMENTS
from .scenarios import SCENARIOS

__all__ = ["closed_loop_cases", "jacobi_delay", "system_parameters", "write_ssp", "write_osp",
           "export_systems", "SSP_NAME", "OSP_DEFAULT_CASE"]

SSP_NAME = "PneumaticIsolationTableMPC.ssp"
#: The case an OSP folder's top-level OspSystemStructure.xml runs.
OSP_DEFAULT_CASE = ("impulse", "proposed")

_NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
       "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
       "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
_OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"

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


def _set_name(scenario, case, run):
    return f"{scenario.name}_{case.key}" + (f"_run{run:02d}" if scenario.runs > 1 else "")


def _pretty(element):
    return minidom.parseString(tostring(element, encoding="unicode")).toprettyxml(
        indent="  ", encoding="UTF-8")


def _typed_value(parent, value, prefix=""):
    """``<Real value=...>`` (or Integer, Boolean) under ``parent``, by the Python type."""
    if isinstance(value, bool):
        SubElement(parent, prefix + "Boolean", {"value": "true" if value else "false"})
    elif isinstance(value, int):
        SubElement(parent, prefix + "Integer", {"value": str(value)})
    else:
        SubElement(parent, prefix + "Real", {"value": format_real(value)})


def _ssv(name, values):
    root = Element("ssv:ParameterSet", {"xmlns:ssv": _NS["ssv"], "xmlns:ssc": _NS["ssc"],
                                        "version": "1.0", "name": name})
    params = SubElement(root, "ssv:Parameters")
    for full_name, value in values.items():
        _typed_value(SubElement(params, "ssv:Parameter", {"name": full_name}), value, "ssv:")
    return _pretty(root)


def _ssv_values(plant, controller):
    values = {f"plant.{k}": v for k, v in plant.items()}
    values.update({f"controller.{k}": v for k, v in controller.items()})
    # fmpy's SSP runner turns every Boolean text into True, "false" included; the
    # Booleans default to false, so only the true ones are written.
    return {k: v for k, v in values.items() if v is not False}


def _connector(parent, name, kind, unit=None):
    c = SubElement(parent, "ssd:Connector", {"name": name, "kind": kind})
    SubElement(c, "ssc:Real", {"unit": unit} if unit else {})


def _units_of(fmu_path):
    from fmpy import read_model_description
    md = read_model_description(str(fmu_path))
    return {v.name: v.unit for v in md.modelVariables}


def write_ssp(path, plant_fmu, controller_fmu, default=("impulse", "proposed")):
    """Write the SSP file with a parameter set per closed-loop case.

    Parameters
    ----------
    path : path-like
        The ``.ssp`` file to write.
    plant_fmu, controller_fmu : path-like
        The FMUs to pack.
    default : (str, str)
        Scenario and case whose parameter set the system binds by default.

    Returns
    -------
    list of str
        The parameter-set files in the archive.
    """
    path = Path(path)
    plant_units, ctrl_units = _units_of(plant_fmu), _units_of(controller_fmu)
    root = Element("ssd:SystemStructureDescription", {
        "xmlns:ssd": _NS["ssd"], "xmlns:ssc": _NS["ssc"], "xmlns:ssv": _NS["ssv"],
        "version": "1.0", "name": "PneumaticIsolationTableMPC"})
    system = SubElement(root, "ssd:System", {
        "name": "closed_loop",
        "description": "Pneumatic isolation table and multirate MPC controller. Step every "
                       "component with the step size controller.T_step of the parameter set "
                       "(0.005 s; 0.02 s for the conventional law at 20 ms); its "
                       "controller.extra_delay is the one step this adds"})
    sets = []
    for scenario, case, run, seed in closed_loop_cases():
        name = _set_name(scenario, case, run)
        sets.append((name, _ssv_values(*system_parameters(case, seed, "single-rate")),
                     (scenario.name, case.key) == default and run == 1))
    bindings = SubElement(system, "ssd:ParameterBindings")
    default_set = next(n for n, _, is_default in sets if is_default)
    SubElement(bindings, "ssd:ParameterBinding", {"source": f"resources/{default_set}.ssv"})
    elements = SubElement(system, "ssd:Elements")
    plant = SubElement(elements, "ssd:Component", {
        "name": "plant", "type": "application/x-fmu-sharedlibrary",
        "source": f"resources/{Path(plant_fmu).name}"})
    pc = SubElement(plant, "ssd:Connectors")
    _connector(pc, "u", "input", plant_units["u"])
    for n in MEASUREMENTS + PLANT_RECORDED:
        _connector(pc, n, "output", plant_units[n])
    ctrl = SubElement(elements, "ssd:Component", {
        "name": "controller", "type": "application/x-fmu-sharedlibrary",
        "source": f"resources/{Path(controller_fmu).name}"})
    cc = SubElement(ctrl, "ssd:Connectors")
    for n in MEASUREMENTS:
        _connector(cc, n, "input", ctrl_units[n])
    for n in ("u",) + CONTROLLER_RECORDED:
        _connector(cc, n, "output", ctrl_units[n])
    connections = SubElement(system, "ssd:Connections")
    for n in MEASUREMENTS:
        SubElement(connections, "ssd:Connection", {"startElement": "plant", "startConnector": n,
                                                   "endElement": "controller", "endConnector": n})
    SubElement(connections, "ssd:Connection", {"startElement": "controller", "startConnector": "u",
                                               "endElement": "plant", "endConnector": "u"})
    units = SubElement(root, "ssd:Units")
    for unit, exps in (("m", {"m": "1"}), ("m/s", {"m": "1", "s": "-1"}),
                       ("Pa", {"kg": "1", "m": "-1", "s": "-2"}), ("kg/s", {"kg": "1", "s": "-1"}),
                       ("1", {})):
        u = SubElement(units, "ssc:Unit", {"name": unit})
        SubElement(u, "ssc:BaseUnit", exps)
    SubElement(root, "ssd:DefaultExperiment", {"startTime": "0.0", "stopTime": "5.0"})
    part = path.with_name(path.name + ".part")
    with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", _pretty(root))
        z.write(plant_fmu, f"resources/{Path(plant_fmu).name}")
        z.write(controller_fmu, f"resources/{Path(controller_fmu).name}")
        for name, values, _ in sets:
            z.writestr(f"resources/{name}.ssv", _ssv(name, values))
    os.replace(part, path)
    return [f"resources/{name}.ssv" for name, _, _ in sets]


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


def write_osp(folder, plant_fmu, controller_fmu, rate_transition_fmu):
    """Write the FMUs and one OspSystemStructure.xml per closed-loop case into ``folder``.

    ``folder/OspSystemStructure.xml`` runs :data:`OSP_DEFAULT_CASE`; every case
    has its own in ``folder/<scenario>/<case>[_runNN]/``.

    Returns
    -------
    dict
        ``{(scenario, case key, run): path of its OspSystemStructure.xml}``.
    """
    from .master import controller_outputs
    from .fmi import ExtractedFmu
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for f in (plant_fmu, controller_fmu, rate_transition_fmu):
        shutil.copy2(f, folder / Path(f).name)
    with ExtractedFmu(controller_fmu) as c:
        n_outputs = controller_outputs(c)
    written = {}
    for scenario, case, run, seed in closed_loop_cases():
        sub = folder / scenario.name / (case.key + (f"_run{run:02d}" if scenario.runs > 1 else ""))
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


def export_systems(out, fmus):
    """Write ``out/PneumaticIsolationTableMPC.ssp`` and ``out/osp/``; return their paths.

    Parameters
    ----------
    out : path-like
    fmus : dict
        Paths of ``PneumaticIsolationTable``, ``MultirateMPCController`` and
        ``RateTransition``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ssp = out / SSP_NAME
    write_ssp(ssp, fmus["PneumaticIsolationTable"], fmus["MultirateMPCController"])
    with tempfile.TemporaryDirectory(dir=out) as tmp:
        write_osp(Path(tmp) / "osp", fmus["PneumaticIsolationTable"],
                  fmus["MultirateMPCController"], fmus["RateTransition"])
        shutil.rmtree(out / "osp", ignore_errors=True)
        os.replace(Path(tmp) / "osp", out / "osp")
    return ssp, out / "osp"
