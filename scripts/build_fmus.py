"""Build the project's FMUs into build/fmus/ (or --out DIR) and validate them.

Usage: python scripts/build_fmus.py [--out DIR] [NAME ...]
"""

import argparse
import sys

from fmu_support.build import DEFAULT_OUTPUT, FMUS, build_all


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"FMUs to build (default: all of {', '.join(FMUS)})")
    parser.add_argument("--out", default=str(DEFAULT_OUTPUT), help="output folder (default: %(default)s)")
    args = parser.parse_args(argv)
    try:
        built = build_all(args.out, args.names or None)
    except (KeyError, RuntimeError) as exc:
        print(f"build_fmus: {exc}", file=sys.stderr)
        return 1
    for name, path in built.items():
        print(f"built {path} (passes fmpy validation)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
