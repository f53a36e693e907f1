"""Build the project's FMUs into build/fmus/ (or --out DIR) and validate them.

Also builds the native (C) FMUs that have C sources into build/fmus/native/
(or DIR/native), the closed loop PneumaticIsolationTableMPC among them (native
only); --no-native skips them.

Usage: python scripts/build_fmus.py [--out DIR] [--controller-n N] [--no-native] [NAME ...]
"""

import argparse
import sys
from pathlib import Path

from fmu_build.catalogue import (CATALOGUE, DEFAULT_OUTPUT, controller_fmu, python_models,
                                 rate_transition_fmu)
from fmu_build.native_build import available, build_native_all
from fmu_build.python_build import build_all


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"FMUs to build (default: all of {', '.join(CATALOGUE)})")
    parser.add_argument("--out", default=str(DEFAULT_OUTPUT), help="output folder (default: %(default)s)")
    parser.add_argument("--controller-n", type=int, default=None, metavar="N",
                        help="outputs U[1]..U[N] of the controller, the largest T_y / T_u it "
                             "supports (default 4)")
    parser.add_argument("--no-native", action="store_true",
                        help="build only the pythonfmu FMUs, not the native ones in OUT/native")
    args = parser.parse_args(argv)
    options = {}
    if args.controller_n is not None:
        if args.controller_n < 1:
            parser.error("--controller-n must be >= 1")
        options[controller_fmu().model] = {"N_BUILT": args.controller_n}
        options[rate_transition_fmu().model] = {"N_INPUTS": args.controller_n}
    try:
        unknown = [n for n in args.names if n not in CATALOGUE]
        if unknown:
            raise KeyError(f"unknown FMU {unknown[0]!r}; known: {', '.join(CATALOGUE)}")
        # The closed loop (PneumaticIsolationTableMPC) has only the native build.
        built = build_all(args.out, [n for n in args.names if n in python_models()]
                          if args.names else None, options)
        if not args.no_native:
            names = [n for n in (args.names or CATALOGUE) if n in available()]
            native = build_native_all(Path(args.out) / "native", names, options)
            built.update({f"{name} (native)": path for name, path in native.items()})
    except (KeyError, ValueError, RuntimeError) as exc:
        print(f"build_fmus: {exc.args[0] if exc.args else exc}", file=sys.stderr)
        return 1
    for name, path in built.items():
        print(f"built {path} (passes fmpy validation)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
