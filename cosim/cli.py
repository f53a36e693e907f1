"""Command line: ``python -m cosim list`` and ``python -m cosim run SCENARIO|all``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from controller_fmu.parameters import DEFAULT_PARAMETERS as CONTROLLER_DEFAULTS
from plant_fmu.parameters import DEFAULT_PARAMETERS as PLANT_DEFAULTS

from .fmi import FmuCallError
from .report import update_readme, write_report
from .runner import (DEFAULT_CONTROLLER_FMU, DEFAULT_PLANT_FMU, ENGINES, FmuPair, run_scenario,
                     text_progress)
from .scenarios import SCENARIOS

__all__ = ["main", "parse_settings"]

EPILOG = """\
examples:
  python -m cosim list
  python -m cosim run all                       # every scenario, report in out/report.md
  python -m cosim run impulse --out results
  python -m cosim run experiment --seed 100     # other noise seeds (runs use seed+1..seed+10)
  python -m cosim run impulse --set controller.dV_threshold=-1e5 --set impulse=0.5
  python -m cosim run impulse --engine inprocess  # the plain-Python cores, no FMI

--set NAME=VALUE sets an FMU parameter in every case of the scenario, after the
scenario's own settings. NAME is plant.NAME or controller.NAME, or just NAME if
only one of the two FMUs has it (L is in both: write plant.L or controller.L).
Values: numbers, or true/false for Booleans.
"""


class UsageError(Exception):
    """A command-line mistake: reported in one line, exit status 2."""


def _parse_value(text, default, name):
    if isinstance(default, bool):
        low = text.strip().lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise UsageError(f"--set {name}={text}: expected true or false")
    try:
        return int(text) if isinstance(default, int) else float(text)
    except ValueError:
        kind = "an integer" if isinstance(default, int) else "a number"
        raise UsageError(f"--set {name}={text}: expected {kind}") from None


def parse_settings(items, plant_names=PLANT_DEFAULTS, controller_names=CONTROLLER_DEFAULTS):
    """``["plant.L=0.03", "kalman=true", ...]`` -> ``{"plant": {...}, "controller": {...}}``.

    Parameters
    ----------
    items : list of str
    plant_names, controller_names : dict
        Known parameters of each FMU with a default value (its type decides
        how the text is parsed).
    """
    known = {"plant": plant_names, "controller": controller_names}
    out = {"plant": {}, "controller": {}}
    for item in items:
        if "=" not in item:
            raise UsageError(f"--set {item}: expected NAME=VALUE")
        name, text = item.split("=", 1)
        name = name.strip()
        role, _, bare = name.partition(".")
        if role in known and bare:
            if bare not in known[role]:
                raise UsageError(f"--set: the {role} has no parameter {bare!r}; it has: "
                                 + ", ".join(known[role]))
            roles = [role]
        else:
            bare = name
            roles = [r for r in known if name in known[r]]
            if not roles:
                raise UsageError(f"--set: no parameter {name!r}; plant: {', '.join(plant_names)}; "
                                 f"controller: {', '.join(controller_names)}")
            if len(roles) > 1:
                raise UsageError(f"--set: {name!r} is a parameter of both FMUs; write "
                                 f"plant.{name} or controller.{name}")
        out[roles[0]][bare] = _parse_value(text, known[roles[0]][bare], name)
    return out


def _fmu_parameters(extracted):
    """``{name: start value}`` of an FMU's parameters, typed by their FMI type."""
    return {v.name: _start(v) for v in extracted.model_description.modelVariables
            if v.causality == "parameter"}


def _start(v):
    if v.type == "Boolean":
        return str(v.start).lower() == "true"
    if v.type == "Integer":
        return int(v.start)
    return float(v.start)


def _parser():
    parser = argparse.ArgumentParser(
        prog="python -m cosim",
        description="Co-simulate the pneumatic isolation table and its multirate MPC controller "
                    "(two FMI 2.0 FMUs) and reproduce the paper's scenarios: figures, metrics "
                    "and a report of every claim.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.add_parser("list", help="list the scenarios")
    export = sub.add_parser(
        "export", help="write the closed loop as an SSP file and OSP system structures",
        description="Write PneumaticIsolationTableMPC.ssp (SSP 1.0: both FMUs, their "
                    "connections, a parameter set per closed-loop case; step everything every "
                    "5 ms) and osp/ (OspSystemStructure.xml files for libcosim: plant and rate "
                    "transition at 5 ms, controller at T_y). The controller's extra_delay in "
                    "each file is the delay that kind of master adds.")
    export.add_argument("--out", default="build/system", help="output folder (default: %(default)s)")
    export.add_argument("--fmus", default=str(DEFAULT_PLANT_FMU.parent),
                        help="folder with the three built FMUs (default: %(default)s)")
    run = sub.add_parser("run", help="run a scenario, or all of them",
                         epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("scenario", metavar="SCENARIO|all",
                     help=f"one of: {', '.join(SCENARIOS)}, or all")
    run.add_argument("--out", default="out", help="output folder (default: %(default)s)")
    run.add_argument("--seed", type=int, default=0,
                     help="base noise seed; run k uses seed + k (default: %(default)s)")
    run.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                     help="set an FMU parameter in every case (repeatable)")
    run.add_argument("--engine", choices=ENGINES, default="fmu",
                     help="fmu: the FMUs through fmpy (default); inprocess: the Python cores")
    run.add_argument("--plant-fmu", default=str(DEFAULT_PLANT_FMU),
                     help="plant FMU to use (default: %(default)s)")
    run.add_argument("--controller-fmu", default=str(DEFAULT_CONTROLLER_FMU),
                     help="controller FMU to use (default: %(default)s)")
    run.add_argument("--readme", default=None, metavar="PATH",
                     help="also copy the claims table into this README (between its markers)")
    run.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    return parser


def _list():
    width = max(len(n) for n in SCENARIOS)
    for name, s in SCENARIOS.items():
        runs = f", {s.runs} runs per case" if s.runs > 1 else ""
        print(f"{name:<{width}}  {s.paper:<22} {s.summary}{runs}")


def _run(args):
    if args.scenario != "all" and args.scenario not in SCENARIOS:
        raise UsageError(f"unknown scenario {args.scenario!r}; scenarios: "
                         f"{', '.join(SCENARIOS)}, or all")
    names = list(SCENARIOS) if args.scenario == "all" else [args.scenario]
    fmus = None
    if args.engine == "fmu":
        fmus = FmuPair(args.plant_fmu, args.controller_fmu)
    try:
        if fmus is not None:
            overrides = parse_settings(args.set, _fmu_parameters(fmus.plant),
                                       _fmu_parameters(fmus.controller))
        else:
            overrides = parse_settings(args.set)
        for name in names:
            scenario = SCENARIOS[name]
            total = len(scenario.cases) * scenario.runs
            progress = text_progress() if total > 2 else None
            result = run_scenario(scenario, args.out, args.engine, fmus, args.seed, overrides,
                                  progress, figures=not args.no_figures)
            verdicts = [c["holds"] for c in result.metrics["claims"]]
            print(f"{name}: {len(result.runs)} runs -> {result.folder}; claims hold: "
                  f"{sum(v is True for v in verdicts)}/{sum(v is not None for v in verdicts)}")
    finally:
        if fmus is not None:
            fmus.close()
    report = write_report(args.out)
    print(f"report: {report}")
    if args.readme:
        update_readme(args.readme, args.out)
        print(f"updated the report table in {args.readme}")


def _export(args):
    from .systems import export_systems
    names = ("PneumaticIsolationTable", "MultirateMPCController", "RateTransition")
    fmus = {n: Path(args.fmus) / f"{n}.fmu" for n in names}
    for name, path in fmus.items():
        if not path.is_file():
            raise FileNotFoundError(f"no {name} FMU at {path}; build the FMUs with "
                                    f"python scripts/build_fmus.py")
    ssp, osp = export_systems(args.out, fmus)
    print(f"wrote {ssp} and {osp}/ (OspSystemStructure.xml per case)")


def main(argv=None):
    """Entry point; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "list":
            _list()
        elif args.command == "export":
            _export(args)
        elif args.command == "run":
            _run(args)
        else:
            parser.print_help()
            return 2
    except UsageError as exc:
        print(f"cosim: {exc}", file=sys.stderr)
        return 2
    except (FmuCallError, FileNotFoundError, ValueError, KeyError, OSError) as exc:
        text = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"cosim: {type(exc).__name__}: {text}".replace("\n", " "), file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("cosim: interrupted", file=sys.stderr)
        return 130
    return 0
