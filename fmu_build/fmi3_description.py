"""modelDescription.xml and buildDescription.xml of FMI 3.0 co-simulation, from a variable table.

The FMI 3.0 twin of :mod:`fmu_support.model_description`, from the same
:class:`~fmu_support.variables.Variable` tables, with the same names, value
references, units, start values, ``min``/``max`` (:func:`declared_range`),
log categories, default experiment and initial dependencies; what FMI 3.0
writes otherwise:

- the types: ``Float64`` (a Real), ``Int32`` (an Integer), ``Boolean``, and an
  ``Enumeration`` for an Integer whose ``one_of`` check names its values
  (:attr:`~fmu_support.variables.Check.names`), with its ``EnumerationType``
  in ``TypeDefinitions`` (item names and the meanings as descriptions); FMI 3
  reads and writes an Enumeration as Int64;
- the independent variable ``time`` (FMI 3.0 requires one), at the value
  reference after the table's (:func:`time_value_reference`): the FMU's
  current communication point, read-only;
- arrays: each family ``NAME[1]`` ... ``NAME[N]`` of the table (consecutive value
  references, one unit, bound, check, causality and variability; :func:`array_families`)
  is one array variable ``NAME`` with ``<Dimension start="N"/>`` (N is fixed when the
  FMU is built: no structural parameter), at the value reference of ``NAME[1]``; its
  ``start`` the elements' starts, space-separated, its description the slave's
  ``ARRAY_DESCRIPTIONS[NAME]``. The value references of ``NAME[2]`` ... ``NAME[N]`` are
  no variables of the FMI 3 FMU. A family whose elements differ in unit (the
  controller's ``R_e``, ``R_v``) stays scalars named as in FMI 2
  (``variableNamingConvention="structured"``);
- ``ModelStructure`` by value reference: each output an ``Output`` with
  ``dependencies=""`` (no direct feedthrough) and an ``InitialUnknown`` with
  the value references of the parameters its initial value depends on (an array
  once, by its own value reference);
- the ``CoSimulation`` capabilities the native FMI 3 layer
  (``fmu_support/native/fmi3Functions.c``) has: no Event Mode, no early return, no
  intermediate update, no derivatives, saved states as the slave declares;
  ``canHandleVariableCommunicationStepSize`` as in FMI 2;
- the ``instantiationToken`` derived from the rest of the description (as the
  FMI 2 GUID is), so an unchanged model keeps it and any change gives a new one;
- the compilation units in ``sources/buildDescription.xml`` (FMI 3.0 has no
  ``SourceFiles`` element);
- for a slave class with ``FMI3_CLOCKS`` (:mod:`fmu_support.clocks`; the controller),
  :func:`add_scheduled_execution`: a ``ScheduledExecution`` element beside
  ``CoSimulation``, the periodic input clocks, every output clocked by them.
"""

from __future__ import annotations

import math
import re
import uuid
from dataclasses import dataclass
from xml.etree.ElementTree import Element, SubElement, tostring

from fmu_support.model_description import (_GUID_NAMESPACE, _format_start, declared_range,
                                           format_real)
from fmu_support.variables import UNIT_DEFINITIONS

__all__ = ["FMI3_TYPES", "fmi3_type", "time_value_reference", "enumeration_type_name",
           "ArrayFamily", "array_families", "dimensions", "model_description3_element",
           "build_description_element", "add_scheduled_execution", "clock_value_references"]

#: The FMI 3.0 element of each type of the variable tables (an Integer with named values:
#: ``Enumeration``, see :func:`fmi3_type`).
FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}

_NULL_TOKEN = "{00000000-0000-0000-0000-000000000000}"


def time_value_reference(variables):
    """The value reference of the independent variable ``time``: the one after the table's."""
    return len(variables)


def _is_enumeration(var):
    check = var.check
    return (var.type == "Integer" and check is not None and check.kind == "one_of"
            and bool(getattr(check, "names", ())))


def fmi3_type(var):
    """The FMI 3.0 type element of a variable: ``Float64``, ``Int32``, ``Boolean`` or ``Enumeration``."""
    return "Enumeration" if _is_enumeration(var) else FMI3_TYPES[var.type]


def enumeration_type_name(var):
    """The name of the ``EnumerationType`` of an Enumeration variable (``method`` -> ``MethodType``)."""
    return "".join(part[:1].upper() + part[1:] for part in var.name.split("_")) + "Type"


_ELEMENT = re.compile(r"(.+)\[([0-9]+)\]")


@dataclass(frozen=True)
class ArrayFamily:
    """The elements ``NAME[1]`` ... ``NAME[N]`` of the table that are one FMI 3.0 array.

    Attributes
    ----------
    name : str
        The array's name, ``NAME``.
    value_reference : int
        Its value reference: that of ``NAME[1]`` in the table.
    elements : tuple of fmu_support.variables.Variable
        ``NAME[1]`` ... ``NAME[N]``, in value-reference order.
    """

    name: str
    value_reference: int
    elements: tuple

    @property
    def size(self):
        """N, the number of elements."""
        return len(self.elements)


def _same_declaration(a, b):
    """Whether two elements can share one FMI 3.0 array declaration (all but the start)."""
    return (a.type == b.type and a.causality == b.causality and a.variability == b.variability
            and a.unit == b.unit and a.bound == b.bound and a.check == b.check
            and a.allow_nonfinite == b.allow_nonfinite
            and a.initial_dependencies == b.initial_dependencies
            and declared_range(a) == declared_range(b) and not _is_enumeration(a))


def array_families(variables):
    """The families of indexed names of a table that FMI 3.0 declares as arrays.

    A family is every variable ``NAME[i]`` of one ``NAME``; it is an array if its
    elements are ``NAME[1]`` ... ``NAME[N]`` at consecutive value references, declared
    alike (type, causality, variability, unit, bound, check, initial dependencies), and
    no other variable is called ``NAME``.

    Parameters
    ----------
    variables : sequence of fmu_support.variables.Variable
        The table, in value-reference order.

    Returns
    -------
    arrays : dict
        ``{NAME: ArrayFamily}``, in value-reference order.
    scalars : dict
        ``{NAME: why}``: the families that stay scalars, with the reason.
    """
    members = {}
    for vr, var in enumerate(variables):
        m = _ELEMENT.fullmatch(var.name)
        if m:
            members.setdefault(m.group(1), []).append((vr, int(m.group(2)), var))
    names = {v.name for v in variables}
    arrays, scalars = {}, {}
    for name, elements in members.items():
        vrs = [vr for vr, _, _ in elements]
        if name in names:
            scalars[name] = f"a variable is called {name}"
        elif ([i for _, i, _ in elements] != list(range(1, len(elements) + 1))
              or vrs != list(range(vrs[0], vrs[0] + len(vrs)))):
            scalars[name] = "its elements are not 1..N at consecutive value references"
        elif len({v.unit for _, _, v in elements}) > 1:
            scalars[name] = ("its elements have different units ("
                             + ", ".join(v.unit for _, _, v in elements)
                             + "); an FMI 3.0 array has one")
        elif not all(_same_declaration(elements[0][2], v) for _, _, v in elements):
            scalars[name] = "its elements are declared differently"
        else:
            arrays[name] = ArrayFamily(name, vrs[0], tuple(v for _, _, v in elements))
    return arrays, scalars


def dimensions(variables):
    """Per value reference of the table: 0 a scalar, N the first element of an array of N,
    -1 another element of an array (no variable of the FMI 3.0 FMU)."""
    out = [0] * len(variables)
    for family in array_families(variables)[0].values():
        out[family.value_reference] = family.size
        for k in range(1, family.size):
            out[family.value_reference + k] = -1
    return out


def _meanings(check):
    """The meaning of each value of a one_of check, read back from its text.

    The text is ``"must be 1 (meaning) or 2 (meaning)"``
    (:func:`fmu_support.variables.one_of`); a text of another form gives no meanings.
    """
    text = check.text
    if not text.startswith("must be "):
        return {}
    rest, out = text[len("must be "):], {}
    for i, value in enumerate(check.values):
        head = f"{value} ("
        following = (f") or {check.values[i + 1]} (" if i + 1 < len(check.values) else None)
        if not rest.startswith(head):
            return {}
        rest = rest[len(head):]
        if following is None:
            if not rest.endswith(")"):
                return {}
            out[value], rest = rest[:-1], ""
        else:
            at = rest.find(following)
            if at < 0:
                return {}
            out[value], rest = rest[:at], rest[at + len(") or "):]
    return out


def model_description3_element(*, model_name, description, variables, version,
                               generation_tool, default_experiment, log_categories,
                               can_get_and_set_state=False, author=None,
                               variable_step_size=True, array_descriptions=None):
    """Build the ``fmiModelDescription`` element of an FMI 3.0 co-simulation FMU.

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
        Whether the FMU supports fmi3Get/SetFMUState and serialization.
    author : str, optional
    variable_step_size : bool
        ``canHandleVariableCommunicationStepSize``.
    array_descriptions : dict, optional
        ``{NAME: description}`` of every array of :func:`array_families` (a missing one
        is a ValueError: an array's description says what its elements are).

    Returns
    -------
    xml.etree.ElementTree.Element
        With ``instantiationToken`` set.
    """
    attrib = {"fmiVersion": "3.0", "modelName": model_name, "instantiationToken": _NULL_TOKEN,
              "description": description, "version": version,
              "generationTool": generation_tool, "variableNamingConvention": "structured"}
    if author:
        attrib["author"] = author
    root = Element("fmiModelDescription", attrib)

    state = "true" if can_get_and_set_state else "false"
    SubElement(root, "CoSimulation", {
        "modelIdentifier": model_name,
        "needsExecutionTool": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUState": state,
        "canSerializeFMUState": state,
        "providesDirectionalDerivatives": "false",
        "providesAdjointDerivatives": "false",
        "providesPerElementDependencies": "false",
        "canHandleVariableCommunicationStepSize": "true" if variable_step_size else "false",
        "maxOutputDerivativeOrder": "0",
        "providesIntermediateUpdate": "false",
        "mightReturnEarlyFromDoStep": "false",
        "canReturnEarlyAfterIntermediateUpdate": "false",
        "hasEventMode": "false",
        "providesEvaluateDiscreteStates": "false",
    })

    used_units = sorted({v.unit for v in variables if v.unit is not None})
    if used_units:
        units = SubElement(root, "UnitDefinitions")
        for name in used_units:
            unit = SubElement(units, "Unit", {"name": name})
            SubElement(unit, "BaseUnit",
                       {k: str(e) for k, e in sorted(UNIT_DEFINITIONS[name].items())})

    enumerations = [v for v in variables if _is_enumeration(v)]
    if enumerations:
        types = SubElement(root, "TypeDefinitions")
        for var in enumerations:
            check = var.check
            if len(check.names) != len(check.values):
                raise ValueError(f"variable {var.name}: {len(check.names)} item names for "
                                 f"{len(check.values)} values")
            meanings = _meanings(check)
            etype = SubElement(types, "EnumerationType", {"name": enumeration_type_name(var)})
            for value, name in zip(check.values, check.names):
                item = {"name": name, "value": str(int(value))}
                if value in meanings:
                    item["description"] = meanings[value]
                SubElement(etype, "Item", item)

    categories = SubElement(root, "LogCategories")
    for name, text in log_categories.items():
        SubElement(categories, "Category", {"name": name, "description": text})

    SubElement(root, "DefaultExperiment",
               {k: format_real(v) for k, v in default_experiment.items()})

    arrays = array_families(variables)[0]
    array_descriptions = array_descriptions or {}
    missing = [name for name in arrays if name not in array_descriptions]
    if missing:
        raise ValueError(f"array {missing[0]}: no description (ARRAY_DESCRIPTIONS of the slave)")
    array_of = {v.name: family for family in arrays.values() for v in family.elements}
    # The FMI 3 value reference of each name of the table: an element's is its array's.
    vr_of = {v.name: (array_of[v.name].value_reference if v.name in array_of else vr)
             for vr, v in enumerate(variables)}
    model_variables = SubElement(root, "ModelVariables")
    # FMI 3.0 requires the independent variable; the layer reads it as the instance's time.
    SubElement(model_variables, "Float64", {
        "name": "time", "valueReference": str(time_value_reference(variables)),
        "description": "Simulation time (the current communication point)",
        "causality": "independent", "variability": "continuous", "unit": "s"})
    for vr, var in enumerate(variables):
        family = array_of.get(var.name)
        if family is not None and family.value_reference != vr:
            continue                                    # declared with its array
        kind = fmi3_type(var)
        attrib = {"name": family.name if family else var.name, "valueReference": str(vr),
                  "description": (array_descriptions[family.name] if family
                                  else var.description),
                  "causality": var.causality, "variability": var.variability}
        if kind == "Enumeration":
            attrib["declaredType"] = enumeration_type_name(var)
        if var.causality != "input":
            attrib["initial"] = var.initial
        if var.unit is not None:
            attrib["unit"] = var.unit
        limits = declared_range(var) if kind != "Enumeration" else None
        if limits is not None:
            for key, x in zip(("min", "max"), limits):
                if x not in (-math.inf, math.inf):
                    attrib[key] = format_real(x) if var.type == "Real" else str(int(x))
        if var.initial in ("exact", "approx") or var.causality == "input":
            attrib["start"] = " ".join(_format_start(v) for v in
                                       (family.elements if family else (var,)))
        element = SubElement(model_variables, kind, attrib)
        if family is not None:
            SubElement(element, "Dimension", {"start": str(family.size)})

    structure = SubElement(root, "ModelStructure")
    outputs = [v for vr, v in enumerate(variables)
               if v.causality == "output" and vr_of[v.name] == vr]
    for var in outputs:
        SubElement(structure, "Output", {"valueReference": str(vr_of[var.name]),
                                         "dependencies": ""})
    for var in outputs:
        deps = []
        for name in var.initial_dependencies:
            if name not in vr_of:
                raise ValueError(f"output {var.name}: initial dependency {name!r} is not a "
                                 f"variable")
            deps.append(vr_of[name])
        SubElement(structure, "InitialUnknown",
                   {"valueReference": str(vr_of[var.name]),
                    "dependencies": " ".join(str(i) for i in sorted(set(deps)))})

    return _seal(root)


def _seal(root):
    """Set the ``instantiationToken`` of a description from the rest of it; return root.

    The token must change whenever the description does and only then: it is derived
    from the description with the null token.
    """
    root.set("instantiationToken", _NULL_TOKEN)
    digest = tostring(root, encoding="unicode")
    root.set("instantiationToken", "{" + str(uuid.uuid5(_GUID_NAMESPACE, digest)) + "}")
    return root


def clock_value_references(variables, clocks):
    """``{clock name: value reference}``: the clocks' after ``time``'s, in declared order."""
    first = time_value_reference(variables) + 1
    return {clock.name: first + i for i, clock in enumerate(clocks)}


def add_scheduled_execution(root, variables, clocks):
    """Add the Scheduled Execution interface to an FMI 3.0 co-simulation description.

    ``<ScheduledExecution>`` (the capabilities of ``<CoSimulation>`` that FMI 3.0 shares
    between the interfaces), one ``<Clock>`` per clock (an input clock with
    ``intervalVariability="fixed"``, ``intervalDecimal`` the start value of its interval
    parameter, priority by order), every output clocked by the clocks (``clocks="..."``;
    its ``Output`` depends on them), and no ``InitialUnknown`` for a clocked output (FMI
    3.0: a clocked variable has no initial unknown). The token is derived anew.

    Parameters
    ----------
    root : xml.etree.ElementTree.Element
        From :func:`model_description3_element`.
    variables : sequence of fmu_support.variables.Variable
        The same table.
    clocks : sequence of fmu_support.clocks.PeriodicInputClock
        The slave class's ``FMI3_CLOCKS``.

    Returns
    -------
    xml.etree.ElementTree.Element
        ``root``, changed.
    """
    if not clocks:
        return root
    by_name = {v.name: v for v in variables}
    for clock in clocks:
        for role, name in (("interval", clock.interval), ("must_be_zero", clock.must_be_zero)):
            if name is None:
                continue
            var = by_name.get(name)
            if var is None or var.type != "Real" or var.causality != "parameter":
                raise ValueError(f"clock {clock.name}: {role} {name!r} is not a Real parameter "
                                 f"of the table")
        if clock.name in by_name:
            raise ValueError(f"clock {clock.name}: a variable of the table has that name")
    co_simulation = root.find("CoSimulation")
    shared = ("modelIdentifier", "needsExecutionTool", "canBeInstantiatedOnlyOncePerProcess",
              "canGetAndSetFMUState", "canSerializeFMUState", "providesDirectionalDerivatives",
              "providesAdjointDerivatives", "providesPerElementDependencies")
    element = Element("ScheduledExecution", {k: co_simulation.get(k) for k in shared})
    root.insert(list(root).index(co_simulation) + 1, element)

    vrs = clock_value_references(variables, clocks)
    model_variables = root.find("ModelVariables")
    for priority, clock in enumerate(clocks):
        SubElement(model_variables, "Clock", {
            "name": clock.name, "valueReference": str(vrs[clock.name]),
            "description": clock.description, "causality": "input", "variability": "discrete",
            "intervalVariability": "fixed",
            "intervalDecimal": format_real(by_name[clock.interval].start),
            "priority": str(priority)})
    clocked = " ".join(str(vrs[c.name]) for c in clocks)
    outputs = set()
    for var in model_variables:
        if var.get("causality") == "output":
            var.set("clocks", clocked)
            outputs.add(var.get("valueReference"))
    structure = root.find("ModelStructure")
    for unknown in list(structure):
        if unknown.get("valueReference") not in outputs:
            continue
        if unknown.tag == "Output":
            deps = unknown.get("dependencies", "").split()
            unknown.set("dependencies", " ".join(deps + clocked.split()))
        elif unknown.tag == "InitialUnknown":
            structure.remove(unknown)
    return _seal(root)


def build_description_element(model_name, source_files, libraries=("m",)):
    """The ``fmiBuildDescription`` of ``sources/buildDescription.xml`` (FMI 3.0, Sec. 2.5.1).

    Parameters
    ----------
    model_name : str
        The ``modelIdentifier``.
    source_files : sequence of str
        The compilation units, in ``sources/`` (their headers and included C files beside
        them: the include directory is ``sources/`` itself).
    libraries : sequence of str
        The libraries to link (``m``: libm, the only one).

    Returns
    -------
    xml.etree.ElementTree.Element
    """
    root = Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    config = SubElement(root, "BuildConfiguration", {"modelIdentifier": model_name})
    files = SubElement(config, "SourceFileSet", {"language": "C99"})
    for name in source_files:
        SubElement(files, "SourceFile", {"name": name})
    for name in libraries:
        SubElement(config, "Library", {"name": name, "external": "true",
                                       "description": "the C math library"})
    return root
