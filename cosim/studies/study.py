"""The Study type: a validated study, its cells, and the parameters of each of its runs.

A study is a base scenario, its methods, a grid of parameter values (the
cells), seeds and metrics; :mod:`cosim.studies.study_file` reads one from a
study file, a dict or the command line's short form (``docs/studies.md``
describes the keys). The cells are the union of the sub-grids' points; every
cell's ``params`` holds every varied parameter, at its base value where its
sub-grid does not vary it (None when the methods' base values differ: then
each method keeps its own).

Parameter names are ``plant.NAME`` or ``controller.NAME`` (the FMUs'
parameters), plus the derived ``plant.noise_scale``, which multiplies every
sensor noise standard deviation ``sigma_*`` of the plant. A cell's plant
model is its ``plant`` axis value, else the study's; its disturbance
likewise (the ``disturbance`` axis). A cell whose plant model lacks one of
its parameters drops it when it is at its base value; any other value is a
:class:`StudyError` (:meth:`Study.validate`), raised before any run starts.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from cosim.errors import StudyError
from cosim.paper.disturbance import DISTRIBUTIONS, UNIFORM, Disturbance, DisturbanceError
from cosim.paper.runner import check_run
from cosim.paper.scenarios import SCENARIOS
from fmu_build.catalogue import PLANT_MODELS
from plant_fmu.parameters import PLANT_DEFAULTS

from .metrics import METRICS

__all__ = ["Study", "SubGrid", "StudyError", "DERIVED", "SIGMAS", "PLANT_AXIS",
           "DISTURBANCE_AXIS", "NAMED_AXES", "scenario_cases", "disturbance_from",
           "check_plant_model"]

#: Parameters that are not an FMU's own but set several of them.
DERIVED = {"plant.noise_scale": 1.0}
#: The plant's sensor noise standard deviations, which ``plant.noise_scale`` multiplies.
SIGMAS = ("sigma_z", "sigma_dz", "sigma_p_a", "sigma_p_b")
#: The grid axis (and study key) that chooses the plant model, one of PLANT_MODELS.
PLANT_AXIS = "plant"
#: The grid axis (and study key) that chooses the disturbance, one of DISTRIBUTIONS.
DISTURBANCE_AXIS = "disturbance"
#: The axes whose values are names, with the names they take.
NAMED_AXES = {PLANT_AXIS: PLANT_MODELS, DISTURBANCE_AXIS: DISTRIBUTIONS}
_DISTURBANCE_KEYS = ("distribution", "impulse_spread", "impulse_window")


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
        return scenario_cases(SCENARIOS[self.scenario])[method]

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
        study = replace(self, disturbance=disturbance_from({"distribution": name}, where,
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
        study = replace(self, plant=check_plant_model(model, where))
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

    def validate(self, where="study"):
        """Refuse a study whose runs could not start, before any run starts.

        Every plant parameter a run gets belongs to its cell's plant model,
        and every run's parameters satisfy what they must together (the
        impulse time within the run, the nonlinear plant's valve lag within
        its delay).

        Parameters
        ----------
        where : str
            What to name in an error (the file, or the option).

        Returns
        -------
        Study
            This study.

        Raises
        ------
        StudyError
            The first such mistake, in one line.
        """
        _check_plants(self, where)
        _check_runs(self, where)
        return self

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
        if value is None or name in NAMED_AXES:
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


def scenario_cases(scenario):
    """``{case key: Case}`` of a scenario."""
    return {case.key: case for case in scenario.cases}


def _impulse_of(plant, model):
    """A run's fixed impulse [N s] and time [s]: its parameters', else the model's defaults."""
    defaults = PLANT_DEFAULTS[model]
    return (float(plant.get("impulse", defaults["impulse"])),
            float(plant.get("impulse_time", defaults["impulse_time"])))


# -- the disturbance ---------------------------------------------------------------------------

def disturbance_from(spec, where, base=UNIFORM):
    """The study's :class:`Disturbance` from ``disturbance = NAME`` or its table.

    Parameters
    ----------
    spec : str or dict
        A distribution's name, or a table of :class:`Disturbance` fields
        (``distribution``, ``impulse_spread``, ``impulse_window``).
    where : str
        What to name in an error.
    base : Disturbance
        What the table's missing fields keep.

    Raises
    ------
    StudyError
        An unknown key or a value the disturbance refuses.
    """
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

def check_plant_model(model, where):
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
