"""Run every scenario with the pythonfmu and the native FMUs and print the largest difference.

Usage: python scripts/compare_builds.py [--python DIR] [--native DIR] [--fmi3 DIR] [--runs N]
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

The native FMUs' FMI 3.0 build (``--fmi3``, default ``build/fmus/fmi3/``; left out
with ``--fmi3 ""``) runs the same cases through the FMI 3.0 master
(:func:`cosim.host.fmi3.run_cosim3`) and must equal the FMI 2.0 native run to the
bit in every channel (the same model.c under another FMI layer): any difference
exits 1.
"""

import argparse
import sys

import numpy as np

from cosim.host.fmi3 import Fmu3Pair, run_cosim3
from cosim.host.fmus import FmuPair, run_cosim
from cosim.paper.scenarios import SCENARIOS
from fmu_build.catalogue import PLANT_MODELS, build_folder, controller_fmu, plant_fmu
from fmu_build.fmi3_build import DEFAULT_FMI3_OUTPUT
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
    parser.add_argument("--fmi3", default=str(DEFAULT_FMI3_OUTPUT),
                        help="folder of the native FMI 3.0 FMUs, compared with the FMI 2.0 "
                             "native ones to the bit; \"\" leaves them out (default: %(default)s)")
    parser.add_argument("--runs", type=int, default=None,
                        help="runs per case of repeated scenarios (default: all)")
    parser.add_argument("--plant", choices=(*PLANT_MODELS, "all"), default="all",
                        help="the plant model(s) to compare (default: %(default)s)")
    args = parser.parse_args(argv)
    failed = False
    for model in PLANT_MODELS if args.plant == "all" else (args.plant,):
        worst, fmi3 = compare(model, args.python, args.native, args.runs, args.fmi3 or None)
        print(f"{model} plant: largest relative difference native vs pythonfmu, every scenario: "
              f"{worst[0]:.3g} ({worst[1]}: {worst[2]}); limit {TOLERANCE[model]:g}")
        failed |= not worst[0] <= TOLERANCE[model]
        if fmi3 is not None:
            print(f"{model} plant: FMI 3.0 vs FMI 2.0 native, every scenario: "
                  + ("the same to the bit" if fmi3[0] == 0 else
                     f"largest relative difference {fmi3[0]:.3g} ({fmi3[1]}: {fmi3[2]}); "
                     f"limit 0 (the same model.c)"))
            failed |= fmi3[0] != 0
    return 1 if failed else 0


def compare(model, python_folder, native_folder, runs_per_case, fmi3_folder=None):
    """The largest differences over every scenario of one plant model.

    Returns ``(native vs pythonfmu, FMI 3.0 vs FMI 2.0 native)``, each
    ``(largest difference, scenario, where)``; the second is None without ``fmi3_folder``.
    """
    plant_name = plant_fmu(model).model
    pairs = {build: FmuPair(f"{folder}/{plant_name}.fmu", f"{folder}/{CONTROLLER}.fmu")
             for build, folder in (("python", python_folder), ("native", native_folder))}
    if fmi3_folder is not None:
        pairs["fmi3"] = Fmu3Pair(f"{fmi3_folder}/{plant_name}.fmu",
                                 f"{fmi3_folder}/{CONTROLLER}.fmu")
    run = {"python": run_cosim, "native": run_cosim, "fmi3": run_cosim3}
    overall = (0.0, "", "")
    overall3 = None if fmi3_folder is None else (0.0, "", "")
    try:
        for scenario in SCENARIOS.values():
            runs = scenario.runs if runs_per_case is None else min(runs_per_case, scenario.runs)
            worst = worst3 = (0.0, "")
            for case in scenario.cases:
                for k in range(1, runs + 1):
                    plant = {**case.plant, "seed": k}     # as cosim run with base seed 0
                    data = {build: run[build](case.schedule, pair.plant,
                                              pair.controller if case.controller else None,
                                              plant, case.controller, open_loop_u=case.open_loop)
                            for build, pair in pairs.items()}
                    worst = max(worst, _largest(data["native"], data["python"], case, k))
                    if "fmi3" in data:
                        worst3 = max(worst3, _largest(data["fmi3"], data["native"], case, k))
            print(f"{model:<9} {scenario.name:<12} {len(scenario.cases) * runs:>3} runs: largest "
                  f"relative difference {worst[0]:.3g} ({worst[1]})"
                  + ("" if overall3 is None else f"; FMI 3.0 vs 2.0: {worst3[0]:.3g}"))
            overall = max(overall, (worst[0], scenario.name, worst[1]))
            if overall3 is not None:
                overall3 = max(overall3, (worst3[0], scenario.name, worst3[1]))
    finally:
        for pair in pairs.values():
            pair.close()
    return overall, overall3


def _largest(a, b, case, run):
    """``(largest relative difference, where)`` of two runs of one case."""
    diffs = channel_differences(a, b)
    name = max(diffs, key=diffs.get)
    return diffs[name], f"{case.key} run {run}, {name}"


if __name__ == "__main__":
    sys.exit(main())
