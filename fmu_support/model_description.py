"""modelDescription.xml for FMI 2.0 co-simulation, written from a variable table.

pythonfmu's own generator leaves InitialUnknowns empty, declares every output
as depending on every input, carries no units and sets needsExecutionTool;
this writer produces what importing tools need instead:

- a ``UnitDefinitions`` entry, with SI base-unit exponents, for every unit used;
- ``ModelStructure/Outputs`` with ``dependencies=""``: no output depends
  directly on an input at the same communication point (no algebraic loop);
- ``ModelStructure/InitialUnknowns`` listing every output with the parameters
  its initial value depends on;
- ``min``/``max``: what a set accepts (:func:`declared_range`), from each Real's
  physical bound and range check, and each Integer's range check;
- ``needsExecutionTool="true"``: a pythonfmu FMU runs on the importing host's
  Python interpreter with that host's numpy and scipy (FMI 2.0 Sec. 4.3.1:
  "false" would mean the FMU is completely contained inside itself);
- ``canHandleVariableCommunicationStepSize`` as the slave declares it;
- a GUID derived from the rest of the description, so an unchanged model gives
  an unchanged GUID and any change gives a new one.
"""

from __future__ import annotations

import math
import uuid
from xml.etree.ElementTree import Element, SubElement, tostring

from .variables import UNIT_DEFINITIONS

__all__ = ["model_description_element", "format_real", "declared_range"]

_GUID_NAMESPACE = uuid.UUID("6f1c3f1e-3f5b-4d0e-9c55-2b0c6a8f4e21")


def format_real(value):
    """Format a float so that it reads back bit-identically (``repr``)."""
    return repr(float(value))


def _format_start(var):
    if var.type == "Real":
        return format_real(var.start)
    if var.type == "Boolean":
        return "true" if var.start else "false"
    return str(int(var.start))


def declared_range(var):
    """``(min, max)`` that modelDescription.xml declares for a variable, or None.

    What a set accepts: a Real's physical bound ``|value| <= bound`` narrowed by the
    bounds of its range check (``m > 0``: ``min = 0``, excluded by the check; an
    Integer's range check as it is). ``tests/test_declared_ranges.py`` sets the values
    just inside and just outside through both builds.
    """
    check = var.check if var.check is not None and var.check.kind == "range" else None
    if var.type == "Real":
        if var.bound is None or var.allow_nonfinite:
            return None
        lo, hi = -var.bound, var.bound
        if check is not None:
            lo, hi = max(lo, check.lo), min(hi, check.hi)
        return lo, hi
    if var.type == "Integer" and check is not None and not (check.lo_open or check.hi_open):
        return check.lo, check.hi
    return None


def model_description_element(*, model_name, description, variables, version,
                              generation_tool, default_experiment, log_categories,
                              can_get_and_set_state=False, author=None,
                              variable_step_size=True):
    """Build the ``fmiModelDescription`` element of an FMI 2.0 CS FMU.

    Parameters
    ----------
    model_name : str
        Model name, also used as ``modelIdentifier``.
    description : str
        One-paragraph description of the model.
    variables : sequence of fmu_support.variables.Variable
        All model variables in value-reference order (vr = index).
    version : str
        Model version.
    generation_tool : str
        Name and version of the tool chain.
    default_experiment : dict
        ``startTime``, ``stopTime``, ``stepSize`` [s].
    log_categories : dict
        ``{category: description}``.
    can_get_and_set_state : bool
        Whether the slave supports fmi2Get/SetFMUstate and serialization.
    author : str, optional
    variable_step_size : bool
        ``canHandleVariableCommunicationStepSize``: whether any step size is
        accepted, or only the fixed one the slave documents.

    Returns
    -------
    xml.etree.ElementTree.Element
    """
    attrib = {
        "fmiVersion": "2.0",
        "modelName": model_name,
        "guid": "{00000000-0000-0000-0000-000000000000}",
        "description": description,
        "version": version,
        "generationTool": generation_tool,
        "variableNamingConvention": "structured",
        "numberOfEventIndicators": "0",
    }
    if author:
        attrib["author"] = author
    root = Element("fmiModelDescription", attrib)

    state = "true" if can_get_and_set_state else "false"
    SubElement(root, "CoSimulation", {
        "modelIdentifier": model_name,
        "needsExecutionTool": "true",
        "canHandleVariableCommunicationStepSize": "true" if variable_step_size else "false",
        "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0",
        "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "true",
        "canGetAndSetFMUstate": state,
        "canSerializeFMUstate": state,
        "providesDirectionalDerivative": "false",
    })

    used_units = sorted({v.unit for v in variables if v.unit is not None})
    if used_units:
        units = SubElement(root, "UnitDefinitions")
        for name in used_units:
            unit = SubElement(units, "Unit", {"name": name})
            exponents = UNIT_DEFINITIONS[name]
            SubElement(unit, "BaseUnit", {k: str(e) for k, e in sorted(exponents.items())})

    categories = SubElement(root, "LogCategories")
    for name, text in log_categories.items():
        SubElement(categories, "Category", {"name": name, "description": text})

    SubElement(root, "DefaultExperiment",
               {k: format_real(v) for k, v in default_experiment.items()})

    index = {v.name: i + 1 for i, v in enumerate(variables)}
    model_variables = SubElement(root, "ModelVariables")
    for vr, var in enumerate(variables):
        attrib = {"name": var.name, "valueReference": str(vr), "description": var.description,
                  "causality": var.causality, "variability": var.variability}
        if var.causality != "input":
            # FMI 2.0 (Table in Sec. 2.2.7) allows no initial attribute on inputs.
            attrib["initial"] = var.initial
        sv = SubElement(model_variables, "ScalarVariable", attrib)
        type_attrib = {}
        if var.unit is not None:
            type_attrib["unit"] = var.unit
        limits = declared_range(var)
        if limits is not None:
            for key, x in zip(("min", "max"), limits):
                if x not in (-math.inf, math.inf):
                    type_attrib[key] = (format_real(x) if var.type == "Real"
                                        else str(int(x)))
        if var.initial in ("exact", "approx"):
            type_attrib["start"] = _format_start(var)
        SubElement(sv, var.type, type_attrib)

    structure = SubElement(root, "ModelStructure")
    outputs = [v for v in variables if v.causality == "output"]
    if outputs:
        out = SubElement(structure, "Outputs")
        for var in outputs:
            SubElement(out, "Unknown", {"index": str(index[var.name]), "dependencies": ""})
        init = SubElement(structure, "InitialUnknowns")
        for var in outputs:
            deps = []
            for name in var.initial_dependencies:
                if name not in index:
                    raise ValueError(f"output {var.name}: initial dependency {name!r} is not a variable")
                deps.append(index[name])
            SubElement(init, "Unknown", {"index": str(index[var.name]),
                                         "dependencies": " ".join(str(i) for i in sorted(deps))})

    # The GUID must change whenever the description does and only then.
    digest = tostring(root, encoding="unicode")
    root.set("guid", "{" + str(uuid.uuid5(_GUID_NAMESPACE, digest)) + "}")
    return root
