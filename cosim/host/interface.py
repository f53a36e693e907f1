"""What the master connects: the variables of each role, and the checks that an FMU can play it.

The closed loop reads the plant's :data:`PLANT_OUTPUTS`, hands the
:data:`MEASUREMENTS` to the controller, and feeds the controller's ``U[j]``
back to the plant's ``u``; it also records the controller's
:data:`CONTROLLER_DIAGNOSTICS`. Any FMU pair with these variables can be
run, whatever its build.
"""

from __future__ import annotations

__all__ = ["PLANT_OUTPUTS", "MEASUREMENTS", "CONTROLLER_DIAGNOSTICS", "controller_outputs",
           "check_roles", "parameter_starts", "start_value", "array_size", "element_names"]

PLANT_OUTPUTS = ("z", "dz", "p_a", "p_b", "z_meas", "dz_meas", "p_a_meas", "p_b_meas", "u_act")
MEASUREMENTS = ("z_meas", "dz_meas", "p_a_meas", "p_b_meas")
CONTROLLER_DIAGNOSTICS = ("J", "V", "dV", "branch", "iterations", "measurement_ok",
                          "z_hat", "dz_hat", "p_a_hat", "p_b_hat")

# The variables the master connects, per role: an FMU without them cannot play it.
_INTERFACE = {"plant": (("input", ("u",)), ("output", PLANT_OUTPUTS)),
              "controller": (("input", MEASUREMENTS), ("output", ("U[1]",) + CONTROLLER_DIAGNOSTICS))}


def controller_outputs(fmu):
    """Number of ``U[j]`` outputs of a controller FMU (its built n).

    Parameters
    ----------
    fmu : cosim.host.fmi.ExtractedFmu or cosim.host.fmi3.ExtractedFmu3
    """
    n = 0
    while f"U[{n + 1}]" in fmu.variables:
        n += 1
    if n == 0:
        raise ValueError(f"{fmu.path.name} has no outputs U[1], U[2], ...: not a controller FMU")
    return n


def _missing(fmu, role):
    return [name for causality, names in _INTERFACE[role] for name in names
            if name not in fmu.variables or fmu.variables[name].causality != causality]


def _check_role(role, fmu, other):
    missing = _missing(fmu, role)
    if not missing:
        return
    other_role = "controller" if role == "plant" else "plant"
    md = fmu.model_description
    swapped = not _missing(fmu, other_role) and bool(_missing(other, other_role))
    hint = (f"; it has the {other_role}'s interface: are --plant-fmu and --controller-fmu "
            f"swapped?" if swapped else "")
    raise ValueError(f"{fmu.path} (model {md.modelName}) cannot be the {role} FMU: it lacks "
                     f"{', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}{hint}")


def check_roles(plant, controller):
    """Raise ValueError unless ``plant`` and ``controller`` have their roles' variables.

    Parameters
    ----------
    plant, controller : cosim.host.fmi.ExtractedFmu

    Raises
    ------
    ValueError
        Naming the FMU, what it lacks, and whether the two look swapped.
    """
    _check_role("plant", plant, controller)
    _check_role("controller", controller, plant)


def array_size(v):
    """The number of elements of an fmpy variable of FMI 3.0 if it is an array, else None.

    Raises
    ------
    ValueError
        An array of more than one dimension, or whose size is a structural parameter
        (the project's FMUs have neither: their arrays' sizes are fixed when built).
    """
    dims = getattr(v, "dimensions", None) or []
    if not dims:
        return None
    if len(dims) != 1 or dims[0].start is None:
        raise ValueError(f"variable {v.name}: only arrays of one dimension with a fixed size "
                         f"(<Dimension start=\"N\"/>) are supported")
    return int(dims[0].start)


def element_names(v):
    """The names the master gives a variable's values: ``NAME``, or ``NAME[1]`` ... ``NAME[N]``
    of an FMI 3.0 array (the names of the FMI 2.0 build's scalars)."""
    n = array_size(v)
    return [v.name] if n is None else [f"{v.name}[{i}]" for i in range(1, n + 1)]


def parameter_starts(model_description):
    """``{name: start value}`` of an FMU's parameters, typed (:func:`start_value`).

    An FMI 3.0 array's elements by their names ``NAME[i]`` (:func:`element_names`), so that
    both FMI versions give the same keys.
    """
    out = {}
    for v in model_description.modelVariables:
        if v.causality != "parameter":
            continue
        names = element_names(v)
        starts = [v.start] if array_size(v) is None else str(v.start).split()
        if len(starts) != len(names):
            raise ValueError(f"variable {v.name}: {len(starts)} start values for its "
                             f"{len(names)} elements")
        out.update((name, _typed(v.type, start)) for name, start in zip(names, starts))
    return out


def start_value(v):
    """The start value of an fmpy ``ScalarVariable``, typed (bool, int or float).

    FMI 2.0's ``Integer``, FMI 3.0's ``Int32`` and ``Enumeration`` (the FMI 2.0
    build's Integer ``method``) are ints.
    """
    return _typed(v.type, v.start)


def _typed(type_name, start):
    if type_name == "Boolean":
        return str(start).lower() in ("true", "1")
    if type_name in ("Integer", "Int32", "Enumeration"):
        return int(start)
    return float(start)
