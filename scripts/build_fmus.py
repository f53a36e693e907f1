"""Build the project's FMUs into build/fmus/ (or --out DIR) and validate them.

Also builds the native (C) FMUs that have C sources into build/fmus/native/
(or DIR/native), the closed loop PneumaticIsolationTableMPC among them (native
only), and beside them cosim_loop.so, the C loop of the studies' engine c
(cosim/host/native/; for this host only); --no-native skips them. Each native FMU carries a linux64 binary and, when
the mingw-w64 cross compiler (x86_64-w64-mingw32-gcc) is installed, a win64 one;
without it the build says so and the FMUs carry linux64 and their sources/
(docs/platforms.md). --platforms linux64,win64 makes win64 required.
The native models are also built as FMI 3.0 co-simulation FMUs into
build/fmus/fmi3/ (or DIR/fmi3; fmu_build/fmi3_build.py), from the same C
sources; --fmi 2 builds only the FMI 2.0 FMUs, --fmi 3 only the FMI 3.0 ones.

Usage: python scripts/build_fmus.py [--out DIR] [--controller-n N] [--no-native]
       [--platforms LIST] [--fmi VERSIONS] [NAME ...]
"""

import argparse
import sys
from pathlib import Path

from fmu_build.catalogue import (CATALOGUE, DEFAULT_OUTPUT, controller_fmu, python_models,
                                 rate_transition_fmu)
from fmu_build.fmi3_build import build_fmi3_all
from fmu_build.native_build import (PLATFORMS, WIN64_COMPILER, available, build_loop_library,
                                    build_native_all, default_platforms)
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
    parser.add_argument("--platforms", default=None, metavar="LIST",
                        help=f"binaries of the native FMUs, comma-separated, of "
                             f"{', '.join(PLATFORMS)} (default: linux64, and win64 when "
                             f"{WIN64_COMPILER} is installed)")
    parser.add_argument("--fmi", default="2,3", metavar="VERSIONS",
                        help="FMI versions to build, comma-separated, of 2 (pythonfmu and "
                             "native FMUs) and 3 (the native models as FMI 3.0 FMUs in OUT/fmi3) "
                             "(default: %(default)s)")
    args = parser.parse_args(argv)
    versions = {v.strip() for v in args.fmi.split(",") if v.strip()}
    if not versions or versions - {"2", "3"}:
        parser.error(f"--fmi {args.fmi}: give 2, 3 or 2,3")
    platforms = (default_platforms() if args.platforms is None
                 else tuple(p.strip() for p in args.platforms.split(",") if p.strip()))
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
        built = {}
        if "2" in versions:
            built = build_all(args.out, [n for n in args.names if n in python_models()]
                              if args.names else None, options)
        if not args.no_native and "2" in versions:
            names = [n for n in (args.names or CATALOGUE) if n in available()]
            native = build_native_all(Path(args.out) / "native", names, options,
                                      platforms=platforms)
            built.update({f"{name} (native)": path for name, path in native.items()})
            loop = build_loop_library(Path(args.out) / "native")
        if not args.no_native and "3" in versions:
            names = [n for n in (args.names or CATALOGUE) if n in available()]
            fmi3 = build_fmi3_all(Path(args.out) / "fmi3", names, options, platforms=platforms)
            built.update({f"{name} (native, FMI 3.0)": path for name, path in fmi3.items()})
    except (KeyError, ValueError, RuntimeError) as exc:
        print(f"build_fmus: {exc.args[0] if exc.args else exc}", file=sys.stderr)
        return 1
    for name, path in built.items():
        binaries = f"; binaries: {', '.join(platforms)}" if "(native" in name else ""
        print(f"built {path} (passes fmpy validation{binaries})")
    if not args.no_native and "2" in versions:
        print(f"built {loop} (the C loop of the engine c, for this host)")
    if not args.no_native and args.platforms is None and "win64" not in platforms:
        print(f"native FMUs without win64 binaries: no {WIN64_COMPILER} (apt-get install "
              f"gcc-mingw-w64-x86-64); they carry linux64 and sources/ (docs/platforms.md)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
