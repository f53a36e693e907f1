"""A study: a base scenario, its methods, a grid of parameter values, seeds and metrics.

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
from dataclasses import dataclass, field, replace
from pathlib import Path

from controller_fmu.parameters import DEFAULT_PARAMETERS as CONTROLLER_DEFAULTS
from cosim.errors import StudyError
from cosim.host.engines import ENGINES
from cosim.paper.disturbance import DISTRIBUTIONS, UNIFORM, Disturbance, DisturbanceError
from cosim.paper.runner import check_run
from cosim.paper.scenarios import SCENARIOS
from fmu_build.catalogue import BUILDS, PLANT_MODELS
from plant_fmu.parameters import PLANT_DEFAULTS

from .metrics import METRICS

__all__ = ["Study", "SubGrid", "StudyError", "DERIVED", "ENGINES", "BUILDS",
           "PLANT_AXIS", "DISTURBANCE_AXIS", "load_study", "study_from_dict", "short_form",
           "parse_value", "SIGMAS"]

#: Parameters that are not an FMU's own but set several of them.
DERIVED = {"plant.noise_scale": 1.0}
#: The plant's sensor noise standard deviations, which ``plant.noise_scale`` multiplies.
SIGMAS = ("sigma_z", "sigma_dz", "sigma_p_a", "sigma_p_b")
#: The grid axis (and study key) that chooses the plant model, one of PLANT_MODELS.
PLANT_AXIS = "plant"
#: The grid axis (and study key) that chooses the disturbance, one of DISTRIBUTIONS.
DISTURBANCE_AXIS = "disturbance"
#: The axes whose values are names, with the names they take.
_NAMED_AXES = {PLANT_AXIS: PLANT_MODELS, DISTURBANCE_AXIS: DISTRIBUTIONS}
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
_DISTURBANCE_KEYS = ("distribution", "impulse_spread", "impulse_window")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


@dataclass(frozen=True)
class SubGrid:
    """One sub-grid of a study: the parameters it varies and the cells it spans.

    Attributes
    ----------
    parameters : tuple of str
        The parameters this sub-grid varies (its own axes).
    cells : tuple of int
        Indices into :attr:`Study.cells`, in the product's order.
    """

    parameters: tuple
    cells: tuple


@dataclass(frozen=True)
class Study:
    """A study definition, validated (see the module docs).

    Attributes
    ----------
    name : str
        Folder name of its results (``out/studies/NAME/``) and key in the store.
    scenario : str
        The base scenario (a key of :data:`cosim.paper.scenarios.SCENARIOS`).
    methods : tuple of str
        Case keys of the base scenario, e.g. ``("proposed", "conventional")``.
    parameters : tuple of str
        The varied parameters, in grid order (``plant.b_u``, ``plant.noise_scale``, ...).
    cells : tuple of dict
        The grid points: ``{parameter: value}`` with every varied parameter
        (None: each method keeps its own base value); index = cell.
    seeds : tuple of int
        Plant noise seeds; every method runs every seed in every cell.
    metrics : tuple of str
        A subset of :data:`cosim.studies.metrics.METRICS`.
    engine : {"c", "fmu", "inprocess"}
        ``c`` (the default): the master's loop in C over the native FMUs
        (:mod:`cosim.host.native_loop`); ``fmu``: the FMUs through fmpy, the
        loop in Python; ``inprocess``: the Python cores.
    build : {"python", "native"} or None
        The FMUs' build (None in process), of every plant model and the
        controller; always ``native`` for the engine ``c``.
    plant : {"linear", "nonlinear"}
        The study-level plant model: every cell's, or the base value of a
        ``plant`` grid axis (see :meth:`plant_model`).
    confidence : float
        Level of the summaries' confidence intervals (default 0.95).
    disturbance : cosim.paper.disturbance.Disturbance
        How each seed's impulse is drawn; its ``distribution`` is every
        cell's, or the base value of a ``disturbance`` grid axis (see
        :meth:`disturbance_of`).
    settings : dict
        ``{parameter: value}`` fixed in every cell (the file's ``[set]``).
    subgrids : tuple of SubGrid
        Which cells each sub-grid spans (for plots against one parameter).
    base : dict
        ``{parameter: base value or None}``: what a cell outside a parameter's
        sub-grid has.
    description : str
    """

    name: str
    scenario: str
    methods: tuple
    parameters: tuple
    cells: tuple
    seeds: tuple
    metrics: tuple = METRICS
    engine: str = "c"
    build: str | None = "native"
    plant: str = "linear"
    confidence: float = 0.95
    disturbance: Disturbance = UNIFORM
    settings: dict = field(default_factory=dict)
    subgrids: tuple = ()
    base: dict = field(default_factory=dict)
    description: str = ""

    @property
    def n_runs(self):
        """Number of runs: cells x methods x seeds."""
        return len(self.cells) * len(self.methods) * len(self.seeds)

    def case(self, method):
        """The base scenario's :class:`~cosim.paper.scenarios.Case` of ``method``."""
        return _cases(SCENARIOS[self.scenario])[method]

    def plant_model(self, cell):
        """The plant model of cell ``cell``: its ``plant`` axis value, else :attr:`plant`.

        Parameters
        ----------
        cell : int
            Index into :attr:`cells`.

        Returns
        -------
        str
            One of :data:`fmu_build.catalogue.PLANT_MODELS`.
        """
        return self.cells[cell].get(PLANT_AXIS) or self.plant

    def disturbance_of(self, cell):
        """The disturbance of cell ``cell``: its ``disturbance`` axis value, else the study's.

        Parameters
        ----------
        cell : int
            Index into :attr:`cells`.

        Returns
        -------
        cosim.paper.disturbance.Disturbance
        """
        name = self.cells[cell].get(DISTURBANCE_AXIS)
        return replace(self.disturbance, distribution=name) if name else self.disturbance

    @property
    def plant_models(self):
        """The plant models the cells use, in the order of ``PLANT_MODELS``."""
        used = {self.plant_model(i) for i in range(len(self.cells))}
        return tuple(m for m in PLANT_MODELS if m in used)

    def with_disturbance(self, name, where=None):
        """This study with another study-level distribution (``cosim sweep --disturbance``).

        Parameters
        ----------
        name : str
            One of :data:`cosim.paper.disturbance.DISTRIBUTIONS`.
        where : str, optional
            What to name in an error (default ``"--disturbance NAME"``).

        Returns
        -------
        Study

        Raises
        ------
        StudyError
            An unknown distribution, or a study whose grid has a
            ``disturbance`` axis.
        """
        where = where or f"--disturbance {name}"
        if DISTURBANCE_AXIS in self.parameters:
            raise StudyError(f"{where}: the study's grid has a disturbance axis, which chooses "
                             f"each cell's distribution")
        study = replace(self, disturbance=_disturbance({"distribution": name}, where,
                                                       self.disturbance))
        _check_runs(study, where)
        return study

    def with_plant(self, model, where=None):
        """This study with another study-level plant model (``cosim sweep --plant``).

        Parameters
        ----------
        model : str
            One of :data:`fmu_build.catalogue.PLANT_MODELS`.
        where : str, optional
            What to name in an error (default ``"--plant MODEL"``).

        Returns
        -------
        Study

        Raises
        ------
        StudyError
            An unknown model, a study whose grid has a ``plant`` axis, or a
            cell parameter off its base value that ``model`` lacks.
        """
        where = where or f"--plant {model}"
        if PLANT_AXIS in self.parameters:
            raise StudyError(f"{where}: the study's grid has a plant axis, which chooses each "
                             f"cell's plant model")
        study = replace(self, plant=_plant_key(model, where))
        _check_plants(study, where)
        _check_runs(study, where)
        return study

    def run_parameters(self, cell, method, seed):
        """The plant's and the controller's parameters of one run.

        Parameters
        ----------
        cell : int
            Index into :attr:`cells`.
        method : str
            One of :attr:`methods`.
        seed : int
            The plant's noise seed.

        Returns
        -------
        plant, controller : dict
            FMU parameters by name: the case's, then :attr:`settings`, then the
            cell's values (derived ones turned into the FMU's own); the plant's
            are those of the cell's plant model (:meth:`plant_model`). With a
            random disturbance (:meth:`disturbance_of`), ``impulse`` and
            ``impulse_time`` are this seed's draw around those values; with
            ``"fixed"`` they are left as they are (so a fixed study's runs are
            the runs of a study before distributions, ids included).
        """
        plant, controller = self._fixed_parameters(cell, method, seed)
        disturbance = self.disturbance_of(cell)
        if disturbance.random:
            impulse, time = _impulse_of(plant, self.plant_model(cell))
            plant["impulse"], plant["impulse_time"] = disturbance.draw(
                seed, impulse, time, self.case(method).schedule.T_y)
        return plant, controller

    def _fixed_parameters(self, cell, method, seed):
        """:meth:`run_parameters` before the disturbance's draw."""
        case = self.case(method)
        model = self.plant_model(cell)
        params = {"plant": dict(case.plant), "controller": dict(case.controller)}
        _apply(params, self.settings, model)
        _apply(params, self.cells[cell], model)
        # The other model's parameters, at their base values (load time checked that):
        # this plant has no such parameter, so they mean nothing to it.
        known = PLANT_DEFAULTS[model]
        plant = {name: value for name, value in params["plant"].items() if name in known}
        plant["seed"] = int(seed)
        return plant, params["controller"]

    def definition(self):
        """The study as plain JSON-able data (recorded in the store)."""
        return {"name": self.name, "scenario": self.scenario, "methods": list(self.methods),
                "parameters": list(self.parameters), "cells": [dict(c) for c in self.cells],
                "seeds": list(self.seeds), "metrics": list(self.metrics),
                "engine": self.engine, "build": self.build, "plant": self.plant,
                "disturbance": self.disturbance.as_dict(), "confidence": self.confidence,
                "settings": dict(self.settings), "description": self.description,
                "subgrids": [{"parameters": list(g.parameters), "cells": list(g.cells)}
                             for g in self.subgrids]}


def _apply(params, values, model="linear"):
    scale = None
    for name, value in values.items():
        if value is None or name in _NAMED_AXES:
            continue                    # the method keeps its own base value; not a parameter
        if name == "plant.noise_scale":
            scale = value
            continue
        role, bare = name.split(".", 1)
        params[role][bare] = value
    if scale is not None:
        plant = params["plant"]
        for sigma in SIGMAS:
            plant[sigma] = plant.get(sigma, PLANT_DEFAULTS[model][sigma]) * scale


def _cases(scenario):
    return {case.key: case for case in scenario.cases}


def _impulse_of(plant, model):
    """A run's fixed impulse [N s] and time [s]: its parameters', else the model's defaults."""
    defaults = PLANT_DEFAULTS[model]
    return (float(plant.get("impulse", defaults["impulse"])),
            float(plant.get("impulse_time", defaults["impulse_time"])))


# -- the disturbance ---------------------------------------------------------------------------

def _disturbance(spec, where, base=UNIFORM):
    """The study's :class:`Disturbance` from ``disturbance = NAME`` or its table."""
    if isinstance(spec, str):
        spec = {"distribution": spec}
    if not isinstance(spec, dict):
        raise StudyError(f"{where}: disturbance = {spec!r}: expected a distribution "
                         f"({', '.join(DISTRIBUTIONS)}) or a table with "
                         f"{', '.join(_DISTURBANCE_KEYS)}")
    unknown = [k for k in spec if k not in _DISTURBANCE_KEYS]
    if unknown:
        raise StudyError(f"{where}: disturbance: unknown key {unknown[0]!r}; it has: "
                         f"{', '.join(_DISTURBANCE_KEYS)}")
    try:
        return replace(base, **spec)
    except DisturbanceError as exc:
        raise StudyError(f"{where}: {exc}") from None


def _check_runs(study, where):
    """What every run's parameters must satisfy together, before any run starts.

    The impulse time's range lies within each method's run, and the nonlinear
    plant's valve lag fits in its transport delay. Checked on the runs of the
    first seed per cell and method (the ranges do not depend on the seed).
    """
    seed = study.seeds[0]
    for index in range(len(study.cells)):
        disturbance = study.disturbance_of(index)
        model = study.plant_model(index)
        at = f"{where}: cell {index}" if len(study.cells) > 1 else where
        for method in study.methods:
            plant, _ = study._fixed_parameters(index, method, seed)
            try:
                check_run({**PLANT_DEFAULTS[model], **plant}, study.case(method).schedule,
                          disturbance, model)
            except ValueError as exc:
                raise StudyError(f"{at} ({method}): {exc}") from None


# -- the plant model ---------------------------------------------------------------------------

def _plant_key(model, where):
    """The study-level ``plant``: a plant model's name, or StudyError naming the allowed ones."""
    if not isinstance(model, str) or model not in PLANT_MODELS:
        raise StudyError(f"{where}: plant = {model!r}: expected a plant model, one of "
                         f"{', '.join(PLANT_MODELS)}")
    return model


def _lacks(name, model):
    """Why ``name`` cannot be set on the ``model`` plant, or "" when it can."""
    role, _, bare = name.partition(".")
    if role != "plant" or not bare or name in DERIVED or bare in PLANT_DEFAULTS[model]:
        return ""
    owners = [m for m in PLANT_MODELS if bare in PLANT_DEFAULTS[m]]
    return (f"is a parameter of the {' and '.join(owners)} plant only; the {model} plant has "
            f"no {bare}")


def _check_plants(study, where):
    """Every plant parameter a run would get belongs to its cell's plant model.

    A cell's parameter that its plant model lacks is fine at its base value
    (:meth:`Study.run_parameters` drops it); a value of ``[set]`` or of the
    scenario's cases is every cell's, so a model that lacks it cannot run.
    """
    used = study.plant_models
    for method in study.methods:
        for bare, value in study.case(method).plant.items():
            for model in used:
                why = _lacks(f"plant.{bare}", model)
                if why:
                    raise StudyError(f"{where}: scenario {study.scenario!r}, method {method!r} "
                                     f"sets plant.{bare} = {value!r}, which {why}")
    for name, value in study.settings.items():
        for model in used:
            why = _lacks(name, model)
            if why:
                raise StudyError(f"{where}: set: {name} = {value!r} {why} (vary it in a "
                                 f"sub-grid of that plant instead)")
    grids = study.subgrids
    for i, grid in enumerate(grids):
        at = f"{where}: grid[{i}]" if len(grids) > 1 else f"{where}: grid"
        for index in grid.cells:
            model = study.plant_model(index)
            for name, value in study.cells[index].items():
                if value is None or value == study.base.get(name):
                    continue            # the base value: dropped for a plant that lacks it
                why = _lacks(name, model)
                if why:
                    raise StudyError(f"{at}: {name} = {value!r} {why}")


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
        return f"{what}, one of {', '.join(_NAMED_AXES[name])}"
    if isinstance(default, bool):
        return "true or false"
    if isinstance(default, int):
        return "an integer"
    return "a number"


def _typed(name, value, default, where):
    """``value`` as the parameter's type, or StudyError naming what was expected."""
    if isinstance(default, str):        # a named axis: a plant model's or a distribution's name
        if not isinstance(value, str) or value not in _NAMED_AXES[name]:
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
    cases = _cases(SCENARIOS[scenario])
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
    cases = _cases(SCENARIOS[scenario])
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
    plant = _plant_key(data.get("plant", "linear"), where)
    disturbance = _disturbance(data.get("disturbance", UNIFORM.distribution), where)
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
    _check_plants(study, where)
    _check_runs(study, where)
    return study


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
