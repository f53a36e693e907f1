"""Compare the linear and the nonlinear plant FMU on large open-loop inputs.

Usage: python scripts/compare_plants.py [--fmus DIR] [--out DIR]

Runs, through the fmpy master, the same open-loop inputs on
``PneumaticIsolationTable.fmu`` and ``PneumaticIsolationTableNonlinear.fmu``
from ``--fmus`` (default: build/fmus; nothing is built here): the 5 ms G+
pulse, a 200 ms G+ pulse, a 200 ms G- pulse and the ball impulse, 3 s each at
T_plant = 5 ms (``cosim/paper/plant_comparison.py``). Writes ``large_signals.png``
and ``departure.json`` into ``--out`` (default: out/nonlinear/large_signals;
the report's "Nonlinear plant" section reads them) and prints one line per
input.
"""

import argparse
import sys
from pathlib import Path

from cosim.paper.plant_comparison import (LINEAR_MODEL, NONLINEAR_MODEL, PlantComparisonError,
                                          compare_plants, summary_lines, write_outputs)
from cosim.layout import large_signals_folder
from fmu_build.catalogue import build_folder
from fmu_build.catalogue import REPO

DEFAULT_OUT = REPO / large_signals_folder()


def _fmu_paths(folder):
    paths = [Path(folder) / f"{model}.fmu" for model in (LINEAR_MODEL, NONLINEAR_MODEL)]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"no {', '.join(str(p) for p in missing)}: build the FMUs "
                                f"first with python scripts/build_fmus.py")
    return paths


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmus", default=str(build_folder("python")),
                        help="folder of the pythonfmu FMUs (default: %(default)s)")
    parser.add_argument("--out", default=str(DEFAULT_OUT),
                        help="folder for large_signals.png and departure.json "
                             "(default: %(default)s)")
    args = parser.parse_args(argv)
    try:
        linear, nonlinear = _fmu_paths(args.fmus)
        result = compare_plants(linear, nonlinear)
        png, numbers = write_outputs(result, args.out)
    except (FileNotFoundError, PlantComparisonError) as exc:
        print(f"compare_plants: {exc}", file=sys.stderr)
        return 2
    s = result["settings"]
    print(f"linear vs nonlinear plant, open loop, {s['stop_time']:g} s at T_plant = "
          f"{s['T_plant'] * 1e3:g} ms; P0 = {s['P0']:.6g} Pa, tau_v = {s['tau_v'] * 1e3:g} ms")
    for line in summary_lines(result["cases"]):
        print(f"  {line}")
    print(f"wrote {png} and {numbers}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
