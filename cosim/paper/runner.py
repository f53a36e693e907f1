"""Run scenarios: every case and repetition, CSV files, figures, metrics.

A scenario's outputs are written into a hidden ``.<name>.partial`` folder and
moved to ``<out>/<name>/`` only when everything succeeded, so a failed or
interrupted run never leaves files that look like a complete result, nor
touches the previous result. Every ``metrics.json`` holds the scenario's
provenance: seeds, engine, overrides, FMUs (path, GUID, SHA-256), every
parameter of every case, package versions and the git commit.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controller_fmu.parameters import DEFAULT_PARAMETERS as CONTROLLER_DEFAULTS
from cosim.host.engines import SCENARIO_ENGINES, make_engine
from cosim.host.errors import interrupts_deferred
from cosim.layout import METRICS
from cosim.provenance import describe_fmu, git_state, package_versions
from fmu_build.catalogue import plant_model_of
from cosim.paper.disturbance import FIXED
from fmu_support.threads import limit_blas_threads
from plant_fmu.parameters import check_valve_lag, plant_defaults

__all__ = ["RunRecord", "ScenarioResult", "run_scenario", "write_csv", "read_csv",
           "provenance", "not_applicable", "not_applicable_cases", "case_controller", "EXCLUSIVE",
           "check_output_folder", "check_run", "text_progress"]


@dataclass
class RunRecord:
    """One run of one case: its samples and where they were written."""

    case: object
    run: int
    seed: int
    data: dict
    csv: Path
    #: The plant parameters of the run (the case's, the overrides, the disturbance's draw).
    plant: dict = field(default_factory=dict)


@dataclass
class ScenarioResult:
    """All runs of a scenario, its metrics and its figures."""

    scenario: object
    runs: list
    metrics: dict
    figures: list
    folder: Path

    def of_case(self, key):
        """The runs of the case ``key``, in run order."""
        return [r for r in self.runs if r.case.key == key]


def not_applicable(scenario, overrides):
    """Overrides the scenario cannot use: controller parameters when it has no controller.

    Returns
    -------
    list of str
        ``["controller.NAME", ...]``.
    """
    if any(case.controller is not None for case in scenario.cases):
        return []
    return [f"controller.{name}" for name in (overrides or {}).get("controller", {})]


#: Controller settings a case cannot take with another of its own: ``(name, value, other,
#: other's value, why)``. The controller refuses the pair (both builds); an override of every
#: case (``--set``) skips the cases that have the other, as an open-loop scenario skips
#: every controller override, rather than fail half-way through ``run all``.
EXCLUSIVE = (("settle", True, "continuous_actuator", True,
              "settle = true has no meaning with continuous_actuator = true: the settling "
              "mode fires pulses of the three-valued valve"),)


def case_controller(case, overrides):
    """The controller parameters of a case with the overrides, and the overrides it skips.

    Parameters
    ----------
    case : Case
        A closed-loop case (``case.controller`` not None).
    overrides : dict
        ``{"plant": {...}, "controller": {...}}`` as given.

    Returns
    -------
    (dict, list of str)
        The case's own settings with every override it can take; the
        ``"controller.NAME"`` of the overrides it cannot take with its own
        settings (:data:`EXCLUSIVE`: ``settle = true`` where the case, or the
        overrides, give it a continuous actuator).
    """
    given = dict((overrides or {}).get("controller", {}))
    merged = _merge(case.controller, given)
    skipped = [name for name, value, other, other_value, _ in EXCLUSIVE
               if given.get(name) == value and merged.get(other) == other_value
               and case.controller.get(name) != value]
    return ({**case.controller, **{k: v for k, v in given.items() if k not in skipped}},
            [f"controller.{name}" for name in skipped])


def not_applicable_cases(scenario, overrides):
    """``{case key: ["controller.NAME", ...]}``: the overrides each closed-loop case skips.

    Only cases that skip one are listed (see :func:`case_controller`).
    """
    out = {}
    for case in scenario.cases:
        if case.controller is not None:
            skipped = case_controller(case, overrides)[1]
            if skipped:
                out[case.key] = skipped
    return out


def provenance(scenario, engine, fmus, seed, overrides, command=None, plant_model="linear",
               disturbance=FIXED):
    """What produces a scenario's results, as recorded in its ``metrics.json``.

    Parameters
    ----------
    scenario : Scenario
    engine : {"fmu", "inprocess"}
    fmus : FmuPair or None
    seed : int
        Base noise seed.
    overrides : dict
        ``{"plant": {...}, "controller": {...}}`` as given.
    command : str, optional
        The command line.
    plant_model : {"linear", "nonlinear"}
        The plant model in process; with FMUs, the plant FMU's model says it.
    disturbance : cosim.paper.disturbance.Disturbance
        How each run's impulse was chosen.

    Returns
    -------
    dict
        ``scenario``, ``engine``, ``plant_model``, ``seed``, ``run_seeds``,
        ``disturbance``, ``overrides``,
        ``not_applicable``, ``fmus`` (per role: path, model name, build, GUID,
        SHA-256, FMI version; the controller's ``interface`` ``"ScheduledExecution"``
        when it ran so; or ``"inprocess"``), ``build`` (``"python"``, ``"native"``,
        ``"mixed"``, or None in process), ``fmi_version`` (the FMUs' ``"2.0"`` or
        ``"3.0"``, ``"mixed"``, or None in process), ``cases`` (every parameter each FMU
        was given, and the rates; ``not_applicable``: the overrides the case
        skipped, :func:`case_controller`; with a random disturbance, ``impulses``:
        ``[[J, time], ...]`` of the run seeds, which replace those two),
        ``versions``, ``git`` and ``command``.
    """
    overrides = {"plant": dict((overrides or {}).get("plant", {})),
                 "controller": dict((overrides or {}).get("controller", {}))}
    closed = any(case.controller is not None for case in scenario.cases)
    roles = ("plant", "controller") if closed else ("plant",)
    if engine == "fmu":
        described = {role: describe_fmu(getattr(fmus, role)) for role in roles}
        if "controller" in described and getattr(fmus, "scheduled", False):
            described["controller"]["interface"] = "ScheduledExecution"
        defaults = {role: fmus.parameters(role) for role in roles}
    else:
        described = "inprocess"
        defaults = {"plant": plant_defaults(plant_model),
                    "controller": dict(CONTROLLER_DEFAULTS)}
    cases = {}
    for case in scenario.cases:
        plant = {**defaults["plant"], **case.plant, **overrides["plant"]}
        plant.pop("seed", None)                     # per run: see run_seeds
        controller, skipped = None, []
        if case.controller is not None:
            own, skipped = case_controller(case, overrides)
            controller = {**defaults["controller"], "T_y": case.schedule.T_y, **own}
        cases[case.key] = {"T_plant": case.schedule.T_plant, "T_y": case.schedule.T_y,
                           "stop_time": case.schedule.stop_time,
                           "open_loop": None if case.open_loop is None else repr(case.open_loop),
                           "plant": plant, "controller": controller,
                           "not_applicable": skipped}
        if disturbance.random and controller is not None:
            cases[case.key]["impulses"] = [
                list(disturbance.draw(seed + k, plant["impulse"], plant["impulse_time"],
                                      case.schedule.T_y)) for k in range(1, scenario.runs + 1)]
    build = fmi_version = None
    if engine == "fmu":
        builds = {d["build"] for d in described.values()}
        build = builds.pop() if len(builds) == 1 else "mixed"
        versions = {d["fmi_version"] for d in described.values()}
        fmi_version = versions.pop() if len(versions) == 1 else "mixed"
        # Any FMU with the plant's interface may be given: None when it is neither model.
        plant_model = plant_model_of(described["plant"]["model_name"])
    return {"scenario": scenario.name, "paper": scenario.paper, "engine": engine,
            "plant_model": plant_model, "build": build, "fmi_version": fmi_version,
            "seed": seed,
            "run_seeds": [seed + k for k in range(1, scenario.runs + 1)],
            "disturbance": disturbance.as_dict(),
            "overrides": overrides, "not_applicable": not_applicable(scenario, overrides),
            "fmus": described, "cases": cases, "versions": package_versions(), "git": git_state(),
            "command": command}


def write_csv(path, data):
    """Write ``{name: samples}`` as CSV with a header row, atomically."""
    path = Path(path)
    names = list(data)
    table = np.column_stack([np.asarray(data[n], dtype=float) for n in names])
    part = path.with_name(path.name + ".part")
    np.savetxt(part, table, delimiter=",", fmt="%.17g", header=",".join(names), comments="")
    os.replace(part, path)


def read_csv(path):
    """``{name: samples}`` of a CSV written by :func:`write_csv` (the same values, to the bit)."""
    with open(path, encoding="utf-8") as f:
        names = f.readline().strip().split(",")
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: table[:, k] for k, name in enumerate(names)}


def _merge(base, extra):
    return {**(base or {}), **(extra or {})}


def check_run(plant, schedule, disturbance, model, closed_loop=True, where="disturbance"):
    """Refuse, before a run starts, what its parameters cannot do together.

    Parameters
    ----------
    plant : dict
        Every plant parameter of the run, defaults included.
    schedule : Schedule
        Its rates and span.
    disturbance : cosim.paper.disturbance.Disturbance
    model : {"linear", "nonlinear"} or None
        The plant model (None: an FMU of neither model, nothing to check).
    closed_loop : bool
        Whether a controller runs (an open-loop run's impulse is not judged).
    where : str
        What names the disturbance in the message.

    Raises
    ------
    ValueError
        An impulse time outside the run (the drawn window included), or a
        valve lag longer than the transport delay that holds it.
    """
    if closed_loop:
        disturbance.check(plant["impulse"], plant["impulse_time"], schedule.T_y,
                          schedule.start_time, schedule.stop_time,
                          f"{where} {disturbance.distribution}")
    if model is not None:
        check_valve_lag(plant, model)


def check_output_folder(out, name):
    """Raise OSError now if ``out/name`` cannot receive a scenario's results.

    Checked before a run (minutes of work) rather than at the final move.
    """
    out = Path(out)
    for path in (out, out / name):
        if path.exists() and not path.is_dir():
            raise NotADirectoryError(f"cannot write the results to {out / name}: {path} is a "
                                     f"file, not a folder")
    for path in (out / name, out):
        if path.is_dir() and not os.access(path, os.W_OK | os.X_OK):
            raise PermissionError(f"cannot write the results to {out / name}: {path} is not "
                                  f"writable")


def run_scenario(scenario, out, engine="fmu", fmus=None, seed=0, overrides=None,
                 progress=None, figures=True, command=None, plant_model="linear",
                 disturbance=None):
    """Run every case and repetition of a scenario and write its outputs.

    Parameters
    ----------
    scenario : Scenario
    out : path-like
        Output folder; the results go to ``out / scenario.name``.
    engine : {"fmu", "inprocess"}
        Through the FMUs with fmpy, or on the plain-Python cores.
    fmus : FmuPair, optional
        Needed for ``engine="fmu"``.
    seed : int
        Base noise seed: run k (1-based) uses plant seed ``seed + k``.
    overrides : dict, optional
        ``{"plant": {...}, "controller": {...}}`` applied to every case.
    progress : callable, optional
        ``progress(done, total, label)`` after every run.
    figures : bool
        Draw the scenario's figures.
    command : str, optional
        The command line, recorded in the provenance.
    plant_model : {"linear", "nonlinear"}
        The plant of ``engine="inprocess"`` (with FMUs, the plant FMU is the plant).
    disturbance : cosim.paper.disturbance.Disturbance, optional
        How each run's impulse is chosen from its seed (default: the
        scenario's, the paper's fixed impulse).

    Returns
    -------
    ScenarioResult
        Its ``metrics["provenance"]`` says what produced it (:func:`provenance`).

    Raises
    ------
    OSError
        ``out / scenario.name`` cannot be written; nothing is left behind and
        the previous results there are kept.
    """
    from .claims import evaluate  # claims and figures import this module

    if engine not in SCENARIO_ENGINES:
        raise ValueError(f"engine {engine!r} is not one of {', '.join(SCENARIO_ENGINES)} (a "
                         f"scenario's runs)")
    if engine == "fmu" and fmus is None:
        raise ValueError("engine 'fmu' needs the FMUs (an FmuPair)")
    runs_on = (make_engine("fmu", fmus.plant, fmus.controller,
                           scheduled=getattr(fmus, "scheduled", False)) if engine == "fmu"
               else make_engine("inprocess", plant_model=plant_model))
    overrides = overrides or {}
    out = Path(out)
    check_output_folder(out, scenario.name)
    limit_blas_threads()
    disturbance = scenario.disturbance if disturbance is None else disturbance
    origin = provenance(scenario, engine, fmus, seed, overrides, command, plant_model,
                        disturbance)
    defaults = plant_defaults(plant_model) if engine == "inprocess" else fmus.parameters("plant")
    out.mkdir(parents=True, exist_ok=True)
    partial = out / f".{scenario.name}.partial"
    shutil.rmtree(partial, ignore_errors=True)
    final = out / scenario.name
    try:
        partial.mkdir()
        runs = []
        total = len(scenario.cases) * scenario.runs
        for case in scenario.cases:
            for k in range(1, scenario.runs + 1):
                run_seed = seed + k
                plant = _merge(case.plant, {"seed": run_seed, **overrides.get("plant", {})})
                if disturbance.random and case.controller is not None:
                    fixed = {**defaults, **plant}
                    plant["impulse"], plant["impulse_time"] = disturbance.draw(
                        run_seed, fixed["impulse"], fixed["impulse_time"], case.schedule.T_y)
                controller = (None if case.controller is None
                              else case_controller(case, overrides)[0])
                data = runs_on.run(case.schedule, plant, controller, case.open_loop)
                name = case.key if scenario.runs == 1 else f"{case.key}_run{k:02d}"
                csv = partial / f"{name}.csv"
                write_csv(csv, data)
                runs.append(RunRecord(case, k, run_seed, data, final / csv.name, plant))
                if progress is not None:
                    progress(len(runs), total, f"{case.key} run {k}")
        result = ScenarioResult(scenario, runs, {}, [], final)
        result.metrics = evaluate(result)
        result.metrics["engine"] = engine
        result.metrics["seed"] = seed
        result.metrics["provenance"] = origin
        (partial / METRICS).write_text(json.dumps(_jsonable(result.metrics), indent=2),
                                              encoding="utf-8")
        if figures:
            from .figures import draw       # matplotlib (0.6 s): not for --no-figures
            result.figures = [final / p.name for p in draw(result, partial)]
        with interrupts_deferred():        # a Ctrl-C here would leave half a swap
            _replace_folder(partial, final)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return result


def _replace_folder(new, final):
    """Put ``new`` in place of ``final``; on failure ``final`` is as it was."""
    old = final.with_name(f".{final.name}.old")
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        os.replace(final, old)
    try:
        os.replace(new, final)
    except BaseException:
        if old.exists() and not final.exists():
            os.replace(old, final)
        raise
    shutil.rmtree(old, ignore_errors=True)


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return None if math.isnan(value) else float(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def text_progress(stream=sys.stderr):
    """A tqdm progress bar on ``stream`` (runs done, runs per second, ETA).

    Returns
    -------
    callable
        ``show(done, total, label)``, to call after every run; the bar is
        made at the first call and closed when ``done == total``.
    """
    from tqdm import tqdm
    bars = []

    def show(done, total, label):
        if not bars:
            bars.append(tqdm(total=total, file=stream, unit="run", dynamic_ncols=True))
        bar = bars[0]
        bar.set_postfix_str(label, refresh=False)
        bar.update(done - bar.n)
        if done >= total:
            bar.close()
    return show
