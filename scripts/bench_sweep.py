"""Throughput of ``cosim sweep``: five-second closed-loop runs per minute on Dask, per engine.

First, one run in one process (no Dask), to say where a run's time goes: the
5 s closed loop of the experiment scenario through the two native FMUs with the
Python master (the engine fmu), through the engine c (the same FMUs, the loop
in C, every sample into a buffer), and through the closed-loop FMU
PneumaticIsolationTableMPC driven by fmpy's ctypes calls: one fmi2DoStep of
5 s (the physics alone, no samples) and 1000 steps of 5 ms each with one
fmi2GetReal of the sample's 25 values (the samples a study needs, through
FMI). Median of ``--repeats-single`` runs, interleaved.

Then side by side in one run: a local cluster of 1 worker and one of 2
workers (one thread each), each running the same study through the engine c
(the native FMUs, the loop in C), the native FMUs with the Python master
(engine fmu), the pythonfmu FMUs (engine fmu) and the in-process cores, on the
linear plant and on the nonlinear (physical) one; then the 2-worker scaling
efficiency (runs per minute with 2 workers / twice those with 1) and the
engine c's runs per minute over the two-FMU native route's. A run is one 5 s
closed loop of the experiment scenario (Kalman filter, sensor noise; the
proposed and the conventional method alternate), plus its metrics and its row
committed to the SQLite store. The time counted is from the first task
submitted to the last row stored (the cluster's start-up is not counted; each
worker's first FMU load is). Each engine is measured ``--repeats`` times with
1 and then 2 workers, alternating; the best of the repeats counts.

Targets on 2 cores (2 workers, linear plant): >= 1000 runs/min through the
pythonfmu FMUs, >= 5000 with the native FMUs, scaling efficiency >= 85 %; the
engine c >= 20 times the two-FMU native route, linear and nonlinear.

    python scripts/bench_sweep.py            # the FMUs of build/fmus/ and build/fmus/native/
    python scripts/bench_sweep.py --scale 0.3    # fewer runs, a rougher figure
    python scripts/bench_sweep.py --engines c,native --plants linear
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cosim.studies.study_file import study_from_dict  # noqa: E402
from cosim.studies.sweep import LibraryBlob, connect, fmu_blobs, run_study  # noqa: E402
from fmu_build.catalogue import (closed_loop_fmu, controller_fmu, fmu_path,  # noqa: E402
                                 loop_library_path, plant_fmu)

#: Runs per measurement at --scale 1 (about 5-15 s of work with one worker each).
RUNS = {("c", "linear"): 6000, ("native", "linear"): 1600, ("pythonfmu", "linear"): 200,
        ("inprocess", "linear"): 200, ("c", "nonlinear"): 1000, ("native", "nonlinear"): 600,
        ("pythonfmu", "nonlinear"): 40, ("inprocess", "nonlinear"): 40}
#: label: (engine, build); the order of the tables.
ENGINES = {"c": ("c", "native"), "native": ("fmu", "native"), "pythonfmu": ("fmu", "python"),
           "inprocess": ("inprocess", None)}
TARGETS = {("pythonfmu", "linear"): ">= 1000", ("native", "linear"): ">= 5000"}
PLANTS = ("linear", "nonlinear")


def _study(name, engine, build, plant, runs):
    seeds = max(1, runs // 2)
    data = {"name": name, "scenario": "experiment", "methods": ["proposed", "conventional"],
            "seeds": seeds, "engine": engine, "plant": plant, "grid": [{"plant.z0": [0.0]}]}
    if build:
        data["build"] = build
    return study_from_dict(data, "bench")


def _blobs(label, plant):
    engine, build = ENGINES[label]
    if engine == "inprocess":
        return None
    blobs = fmu_blobs({plant: fmu_path(plant_fmu(plant).model, build)},
                      fmu_path(controller_fmu().model, build))
    return (*blobs, LibraryBlob.read(loop_library_path())) if engine == "c" else blobs


def _measure(address, folder, label, plant, blobs, runs, tag):
    engine, build = ENGINES[label]
    study = _study(f"{label}-{plant}-{tag}", engine, build, plant, runs)
    result = run_study(study, Path(folder) / f"{label}-{plant}-{tag}.sqlite", blobs,
                       scheduler=address, progress=False)
    assert result.computed == study.n_runs and result.failed == 0, result
    return 60.0 * result.computed / result.seconds, result.computed, result.seconds


# -- one run in one process ------------------------------------------------------------------

def _single(repeats):
    """Median ms of one 5 s run per way of running it (see the module docs)."""
    from cosim.host.fmi import ExtractedFmu, FmuInstance
    from cosim.host.fmus import run_cosim
    from cosim.host.interface import CONTROLLER_DIAGNOSTICS, PLANT_OUTPUTS
    from cosim.host.native_loop import CEngine, LoopLibrary
    from cosim.paper.scenarios import SCENARIOS

    case = {c.key: c for c in SCENARIOS["experiment"].cases}["proposed"]
    plant_params = {**case.plant, "seed": 1}
    fmus = {m: ExtractedFmu(fmu_path(plant_fmu(m).model, "native")) for m in PLANTS}
    controller = ExtractedFmu(fmu_path(controller_fmu().model, "native"))
    closed = ExtractedFmu(fmu_path(closed_loop_fmu().model, "native"))
    library = LoopLibrary(loop_library_path())
    engines = {m: CEngine(fmus[m], controller, library) for m in PLANTS}
    # the closed loop's names of the parameters: NAME, or plant.NAME / controller.NAME
    params = {}
    for role, values in (("plant", plant_params), ("controller", case.controller)):
        for name, value in values.items():
            params[name if name in closed.variables else f"{role}.{name}"] = value
    sample = ("u",) + PLANT_OUTPUTS + tuple(f"U[{j}]" for j in range(1, 5)) + tuple(
        n for n in CONTROLLER_DIAGNOSTICS)

    def closed_loop(steps):
        inst = FmuInstance(closed, "mpc")
        inst.instantiate(0.0, 5.0, params)
        step = inst.stepper(5.0 / steps)
        get = inst.getter(list(sample)) if steps > 1 else None
        rows = [get()] if get else None
        for k in range(steps):
            step(k * 5.0 / steps)
            if get:
                rows.append(get())
        inst.free()

    ways = {"two native FMUs, Python master (engine fmu), linear":
            lambda: run_cosim(case.schedule, fmus["linear"], controller, plant_params,
                              case.controller),
            "the same FMUs, loop in C (engine c), linear":
            lambda: engines["linear"].run(case.schedule, plant_params, case.controller),
            "closed-loop FMU, one fmi2DoStep of 5 s, no samples (linear)":
            lambda: closed_loop(1),
            "closed-loop FMU, 1000 fmi2DoStep of 5 ms + fmi2GetReal of 25 values (linear)":
            lambda: closed_loop(1000),
            "two native FMUs, Python master (engine fmu), nonlinear":
            lambda: run_cosim(case.schedule, fmus["nonlinear"], controller, plant_params,
                              case.controller),
            "the same FMUs, loop in C (engine c), nonlinear":
            lambda: engines["nonlinear"].run(case.schedule, plant_params, case.controller)}
    times = {name: [] for name in ways}
    try:
        for fn in ways.values():            # warm up: libraries loaded, caches filled
            fn()
        for _ in range(repeats):
            for name, fn in ways.items():
                start = time.perf_counter()
                fn()
                times[name].append(time.perf_counter() - start)
    finally:
        for fmu in (*fmus.values(), controller, closed):
            fmu.cleanup()
    return {name: 1e3 * statistics.median(ts) for name, ts in times.items()}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scale", type=float, default=1.0,
                        help="multiply the number of runs per measurement (default 1)")
    parser.add_argument("--repeats", type=int, default=2,
                        help="measurements of each engine and cluster size; the best counts "
                             "(default 2)")
    parser.add_argument("--repeats-single", type=int, default=30,
                        help="runs of each way in the one-process table (default 30)")
    parser.add_argument("--engines", default=",".join(ENGINES),
                        help=f"comma-separated, of {', '.join(ENGINES)} (default: all)")
    parser.add_argument("--plants", default=",".join(PLANTS),
                        help="comma-separated, of linear, nonlinear (default: both)")
    args = parser.parse_args(argv)
    labels = [e.strip() for e in args.engines.split(",") if e.strip()]
    plants = [p.strip() for p in args.plants.split(",") if p.strip()]
    bad = [e for e in labels if e not in ENGINES] + [p for p in plants if p not in PLANTS]
    if bad or not labels or not plants:
        parser.error(f"unknown engine or plant {bad[0] if bad else '(none)'}")
    load = os.getloadavg()
    print(f"load average at the start: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} "
          f"({os.cpu_count()} cores)")
    if args.repeats_single > 0:
        single = _single(args.repeats_single)
        print()
        print(f"| one 5 s run of the experiment (proposed), one process | median of "
              f"{args.repeats_single} [ms] |")
        print("|---|---|")
        for name, ms in single.items():
            print(f"| {name} | {ms:.2f} |")
        print()
    rates = {}
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as folder:
        # Per engine, the 1- and 2-worker measurements alternate (the machine's load from
        # other work drifts); the best of the repeats counts.
        for plant in plants:
            for label in labels:
                blobs = _blobs(label, plant)
                runs = max(20, int(RUNS[label, plant] * args.scale))
                for rep in range(args.repeats):
                    for n in (1, 2):
                        client, cluster = connect(workers=n)
                        try:
                            rate, done, seconds = _measure(cluster.scheduler_address, folder,
                                                           label, plant, blobs, runs,
                                                           f"w{n}r{rep}")
                        finally:
                            client.close()
                            cluster.close()
                        key = (label, plant, n)
                        rates[key] = max(rate, rates.get(key, 0.0))
                        print(f"{label:>10} {plant:>9}, {n} worker{'s' if n > 1 else ' '}: "
                              f"{done:5d} runs in {seconds:6.2f} s = {rate:7.0f} runs/min",
                              flush=True)
    load = os.getloadavg()
    print(f"load average at the end: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print()
    print("| engine | plant | 1 worker [runs/min] | 2 workers [runs/min] | 2-worker efficiency | "
          "/ native FMUs (2 workers) | target (2 workers) |")
    print("|---|---|---|---|---|---|---|")
    for plant in plants:
        for label in labels:
            one, two = rates[label, plant, 1], rates[label, plant, 2]
            native = rates.get(("native", plant, 2))
            ratio = f"{two / native:.1f}" if native else "-"
            target = TARGETS.get((label, plant), ">= 20 x native" if label == "c" else "-")
            print(f"| {label} | {plant} | {one:.0f} | {two:.0f} | {100 * two / (2 * one):.0f} % "
                  f"| {ratio} | {target} |")
    return 0


if __name__ == "__main__":      # the local cluster's worker processes import this module
    sys.exit(main())
