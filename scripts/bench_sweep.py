"""Throughput of ``cosim sweep``: five-second closed-loop runs per minute on Dask.

Side by side in one run: a local cluster of 1 worker and one of 2 workers (one
thread each), each running the same study through the pythonfmu FMUs, the
native FMUs and the in-process cores; then the 2-worker scaling efficiency
(runs per minute with 2 workers / twice those with 1). A run is one 5 s
closed loop of the experiment scenario (Kalman filter, sensor noise; the
proposed and the conventional method alternate), plus its metrics and its
row committed to the SQLite store. The time counted is from the first task
submitted to the last row stored (the cluster's start-up is not counted; each
worker's first FMU load is). Each engine is measured ``--repeats`` times with
1 and then 2 workers, alternating; the best of the repeats counts.

Targets on 2 cores: >= 1000 runs/min through the pythonfmu FMUs, >= 5000 with
the native FMUs, scaling efficiency >= 85 %.

    python scripts/bench_sweep.py            # the FMUs of build/fmus/ and build/fmus/native/
    python scripts/bench_sweep.py --scale 0.3    # fewer runs, a rougher figure
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cosim.studies.definition import study_from_dict  # noqa: E402
from cosim.studies.sweep import connect, fmu_blobs, run_study  # noqa: E402
from fmu_build.catalogue import controller_fmu, fmu_path, plant_fmu  # noqa: E402

#: Runs per measurement at --scale 1: about 10-15 s of work with one worker each.
RUNS = {"pythonfmu": 200, "native": 1600, "inprocess": 200}
TARGETS = {"pythonfmu": 1000, "native": 5000}


def _study(name, engine, runs):
    seeds = max(1, runs // 2)
    return study_from_dict({"name": name, "scenario": "experiment",
                            "methods": ["proposed", "conventional"], "seeds": seeds,
                            "engine": engine, "grid": [{"plant.z0": [0.0]}]}, "bench")


def _measure(address, folder, label, engine, blobs, runs, tag):
    study = _study(f"{label}-{tag}", engine, runs)
    result = run_study(study, Path(folder) / f"{label}-{tag}.sqlite", blobs, scheduler=address,
                       progress=False)
    assert result.computed == study.n_runs and result.failed == 0, result
    return 60.0 * result.computed / result.seconds, result.computed, result.seconds


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scale", type=float, default=1.0,
                        help="multiply the number of runs per measurement (default 1)")
    parser.add_argument("--repeats", type=int, default=2,
                        help="measurements of each engine and cluster size; the best counts "
                             "(default 2)")
    args = parser.parse_args(argv)
    plant, controller = plant_fmu("linear").model, controller_fmu().model
    engines = {"pythonfmu": ("fmu", fmu_blobs(fmu_path(plant, "python"),
                                             fmu_path(controller, "python"))),
               "native": ("fmu", fmu_blobs(fmu_path(plant, "native"), fmu_path(controller, "native"))),
               "inprocess": ("inprocess", None)}
    rates = {}
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as folder:
        # Per engine, the 1- and 2-worker measurements alternate (the machine's load from
        # other work drifts); the best of the repeats counts.
        for label, (engine, blobs) in engines.items():
            runs = max(20, int(RUNS[label] * args.scale))
            for rep in range(args.repeats):
                for n in (1, 2):
                    client, cluster = connect(workers=n)
                    try:
                        rate, done, seconds = _measure(cluster.scheduler_address, folder, label,
                                                       engine, blobs, runs, f"w{n}r{rep}")
                    finally:
                        client.close()
                        cluster.close()
                    rates[label, n] = max(rate, rates.get((label, n), 0.0))
                    print(f"{label:>10}, {n} worker{'s' if n > 1 else ' '}: {done:5d} runs in "
                          f"{seconds:6.2f} s = {rate:7.0f} runs/min", flush=True)
    print()
    print("| engine | 1 worker [runs/min] | 2 workers [runs/min] | 2-worker efficiency | "
          "target (2 workers) |")
    print("|---|---|---|---|---|")
    for label in engines:
        one, two = rates[label, 1], rates[label, 2]
        target = f">= {TARGETS[label]}" if label in TARGETS else "-"
        print(f"| {label} | {one:.0f} | {two:.0f} | {100 * two / (2 * one):.0f} % | {target} |")
    return 0


if __name__ == "__main__":      # the local cluster's worker processes import this module
    sys.exit(main())
