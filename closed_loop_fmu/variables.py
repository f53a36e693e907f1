"""The closed-loop FMU's interface, made of the plant's and the controller's tables.

No entry is typed anew: every variable of the plant (:data:`plant_fmu.variables.
LINEAR_VARIABLES`) and of the controller (:data:`controller_fmu.variables.VARIABLES`)
that a user of the closed loop sets or reads is taken as it is (unit, start,
bound, check and its text), so that the closed loop refuses a value in the part
FMU's words. Names follow the co-simulation CLI's ``--set`` rule: a parameter
keeps its name if only one of the two FMUs has it; ``L`` and the seven model
coefficients, which both have, are ``plant.NAME`` and ``controller.NAME``.

What the closed loop does not take over:

- the plant's input ``u`` and the controller's measurement inputs: wired inside
  (controller first, as the co-simulation master does);
- the controller's ``T_step`` and ``extra_delay``: the controller is stepped
  every ``T_y`` and its commands reach the plant without a master's delay, so the
  loop's delay is exactly the plant's ``plant.L``;
- the controller's output ``u``: the closed loop's own ``u`` is the command held
  over the next plant step.

Its own entries: ``T_plant``, the plant's step, and the output ``u``.

Plain data: nothing here imports pythonfmu.
"""

from __future__ import annotations

from dataclasses import replace

from controller_fmu.variables import ARRAY_DESCRIPTIONS as CONTROLLER_ARRAYS
from controller_fmu.variables import N_BUILT
from controller_fmu.variables import VARIABLES as CONTROLLER_VARIABLES
from fmu_support.variables import check_positive, real_output, real_parameter
from plant_fmu.variables import LINEAR_VARIABLES as PLANT_VARIABLES

__all__ = ["VARIABLES", "ARRAY_DESCRIPTIONS", "SOURCE", "T_PLANT", "NOT_TAKEN", "COMMANDS", "MEASUREMENTS",
           "PLANT_INPUT", "name_in_loop", "parameters_in_loop"]

_TABLES = {"plant": PLANT_VARIABLES, "controller": CONTROLLER_VARIABLES}
#: Variables of the parts the closed loop does not publish (see the module docstring).
NOT_TAKEN = {"plant": ("u",), "controller": ("T_step", "extra_delay", "u")}
#: The plant's input that the controller's command drives.
PLANT_INPUT = "u"
#: The controller's inputs, each fed from the plant's output of the same name.
MEASUREMENTS = tuple(v.name for v in CONTROLLER_VARIABLES if v.causality == "input")
#: The controller's commands U[1..N]: the command over tick k is U[(k mod r) N / r + 1],
#: r = T_y / T_plant (cosim.host.schedule.Schedule.output_index).
COMMANDS = tuple(f"U[{j}]" for j in range(1, N_BUILT + 1))
#: Default plant step [s]: the co-simulation master's T_plant.
T_PLANT = 0.005

_PARAMETERS = {part: {v.name for v in table if v.causality == "parameter"}
               for part, table in _TABLES.items()}
_SHARED = _PARAMETERS["plant"] & _PARAMETERS["controller"]


def name_in_loop(part, name):
    """The closed loop's name of a part's variable: ``NAME``, or ``part.NAME`` if both have it.

    Parameters
    ----------
    part : {"plant", "controller"}
    name : str
        The variable's name in the part FMU.
    """
    return f"{part}.{name}" if name in _SHARED else name


def parameters_in_loop(plant, controller):
    """The closed loop's ``{name: value}`` of the plant's and the controller's parameters.

    Parameters
    ----------
    plant, controller : dict
        ``{name in the part FMU: value}`` of each part (:func:`name_in_loop` renames them).
    """
    out = {name_in_loop("plant", k): v for k, v in plant.items()}
    out.update({name_in_loop("controller", k): v for k, v in controller.items()})
    return out


def _taken(part, causality):
    return [v for v in _TABLES[part]
            if v.causality == causality and v.name not in NOT_TAKEN[part]]


def _initial_deps(var, part):
    return tuple(name_in_loop(part, d) for d in var.initial_dependencies)


def _in_loop(text):
    """A command's description in the closed loop: its period starts at a measurement."""
    return text.replace("starts at the last doStep", "starts at the last measurement (every T_y)")


def _build():
    """``(variables, source)``: the table and, per variable, ``(part, name in the part)``."""
    source = []
    out = []

    def add(var, part=None, name=None):
        out.append(var)
        source.append((part, name))

    for v in _taken("plant", "input"):                     # f_d
        add(v, "plant", v.name)
    plant_outputs = _taken("plant", "output")
    plant_params = _taken("plant", "parameter")
    controller_params = _taken("controller", "parameter")
    # What the measurements at the start time depend on: the first decision is taken there.
    measured = {d for v in plant_outputs if v.name in MEASUREMENTS
                for d in _initial_deps(v, "plant")}
    decision_deps = tuple(sorted(measured | {name_in_loop("controller", v.name)
                                             for v in controller_params}))
    add(real_output("u", "kg/s", "Air mass flow commanded into the air spring over the plant "
                    "step that starts now (U[j] of the last decision; it acts after plant.L)",
                    decision_deps, variability="discrete"))
    for v in plant_outputs:
        add(replace(v, initial_dependencies=_initial_deps(v, "plant")), "plant", v.name)
    for v in _taken("controller", "output"):
        if v.name in COMMANDS:
            v = replace(v, description=_in_loop(v.description))
        add(replace(v, initial_dependencies=decision_deps), "controller", v.name)
    add(real_parameter("T_plant", T_PLANT, "s", "Step of the plant inside the closed loop "
                       "(the co-simulation master's T_plant): it must divide T_y / N, the time "
                       "each command U[j] holds; every communication step is a whole multiple "
                       "of it", check=check_positive, bound=10.0))
    for v in plant_params:
        add(replace(v, name=name_in_loop("plant", v.name)), "plant", v.name)
    for v in controller_params:
        add(replace(v, name=name_in_loop("controller", v.name)), "controller", v.name)
    return tuple(out), tuple(source)


#: The closed loop's variables, in value-reference order.
VARIABLES, SOURCE = _build()
#: The descriptions of the FMI 3.0 arrays U and q (the controller's, U in the loop's words).
ARRAY_DESCRIPTIONS = {"U": _in_loop(CONTROLLER_ARRAYS["U"]), "q": CONTROLLER_ARRAYS["q"]}
