"""Run scenarios: every case and repetition, CSV files, figures, metrics.

A scenario's outputs are written into a hidden ``.<name>.partial`` folder and
moved to ``<out>/<name>/`` only when everything succeeded, so a failed run
never leaves files that look like a complete result.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fmu_support.build import DEFAULT_OUTPUT

from .fmi import ExtractedFmu
from .inprocess import run_inprocess
from .master import run_cosim

__all__ = ["RunRecord", "ScenarioResult", "FmuPair", "run_scenario", "write_csv",
           "DEFAULT_PLANT_FMU", "DEFAULT_CONTROLLER_FMU", "ENGINES"]

DEFAULT_PLANT_FMU = DEFAULT_OUTPUT / "PneumaticIsolationTable.fmu"
DEFAULT_CONTROLLER_FMU = DEFAULT_OUTPUT / "MultirateMPCController.fmu"
ENGINES = ("fmu", "inprocess")


@dataclass
class RunRecord:
    """One run of one case: its samples and where they were written."""

    case: object
    run: int
    seed: int
    data: dict
    csv: Path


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


class FmuPair:
    """The plant and controller FMUs, extracted once for a whole set of runs.

    Parameters
    ----------
    plant, controller : path-like
        Any FMU pair with the interfaces of the brief.
    """

    def __init__(self, plant=DEFAULT_PLANT_FMU, controller=DEFAULT_CONTROLLER_FMU):
        for role, path in (("plant", plant), ("controller", controller)):
            if not Path(path).is_file():
                raise FileNotFoundError(f"no {role} FMU at {path}; build the FMUs with "
                                        f"python scripts/build_fmus.py")
        self.plant = ExtractedFmu(plant)
        self.controller = ExtractedFmu(controller)

    def close(self):
        self.plant.cleanup()
        self.controller.cleanup()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def write_csv(path, data):
    """Write ``{name: samples}`` as CSV with a header row, atomically."""
    path = Path(path)
    names = list(data)
    table = np.column_stack([np.asarray(data[n], dtype=float) for n in names])
    part = path.with_name(path.name + ".part")
    np.savetxt(part, table, delimiter=",", fmt="%.17g", header=",".join(names), comments="")
    os.replace(part, path)


def _merge(base, extra):
    return {**(base or {}), **(extra or {})}


def run_scenario(scenario, out, engine="fmu", fmus=None, seed=0, overrides=None,
                 progress=None, figures=True):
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

    Returns
    -------
    ScenarioResult
    """
    from .claims import evaluate          # claims and figures import this module
    from .figures import draw

    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r} is not one of {', '.join(ENGINES)}")
    if engine == "fmu" and fmus is None:
        raise ValueError("engine 'fmu' needs the FMUs (an FmuPair)")
    overrides = overrides or {}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    partial = out / f".{scenario.name}.partial"
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir()
    try:
        runs = []
        total = len(scenario.cases) * scenario.runs
        for case in scenario.cases:
            for k in range(1, scenario.runs + 1):
                run_seed = seed + k
                plant = _merge(case.plant, {"seed": run_seed, **overrides.get("plant", {})})
                controller = (None if case.controller is None
                              else _merge(case.controller, overrides.get("controller")))
                if engine == "fmu":
                    data = run_cosim(case.schedule, fmus.plant,
                                     fmus.controller if controller is not None else None,
                                     plant, controller, open_loop_u=case.open_loop)
                else:
                    data = run_inprocess(case.schedule, plant, controller,
                                         open_loop_u=case.open_loop)
                name = case.key if scenario.runs == 1 else f"{case.key}_run{k:02d}"
                csv = partial / f"{name}.csv"
                write_csv(csv, data)
                runs.append(RunRecord(case, k, run_seed, data, out / scenario.name / csv.name))
                if progress is not None:
                    progress(len(runs), total, f"{case.key} run {k}")
        result = ScenarioResult(scenario, runs, {}, [], out / scenario.name)
        result.metrics = evaluate(result)
        result.metrics["engine"] = engine
        result.metrics["seed"] = seed
        (partial / "metrics.json").write_text(json.dumps(_jsonable(result.metrics), indent=2),
                                              encoding="utf-8")
        if figures:
            result.figures = [out / scenario.name / p.name for p in draw(result, partial)]
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    final = out / scenario.name
    shutil.rmtree(final, ignore_errors=True)
    os.replace(partial, final)
    return result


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
    """A progress bar on ``stream`` (one line per run if it is not a terminal)."""
    tty = stream.isatty()

    def show(done, total, label):
        width = 30
        filled = int(width * done / total)
        line = f"[{'#' * filled}{'.' * (width - filled)}] {done}/{total} {label}"
        if tty:
            stream.write("\r" + line.ljust(70) + ("\n" if done == total else ""))
        else:
            stream.write(line + "\n")
        stream.flush()
    return show
