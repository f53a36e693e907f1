"""Run every scenario with the pythonfmu and the native FMUs and print the largest difference.

Usage: python scripts/compare_builds.py [--python DIR] [--native DIR] [--runs N]
                                        [--plant {linear,nonlinear,all}]

Every case and run of every scenario of ``python -m cosim run`` (sensor noise on
where the scenario has it, all 10 runs of the experiment unless ``--runs``), once
through each build with our fmpy master; every recorded signal (the plant's
states, measurements and actuation, the controller's decisions and diagnostics)
is compared per channel: max |native - pythonfmu| / max |pythonfmu|. Prints the
largest per scenario with its channel, and overall, for each plant model (the
linear plant, then the nonlinear one, each with the controller of its build);
exits 1 if any exceeds its plant's limit: 1e-9 for the linear plant (exact
integration: round-off), 20 times the integrator's relative tolerance for the
nonlinear one (its documented accuracy: where a valve opening decays onto the
edge of its clip, round-off can choose another, equally valid step sequence;
docs/nonlinear_model.md).
"""

import argparse
import sys

import numpy as np

from cosim.host.fmus import FmuPair, run_cosim
from cosim.paper.scenarios import SCENARIOS
from fmu_build.catalogue import PLANT_MODELS, build_folder, controller_fmu, plant_fmu
from plant_fmu.parameters import plant_defaults

CONTROLLER = controller_fmu().model
#: The largest relative difference per channel, by plant model.
TOLERANCE = {"linear": 1e-9, "nonlinear": 20 * plant_defaults("nonlinear")["tolerance"]}


def channel_differences(a, b):
    """``{channel: max |a - b| / max |b|}`` (absolute where ``b`` is 0 throughout).

    NaN samples (the input after the last step) must be NaN in both.
    """
    out = {}
    for name in b:
        x, y = np.asarray(a[name], float), np.asarray(b[name], float)
        if not np.array_equal(np.isnan(x), np.isnan(y)):
            out[name] = np.inf
            continue
        keep = ~np.isnan(y)
        x, y = x[keep], y[keep]
        scale = np.abs(y).max() if y.size else 0.0
        diff = np.abs(x - y).max() if y.size else 0.0
        out[name] = diff / scale if scale > 0 else diff
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--python", default=str(build_folder("python")),
                        help="folder of the pythonfmu FMUs (default: %(default)s)")
    parser.add_argument("--native", default=str(build_folder("native")),
                        help="folder of the native FMUs (default: %(default)s)")
    parser.add_argument("--runs", type=int, default=None,
                        help="runs per case of repeated scenarios (default: all)")
    parser.add_argument("--plant", choices=(*PLANT_MODELS, "all"), default="all",
                        help="the plant model(s) to compare (default: %(default)s)")
    args = parser.parse_args(argv)
    failed = False
    for model in PLANT_MODELS if args.plant == "all" else (args.plant,):
        worst = compare(model, args.python, args.native, args.runs)
        print(f"{model} plant: largest relative difference native vs pythonfmu, every scenario: "
              f"{worst[0]:.3g} ({worst[1]}: {worst[2]}); limit {TOLERANCE[model]:g}")
        failed |= not worst[0] <= TOLERANCE[model]
    return 1 if failed else 0


def compare(model, python_folder, native_folder, runs_per_case):
    """``(largest difference, scenario, where)`` over every scenario of one plant model."""
    plant_name = plant_fmu(model).model
    pairs = {build: FmuPair(f"{folder}/{plant_name}.fmu", f"{folder}/{CONTROLLER}.fmu")
             for build, folder in (("python", python_folder), ("native", native_folder))}
    overall = (0.0, "", "")
    try:
        for scenario in SCENARIOS.values():
            runs = scenario.runs if runs_per_case is None else min(runs_per_case, scenario.runs)
            worst = (0.0, "")
            for case in scenario.cases:
                for k in range(1, runs + 1):
                    plant = {**case.plant, "seed": k}     # as cosim run with base seed 0
                    data = {build: run_cosim(case.schedule, pair.plant,
                                             pair.controller if case.controller else None,
                                             plant, case.controller, open_loop_u=case.open_loop)
                            for build, pair in pairs.items()}
                    diffs = channel_differences(data["native"], data["python"])
                    name = max(diffs, key=diffs.get)
                    where = f"{case.key} run {k}, {name}"
                    worst = max(worst, (diffs[name], where))
            print(f"{model:<9} {scenario.name:<12} {len(scenario.cases) * runs:>3} runs: largest "
                  f"relative difference {worst[0]:.3g} ({worst[1]})")
            overall = max(overall, (worst[0], scenario.name, worst[1]))
    finally:
        for pair in pairs.values():
            pair.close()
    return overall


if __name__ == "__main__":
    sys.exit(main())
