"""A study file (TOML), a dict or the command line's short form, read and checked into a Study.

A study file is TOML (read with :mod:`tomllib`); ``docs/studies.md`` describes
every key. In short::

    name = "threshold"
    scenario = "experiment"              # a scenario of ``cosim list``
    methods = ["proposed", "conventional"]   # case keys of that scenario
    seeds = 100                          # seeds first_seed .. first_seed + 99 (or a list)
    plant = "linear"                     # the plant model: linear (default) or nonlinear
    metrics = ["rmse", "settles"]        # default: all of METRICS

    [set]                                # fixed in every cell
    "controller.kalman" = true

    [[grid]]                             # a sub-grid: the product of its lists
    "controller.dV_threshold" = [-1e6, -1.5e5, 0]

    [[grid]]                             # another one, around the same base settings
    "plant.b_u" = { scale = [0.8, 1.0, 1.2] }   # factors of the base value

    [[grid]]                             # the plant model as an axis
    plant = ["linear", "nonlinear"]
    "plant.noise_scale" = [0.0, 1.0]

The cells are the union of the sub-grids' points (a point that two sub-grids
share, e.g. the base settings, is one cell). Every cell's ``params`` holds
every varied parameter: those its sub-grid does not vary have their base
value (the scenario's, after ``[set]``), or None when the methods' base values
differ (then each method keeps its own).

Parameter names are ``plant.NAME`` or ``controller.NAME`` (the FMUs'
parameters), plus the derived ``plant.noise_scale``, which multiplies every
sensor noise standard deviation ``sigma_*`` of the plant. Mismatch between
the plant and the controller's design model is a plant coefficient varied on
its own: ``plant.b_u`` changes the plant while the controller keeps its
design value ``controller.b_u`` (vary ``controller.b_u`` for the opposite).

The disturbance: the study-level ``disturbance`` (``"uniform"`` by default:
the ball's impulse and its time drawn per seed, see
:mod:`cosim.paper.disturbance`; ``"fixed"``: the scenario's values, the
paper's experiment) is every cell's, unless the grid has a ``disturbance``
axis; a table ``[disturbance]`` with ``distribution``, ``impulse_spread`` and
``impulse_window`` sets the ranges. Every method and cell gets the same draw
for the same seed.

The plant model: the study-level ``plant`` (``"linear"``, the identified
model, or ``"nonlinear"``, the physical table) is every cell's, unless the
grid has a ``plant`` axis, whose base value it is; a cell then records its
``"plant"`` like any varied parameter. ``plant.NAME`` is a parameter of
either model (``plant.b_u`` of the linear plant, ``plant.tau_v`` of the
nonlinear one). A cell whose plant model lacks one of its parameters drops
it when it is at its base value (a run of the nonlinear plant gets no
``b_u``); any other value is an error at load time, naming the parameter,
the value, the plant model and the sub-grid.

Every mistake is a :class:`StudyError` of one line that names the key, the
value and what was expected, raised before any run starts. Ranges are the
FMUs' business: a value an FMU refuses becomes a failed run with the FMU's
message.
"""

from __future__ import annotations

import itertools
import json
import math
import re
import tomllib
from pathlib import Path

from controller_fmu.parameters import DEFAULT_PARAMETERS as CONTROLLER_DEFAULTS
from cosim.errors import StudyError
from cosim.host.engines import ENGINES
from cosim.paper.disturbance import UNIFORM
from cosim.paper.scenarios import SCENARIOS
from fmu_build.catalogue import BUILDS, PLANT_MODELS
from plant_fmu.parameters import PLANT_DEFAULTS

from .metrics import METRICS
from .study import (DERIVED, DISTURBANCE_AXIS, NAMED_AXES, PLANT_AXIS, Study, SubGrid,
                    check_plant_model, disturbance_from, scenario_cases)

__all__ = ["load_study", "study_from_dict", "short_form", "parse_value", "StudyError"]

# Every plant parameter of either model, with its default (the linear plant's where both
# have a name: those shared names have the same default); it types the values.
_PLANT_NAMES = {name: value for model in reversed(PLANT_MODELS)
                for name, value in PLANT_DEFAULTS[model].items()}
_DEFAULTS = {"plant": _PLANT_NAMES, "controller": CONTROLLER_DEFAULTS}
# Chosen by the study itself, not by a grid: the seeds axis, the methods, the schedule.
_OWNED = {"plant.seed": "the noise seed is the study's seeds axis (key seeds)",
          "controller.method": "the law is chosen by the study's methods",
          "controller.T_y": "the measurement period is the scenario's schedule"}
_KEYS = ("name", "description", "scenario", "methods", "seeds", "first_seed", "metrics",
         "engine", "build", "plant", "disturbance", "confidence", "set", "grid", "extends")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


# -- parameters and values ---------------------------------------------------------------------

def _default(name, where):
    """The default of a study parameter (its type decides what values it takes)."""
    if name in DERIVED:
        return DERIVED[name]
    if name == PLANT_AXIS:
        return "linear"
    if name == DISTURBANCE_AXIS:
        return UNIFORM.distribution
    if name in _OWNED:
        raise StudyError(f"{where}: {name} cannot be varied: {_OWNED[name]}")
    role, dot, bare = name.partition(".")
    if role not in _DEFAULTS or not dot or not bare:
        owners = [r for r in _DEFAULTS if name in _DEFAULTS[r]]
        hint = f" (write {owners[0]}.{name})" if len(owners) == 1 else ""
        raise StudyError(f"{where}: parameter {name!r} must be plant.NAME or "
                         f"controller.NAME{hint}")
    if bare not in _DEFAULTS[role]:
        other = "controller" if role == "plant" else "plant"
        if bare in _DEFAULTS[other] or f"{other}.{bare}" in DERIVED:
            raise StudyError(f"{where}: the {role} has no parameter {bare!r}: it is a "
                             f"parameter of the {other} FMU ({other}.{bare})")
        close = [n for n in _DEFAULTS[role] if n.lower().startswith(bare[:3].lower())]
        hint = f"; similar: {', '.join(close[:5])}" if close else ""
        raise StudyError(f"{where}: the {role} has no parameter {bare!r}{hint}")
    return _DEFAULTS[role][bare]


def _kind(default, name=PLANT_AXIS):
    if isinstance(default, str):
        what = "a plant model" if name == PLANT_AXIS else "a distribution"
        return f"{what}, one of {', '.join(NAMED_AXES[name])}"
    if isinstance(default, bool):
        return "true or false"
    if isinstance(default, int):
        return "an integer"
    return "a number"


def _typed(name, value, default, where):
    """``value`` as the parameter's type, or StudyError naming what was expected."""
    if isinstance(default, str):        # a named axis: a plant model's or a distribution's name
        if not isinstance(value, str) or value not in NAMED_AXES[name]:
            raise StudyError(f"{where}: {name} = {value!r}: expected {_kind(default, name)}")
        return value
    ok = (isinstance(value, bool) if isinstance(default, bool) else
          isinstance(value, int) and not isinstance(value, bool) if isinstance(default, int)
          else isinstance(value, (int, float)) and not isinstance(value, bool))
    if not ok:
        raise StudyError(f"{where}: {name} = {value!r}: expected {_kind(default)}")
    if isinstance(default, float):
        value = float(value)
        if not math.isfinite(value):
            raise StudyError(f"{where}: {name} = {value!r}: expected a finite number")
    return value


def parse_value(name, text, where="--param"):
    """A parameter value from command-line text, typed as the parameter's default.

    Parameters
    ----------
    name : str
        ``plant.NAME``, ``controller.NAME``, a derived name or ``plant`` (the
        plant model).
    text : str
        E.g. ``"-1.5e5"``, ``"true"``, ``"2"``, ``"nonlinear"``.
    where : str
        What to name in an error (the option).

    Returns
    -------
    bool, int, float or str
    """
    default = _default(name, where)
    low = text.strip().lower()
    if isinstance(default, str):
        return _typed(name, text.strip(), default, where)
    if isinstance(default, bool):
        if low in ("true", "1", "yes", "on"):
            return True
        if low in ("false", "0", "no", "off"):
            return False
    else:
        try:
            return _typed(name, int(low) if isinstance(default, int) else float(low),
                          default, where)
        except ValueError:
            pass
    raise StudyError(f"{where}: {name} = {text!r}: expected {_kind(default, name)}")


# -- building a study --------------------------------------------------------------------------

def _scenario_methods(scenario, methods, where):
    if scenario not in SCENARIOS:
        raise StudyError(f"{where}: unknown scenario {scenario!r}; scenarios: "
                         f"{', '.join(SCENARIOS)}")
    cases = scenario_cases(SCENARIOS[scenario])
    if isinstance(methods, str):
        methods = [methods]
    if not isinstance(methods, (list, tuple)) or not methods:
        raise StudyError(f"{where}: methods must be a non-empty list of case keys of scenario "
                         f"{scenario!r}: {', '.join(cases)}")
    for method in methods:
        if method not in cases:
            raise StudyError(f"{where}: unknown method {method!r} of scenario {scenario!r}; "
                             f"its methods: {', '.join(cases)}")
        if cases[method].controller is None:
            raise StudyError(f"{where}: method {method!r} of scenario {scenario!r} is open "
                             f"loop (no controller); a study needs closed-loop methods")
    if len(set(methods)) != len(methods):
        raise StudyError(f"{where}: methods {list(methods)} name a method twice")
    return tuple(methods)


def _base_values(scenario, methods, settings, name, plant="linear", distribution="uniform"):
    """The value ``name`` has in each method's runs without a grid, or None if they differ.

    ``plant`` is the study-level plant model: the base value of the ``plant``
    axis, and the model whose default a plant parameter has first;
    ``distribution`` the study-level distribution, the base of a
    ``disturbance`` axis.
    """
    if name == PLANT_AXIS:
        return plant
    if name == DISTURBANCE_AXIS:
        return distribution
    cases = scenario_cases(SCENARIOS[scenario])
    values = set()
    for method in methods:
        params = {"plant": dict(cases[method].plant), "controller": dict(cases[method].controller)}
        if name in DERIVED:
            values.add(settings.get(name, DERIVED[name]))
            continue
        role, bare = name.split(".", 1)
        default = (PLANT_DEFAULTS[plant].get(bare, _PLANT_NAMES[bare]) if role == "plant"
                   else _DEFAULTS[role][bare])
        values.add(settings.get(name, params[role].get(bare, default)))
    return values.pop() if len(values) == 1 else None


def _axis(name, spec, base, where):
    """The values of one grid axis: a list, or ``{scale = [...]}`` (factors of the base)."""
    default = _default(name, where)
    if isinstance(spec, dict):
        unknown = set(spec) - {"values", "scale"}
        if unknown or len(spec) != 1:
            raise StudyError(f"{where}: {name} = {spec!r}: expected a list of values, "
                             f"{{values = [...]}} or {{scale = [...]}}")
        (form, values), = spec.items()
    else:
        form, values = "values", spec
    if not isinstance(values, list):
        raise StudyError(f"{where}: {name} = {values!r}: expected a list of values")
    if not values:
        raise StudyError(f"{where}: {name} has no values: the grid would be empty")
    if form == "scale":
        if isinstance(default, (bool, int)) or not isinstance(base, float):
            raise StudyError(f"{where}: {name} = {{scale = ...}} needs a real parameter with "
                             f"one base value for all methods")
        values = [base * _typed(f"{name} scale", f, 1.0, where) for f in values]
    values = [_typed(name, v, default, where) for v in values]
    if len(set(values)) != len(values):
        raise StudyError(f"{where}: {name} = {values!r} repeats a value")
    return values


def study_from_dict(data, where="study"):
    """A :class:`Study` from the parsed contents of a study file.

    Parameters
    ----------
    data : dict
        The TOML's top-level table (see the module docs).
    where : str
        What to name in an error message (the file).

    Returns
    -------
    Study

    Raises
    ------
    StudyError
        Any mistake, in one line.
    """
    unknown = [k for k in data if k not in _KEYS]
    if unknown:
        raise StudyError(f"{where}: unknown key {unknown[0]!r}; a study has: {', '.join(_KEYS)}")
    for key in ("name", "scenario", "methods"):
        if key not in data:
            raise StudyError(f"{where}: the key {key!r} is missing")
    name = data["name"]
    if not isinstance(name, str) or not _NAME.match(name):
        raise StudyError(f"{where}: name = {name!r}: expected letters, digits, '.', '_' or '-' "
                         f"(it names the results folder)")
    scenario = data["scenario"]
    if not isinstance(scenario, str):
        raise StudyError(f"{where}: scenario = {scenario!r}: expected a scenario name")
    methods = _scenario_methods(scenario, data["methods"], where)
    seeds = _seeds(data.get("seeds", 10), data.get("first_seed", 1), where)
    metrics = data.get("metrics", list(METRICS))
    if isinstance(metrics, str):
        metrics = [metrics]
    if not isinstance(metrics, list) or not metrics:
        raise StudyError(f"{where}: metrics must be a non-empty list of: {', '.join(METRICS)}")
    for metric in metrics:
        if metric not in METRICS:
            raise StudyError(f"{where}: unknown metric {metric!r}; metrics: {', '.join(METRICS)}")
    engine = data.get("engine", "c")
    if engine not in ENGINES:
        raise StudyError(f"{where}: engine = {engine!r}: expected one of {', '.join(ENGINES)}")
    build = data.get("build") or ("native" if engine == "c" else "python")
    if build not in BUILDS:
        raise StudyError(f"{where}: build = {build!r}: expected one of {', '.join(BUILDS)}")
    if engine == "c" and build != "native":
        raise StudyError(f"{where}: build = {build!r}: the engine c steps the native FMUs; "
                         f"for the {build} build give engine = \"fmu\"")
    plant = check_plant_model(data.get("plant", "linear"), where)
    disturbance = disturbance_from(data.get("disturbance", UNIFORM.distribution), where)
    confidence = data.get("confidence", 0.95)
    if (isinstance(confidence, bool) or not isinstance(confidence, (int, float))
            or not 0 < confidence < 1):
        raise StudyError(f"{where}: confidence = {confidence!r}: expected a number between 0 "
                         f"and 1 (e.g. 0.95)")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise StudyError(f"{where}: description must be text")
    settings = data.get("set", {})
    if not isinstance(settings, dict):
        raise StudyError(f"{where}: set must be a table of parameter = value")
    if PLANT_AXIS in settings:
        raise StudyError(f"{where}: set: plant is the plant model: give it as the study's key "
                         f"plant = {settings[PLANT_AXIS]!r} (or a grid axis), not in [set]")
    settings = {n: _typed(n, v, _default(n, f"{where}: set"), f"{where}: set")
                for n, v in settings.items()}
    grids = data.get("grid")
    if isinstance(grids, dict):
        grids = [grids]
    if not grids or not isinstance(grids, list) or not all(isinstance(g, dict) for g in grids):
        raise StudyError(f"{where}: the grid is empty: give at least one [[grid]] table with a "
                         f"parameter and its values")
    axes = []
    for i, grid in enumerate(grids):
        at = f"{where}: grid[{i}]" if len(grids) > 1 else f"{where}: grid"
        if not grid:
            raise StudyError(f"{at} is empty: give a parameter and its values")
        axes.append({})
        for pname, spec in grid.items():
            _default(pname, at)                          # the name first, then the values
            if pname in settings:
                raise StudyError(f"{at}: {pname} is also fixed by [set]; keep one of the two")
            base = _base_values(scenario, methods, settings, pname, plant,
                                disturbance.distribution)
            axes[-1][pname] = _axis(pname, spec, base, at)
    return _assemble(name, scenario, methods, seeds, tuple(metrics), engine, build,
                     float(confidence), settings, axes, description, plant, where, disturbance)


def _assemble(name, scenario, methods, seeds, metrics, engine, build, confidence, settings,
              axes, description="", plant="linear", where="study", disturbance=UNIFORM):
    parameters = []
    for axis in axes:
        parameters += [p for p in axis if p not in parameters]
    base = {p: _base_values(scenario, methods, settings, p, plant, disturbance.distribution)
            for p in parameters}
    cells, index, subgrids = [], {}, []
    for axis in axes:
        members = []
        for combo in itertools.product(*axis.values()):
            cell = {**base, **dict(zip(axis, combo))}
            key = json.dumps(cell, sort_keys=True)
            if key not in index:
                index[key] = len(cells)
                cells.append(cell)
            members.append(index[key])
        subgrids.append(SubGrid(tuple(axis), tuple(members)))
    study = Study(name=name, scenario=scenario, methods=methods, parameters=tuple(parameters),
                  cells=tuple(cells), seeds=seeds, metrics=metrics, engine=engine,
                  build=None if engine == "inprocess" else build, plant=plant,
                  confidence=confidence, disturbance=disturbance, settings=settings,
                  subgrids=tuple(subgrids), base=base, description=description)
    return study.validate(where)


def _seeds(seeds, first, where):
    if isinstance(first, bool) or not isinstance(first, int) or first < 0:
        raise StudyError(f"{where}: first_seed = {first!r}: expected an integer >= 0")
    if isinstance(seeds, list):
        if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                                for s in seeds):
            raise StudyError(f"{where}: seeds = {seeds!r}: expected a count or a non-empty list "
                             f"of integers >= 0")
        if len(set(seeds)) != len(seeds):
            raise StudyError(f"{where}: seeds = {seeds!r} repeats a seed")
        return tuple(seeds)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise StudyError(f"{where}: seeds = {seeds!r}: expected a number of seeds >= 1 (or a "
                         f"list of seeds)")
    return tuple(range(first, first + seeds))


def load_study(path, disturbance=None):
    """Read and validate a study file.

    Parameters
    ----------
    path : path-like
        A TOML file (see the module docs). ``extends = "other.toml"`` (relative
        to the file) takes every key of that file first; this file's keys
        replace them (``name`` must be its own).
    disturbance : str, optional
        A distribution that replaces the file's (``cosim sweep
        --disturbance``; its ranges stay the file's), before the checks.

    Returns
    -------
    Study

    Raises
    ------
    StudyError
        Unreadable file, bad TOML or any mistake in the definition.
    """
    path = Path(path)
    data = _read_toml(path, path.name)
    chain = [path.resolve()]
    while "extends" in data:
        parent = data.pop("extends")
        if not isinstance(parent, str):
            raise StudyError(f"{path.name}: extends = {parent!r}: expected a file name")
        parent_path = (chain[-1].parent / parent).resolve()
        if parent_path in chain:
            raise StudyError(f"{path.name}: extends {parent!r} in a loop")
        chain.append(parent_path)
        data = {**_read_toml(parent_path, f"{path.name}: extends {parent!r}"), **data}
    if disturbance is not None:
        given = data.get("disturbance", {})
        data["disturbance"] = ({**given, "distribution": disturbance} if isinstance(given, dict)
                               else disturbance)
    return study_from_dict(data, path.name)


def _read_toml(path, where):
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise StudyError(f"{where}: no study file at {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{where}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise StudyError(f"{where}: cannot read {path}: {exc.strerror or exc}") from None


def short_form(name, scenario, methods, params, seeds=10, first_seed=1, metrics=None,
               settings=(), engine="c", build=None, plant="linear",
               disturbance="uniform"):
    """A study from the command line's short form (``cosim sweep --scenario ... --param ...``).

    Parameters
    ----------
    name : str
        The study's name.
    scenario : str
    methods : str
        Comma-separated case keys, e.g. ``"proposed,conventional"``.
    params : list of str
        ``["NAME=V1,V2,...", ...]``: one sub-grid, the product of these axes
        (``plant=linear,nonlinear`` makes the plant model an axis).
    seeds, first_seed : int
    metrics : str, optional
        Comma-separated metric names (default: all).
    settings : list of str
        ``["NAME=VALUE", ...]`` fixed in every cell.
    engine : str
    build : str, optional
        Default: ``native`` for the engine ``c``, else ``python``.
    plant : {"linear", "nonlinear"}
        The study-level plant model.
    disturbance : {"uniform", "fixed"}
        The study-level distribution of the impulse.

    Returns
    -------
    Study
    """
    grid = {}
    for item in params:
        pname, eq, text = item.partition("=")
        pname = pname.strip()
        if not eq or not pname:
            raise StudyError(f"--param {item}: expected NAME=V1,V2,...")
        texts = [t for t in text.split(",") if t.strip()]
        if not texts:
            raise StudyError(f"--param {pname}: no values: the grid would be empty")
        if pname in grid:
            raise StudyError(f"--param {pname} is given twice")
        grid[pname] = [parse_value(pname, t) for t in texts]
    fixed = {}
    for item in settings:
        sname, eq, text = item.partition("=")
        if not eq:
            raise StudyError(f"--set {item}: expected NAME=VALUE")
        fixed[sname.strip()] = parse_value(sname.strip(), text, "--set")
    data = {"name": name, "scenario": scenario,
            "methods": [m.strip() for m in methods.split(",") if m.strip()],
            "seeds": seeds, "first_seed": first_seed, "engine": engine, "build": build,
            "plant": plant, "disturbance": disturbance, "set": fixed,
            "grid": [grid] if grid else []}
    if metrics:
        data["metrics"] = [m.strip() for m in metrics.split(",") if m.strip()]
    return study_from_dict(data, "command line")
