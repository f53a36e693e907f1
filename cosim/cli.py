"""Command line: ``cosim list``, ``cosim run SCENARIO|all``, ``cosim sweep``, ``cosim export``.

The same as ``python -m cosim``; the ``cosim`` command is installed into
``.venv/bin`` with the project.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import re
import shlex
import signal
import sys
import threading
from pathlib import Path

# Only what the parser, `cosim list` and main()'s error handling need is imported
# here: names and exception classes from light modules. Each command imports its
# own machinery (fmpy, scipy, the report, Dask, matplotlib) where it runs, so that
# `cosim list`, `--help` and a command-line mistake start in a fraction of a second.
from cosim.errors import ReportError, StudyError, SweepError
from cosim.host.engines import ENGINES, SCENARIO_ENGINES
from cosim.host.errors import FmuCallError, FmuFileError
from cosim.interrupt import raise_interrupt
from cosim.layout import (DEFAULT_OUT, README_FIGURE, REPORT, SETTLING, STORE, lottery_folder,
                          studies_folder)
from cosim.paper.disturbance import DISTRIBUTIONS, Disturbance
from cosim.paper.scenarios import SCENARIOS
from fmu_build.catalogue import (BUILDS, PLANT_MODELS, build_folder, controller_fmu, fmu_path,
                                 has_native, loop_library_path, plant_fmu, plant_model_of,
                                 rate_transition_fmu)

__all__ = ["main", "parse_settings", "variant_folder", "UsageError", "DEFAULT_OUT",
           "SETTLING_ONLY"]

#: Folder of the studies' results: ``out/studies/NAME/``.
DEFAULT_STUDIES = str(studies_folder())
#: The overrides of the settling mode alone (``--set settle=true``): with otherwise default
#: settings, ``cosim run`` writes them into ``out/settling/``, where the report reads them.
SETTLING_ONLY = {"plant": {}, "controller": {"settle": True}}
#: The FMI versions of ``cosim run --fmi``; FMI 3.0 FMUs are native builds only
#: (``build/fmus/fmi3/``, :func:`fmu_build.fmi3_build.fmi3_fmu_path`).
FMI_VERSIONS = ("2", "3")
#: Output folder of ``cosim export`` with the pythonfmu FMUs.
DEFAULT_SYSTEM = "build/system"
PLANT, CONTROLLER = plant_fmu("linear").model, controller_fmu().model

EPILOG = f"""\
examples:
  cosim list
  cosim run all                                 # every scenario, report in out/report.md
  cosim run impulse --out results
  cosim run experiment --seed 100               # other noise seeds, into out/seed100/
  cosim run impulse --set controller.dV_threshold=-1e5 --set impulse=0.5
  cosim run impulse --engine inprocess          # the plain-Python cores, no FMI
  cosim run impulse --fmus native               # the native C FMUs, into out/native/
  cosim run impulse --fmi 3                     # the FMI 3.0 FMUs (native), into out/fmi3/
  cosim run impulse --fmi 3 --scheduled         # the controller by Scheduled Execution
  cosim run all --plant nonlinear               # the physical plant, into out/nonlinear/
  cosim run all --set settle=true               # the settling mode, into out/{SETTLING}/
  cosim run experiment --disturbance uniform    # the impulse drawn per seed, out/uniform/

--set NAME=VALUE sets an FMU parameter in every case of the scenario, after the
scenario's own settings. NAME is plant.NAME or controller.NAME, or just NAME if
only one of the two FMUs has it (L is in both: write plant.L or controller.L).
Values: numbers, or true/false for Booleans. The nonlinear plant (--plant
nonlinear) has physical parameters (V_a0, P_s, tau_v, ...) in place of the
identified coefficients; `fmpy info` on its FMU lists them. A setting a case
cannot take with its own settings is skipped there, with a note: --set
settle=true (the settling mode) runs the cases with a continuous actuator
without it; it is an error only when no case can take it.

Without --out, runs with the default settings go to out/; runs with another
--seed, any --set, other FMUs, --fmi 3, --plant nonlinear, --disturbance uniform or
--engine inprocess go to a
folder of their own under out/ named after those settings (e.g. out/seed100/,
out/native/ for --fmus native, out/fmi3/ for --fmi 3), so they never change the
default report; the
settling mode alone (--set settle=true, nothing else changed) goes to
out/{SETTLING}/, which the default report's settling-mode section reads. Every
metrics.json and {REPORT} records the settings, the FMUs (path and GUID) and
the package versions that produced it.

--readme PATH (with run all, default settings) copies the report's claims table
into PATH between its markers and draws Fig. 13's impulse response (proposed and
conventional law, from out/impulse/*.csv) into {README_FIGURE}
beside PATH; the same results give the same bytes.
"""


DISTURBANCE_HELP = ("the ball's impulse: fixed (the scenario's J and time, the paper's) or "
                    "uniform (per seed: J within +-20 %% of it, its time uniform over one "
                    "controller period; docs/studies.md)")
PLANT_HELP = ("the plant model: linear (the identified model, Eq. 1) or nonlinear (the physical "
              "table: air spring, tank, ISO 6358 valves)")
ENGINE_HELP = ("c (default): the native FMUs, the master's loop in C (a whole run per call); "
               "fmu: the FMUs through fmpy, the loop in Python (--fmus python or native; the "
               "same numbers as c for native); inprocess: the Python cores")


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


def parse_settings(items, plant_names=None, controller_names=None):
    """``["plant.L=0.03", "kalman=true", ...]`` -> ``{"plant": {...}, "controller": {...}}``.

    Parameters
    ----------
    items : list of str
    plant_names, controller_names : dict, optional
        Known parameters of each FMU with a default value (its type decides
        how the text is parsed); by default the linear plant's and the
        controller's parameters.
    """
    if plant_names is None:
        from plant_fmu.parameters import DEFAULT_PARAMETERS as plant_names
    if controller_names is None:
        from controller_fmu.parameters import DEFAULT_PARAMETERS as controller_names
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


def _parser():
    parser = argparse.ArgumentParser(
        prog="cosim",
        description="Co-simulate the pneumatic isolation table and its multirate MPC controller "
                    "(two FMUs, FMI 2.0 or, with --fmi 3, FMI 3.0) and reproduce the paper's "
                    "scenarios: figures, metrics and a report of every claim.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.add_parser("list", help="list the scenarios")
    export = sub.add_parser(
        "export", help="write the closed loop as an SSP file and OSP system structures",
        description="Write PneumaticIsolationTableMPC.ssp (SSP 1.0: both FMUs, their "
                    "connections, a parameter set per closed-loop case; step everything every "
                    "5 ms) and osp/ (OspSystemStructure.xml files for libcosim: plant and rate "
                    "transition at 5 ms, controller at T_y). The controller's extra_delay in "
                    "each file is the delay that kind of master adds. With --fmus native the "
                    "files carry the native C FMUs, which need no Python in the importing tool "
                    "(the OSP system then runs with no Python at all).")
    export.add_argument("--out", default=None,
                        help=f"output folder (default: {DEFAULT_SYSTEM}/, or "
                             f"{DEFAULT_SYSTEM}/native/ with --fmus native)")
    export.add_argument("--fmus", choices=BUILDS, default=None,
                        help="which build of the three FMUs to pack: python (pythonfmu, "
                             f"{_shown(build_folder('python'))}/) or native (C, "
                             f"{_shown(build_folder('native'))}/; no Python needed by the "
                             "importing tool) (default: python; native with --fmi 3)")
    export.add_argument("--fmi", choices=FMI_VERSIONS, default="2",
                        help="FMI version of the FMUs to pack: 2 or 3 (the FMI 3.0 FMUs of "
                             "python scripts/build_fmus.py --fmi 3, into "
                             f"{DEFAULT_SYSTEM}/fmi3/; the SSP only: libcosim loads no FMI 3.0 "
                             "FMU, so no osp/) (default: %(default)s)")
    export.add_argument("--fmu-dir", default=None, metavar="DIR",
                        help="pack the three FMUs of this folder instead of a built set")
    export.add_argument("--plant", choices=PLANT_MODELS, default="linear",
                        help=PLANT_HELP + " (default: %(default)s; the files go to "
                             f"{DEFAULT_SYSTEM}/nonlinear/)")
    run = sub.add_parser("run", help="run a scenario, or all of them",
                         epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("scenario", metavar="SCENARIO|all",
                     help=f"one of: {', '.join(SCENARIOS)}, or all")
    run.add_argument("--out", default=None,
                     help=f"output folder (default: {DEFAULT_OUT}/, or {DEFAULT_OUT}/VARIANT/ for "
                          f"non-default settings)")
    run.add_argument("--seed", type=int, default=0,
                     help="base noise seed; run k uses seed + k (default: %(default)s)")
    run.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                     help="set an FMU parameter in every case (repeatable)")
    run.add_argument("--engine", choices=SCENARIO_ENGINES, default="fmu",
                     help="fmu: the FMUs through fmpy (default); inprocess: the Python cores")
    run.add_argument("--fmus", choices=BUILDS, default=None,
                     help="which build of the FMUs to run: python (pythonfmu, "
                          f"{_shown(build_folder('python'))}/) or native (C, "
                          f"{_shown(build_folder('native'))}/); same results (default: "
                          "python; native with --fmi 3)")
    run.add_argument("--fmi", choices=FMI_VERSIONS, default="2",
                     help="FMI version of the FMUs: 2 (FMI 2.0) or 3 (FMI 3.0 co-simulation, "
                          "the native models' FMUs of python scripts/build_fmus.py --fmi 3; "
                          "no pythonfmu FMI 3.0 build, docs/pythonfmu3.md) (default: "
                          "%(default)s)")
    run.add_argument("--scheduled", action="store_true",
                     help="with --fmi 3: run the controller FMU by FMI 3.0 Scheduled "
                          "Execution (its clock decide activated every T_y) instead of "
                          "stepping it; the same numbers, into out/fmi3_scheduled/")
    run.add_argument("--plant", choices=PLANT_MODELS, default="linear",
                     help=PLANT_HELP + " (default: %(default)s)")
    run.add_argument("--disturbance", choices=DISTRIBUTIONS, default="fixed",
                     help=DISTURBANCE_HELP + " (default: %(default)s, the paper's)")
    run.add_argument("--plant-fmu", default=None,
                     help=f"plant FMU to use (default: the --plant model's FMU of the --fmus "
                          f"build, {PLANT}.fmu for the linear plant)")
    run.add_argument("--controller-fmu", default=None,
                     help=f"controller FMU to use (default: {CONTROLLER}.fmu of the --fmus "
                          f"build)")
    run.add_argument("--readme", default=None, metavar="PATH",
                     help="with 'run all': also copy the claims table into this README "
                          f"(between its markers) and draw Fig. 13 into {README_FIGURE} beside "
                          "it")
    run.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    _sweep_parser(sub)
    _lottery_parser(sub)
    return parser


def _lottery_parser(sub):
    lottery = sub.add_parser(
        "lottery", help="both laws against the impulse's size, noise-free, on a fine grid",
        description="Run the proposed and the conventional law of a scenario without sensor "
                    "noise over a grid of impulses J at a few plant delays L; per run the RMSE "
                    "(2-4 s), whether it settles, the G+ / G- quanta, the rest offset "
                    "predicted from the net air and the measured one. Writes lottery.csv, "
                    "lottery.json and lottery.png (docs/studies.md, \"The lottery\").")
    lottery.add_argument("--scenario", default="experiment",
                         help="a closed-loop scenario with cases proposed and conventional "
                              "(default: %(default)s, the settings of Tab. 1; impulse: Fig. 13)")
    lottery.add_argument("--impulses", default="0.2:1.5:0.01", metavar="LO:HI:STEP",
                         help="the impulse grid [N s] (default: %(default)s)")
    lottery.add_argument("--delays", default="0.015,0.02,0.025,0.03", metavar="L1,L2,...",
                         help="plant delays L [s], multiples of 5 ms (default: %(default)s)")
    lottery.add_argument("--fmus", choices=BUILDS, default=None,
                         help="which build of the FMUs (default: native for the engine c, "
                              "python for the engine fmu)")
    lottery.add_argument("--engine", choices=ENGINES, default="c", help=ENGINE_HELP)
    lottery.add_argument("--out", default=None, metavar="FOLDER",
                         help=f"output folder (default: {DEFAULT_OUT}/lottery/SCENARIO)")


def _grid(text, flag):
    """``LO:HI:STEP`` as the grid's points (HI included), or UsageError."""
    parts = text.split(":")
    try:
        lo, hi, step = (float(p) for p in parts)
    except ValueError:
        raise UsageError(f"{flag} {text}: expected LO:HI:STEP, e.g. 0.2:1.5:0.01") from None
    if not (step > 0 and hi >= lo) or not all(map(math.isfinite, (lo, hi, step))):
        raise UsageError(f"{flag} {text}: the range is empty (need HI >= LO and STEP > 0)")
    count = int(round((hi - lo) / step)) + 1
    if count > 100000:
        raise UsageError(f"{flag} {text}: {count} points; give a coarser STEP")
    return [round(lo + k * step, 12) for k in range(count)]


def _lottery(args, argv):
    from cosim.host.engines import make_engine
    from cosim.host.fmus import FmuPair
    from cosim.paper.runner import text_progress
    from cosim.provenance import describe_fmu as describe, git_state, package_versions
    from cosim.studies.lottery import LotteryError, run_lottery, write_outputs
    impulses = _grid(args.impulses, "--impulses")
    try:
        delays = [float(d) for d in args.delays.split(",") if d.strip()]
    except ValueError:
        raise UsageError(f"--delays {args.delays}: expected numbers [s], e.g. 0.02,0.025") \
            from None
    build = _engine_build(args.engine, args.fmus)
    fmus = library = None
    try:
        if args.engine == "c":
            library = _loop_library()
            fmus = FmuPair(*_built(build))
            engine = make_engine("c", fmus.plant, fmus.controller, library=library)
        elif args.engine == "fmu":
            fmus = FmuPair(*_built(build))
            engine = make_engine("fmu", fmus.plant, fmus.controller)
        else:
            engine = make_engine("inprocess")
        out = Path(args.out) if args.out else lottery_folder(args.scenario)
        total = len(impulses) * len(delays) * 2
        progress = text_progress() if sys.stderr.isatty() else None
        try:
            rows = run_lottery(engine, args.scenario, impulses, delays, progress=progress)
        except LotteryError as exc:
            raise UsageError(str(exc)) from None
        origin = {"command": shlex.join(["cosim", *argv]), "engine": args.engine,
                  "fmus": None if fmus is None else {r: describe(getattr(fmus, r))
                                                     for r in ("plant", "controller")},
                  **({"loop_library": _library_text(library)} if library else {}),
                  "versions": package_versions(), "git": git_state()}
        paths = write_outputs(rows, out, provenance=origin)
    finally:
        if fmus is not None:
            fmus.close()
    print(f"lottery {args.scenario}: {total} runs -> {paths['csv'].parent}")


SWEEP_EPILOG = f"""\
examples:
  cosim sweep studies/robustness_reduced.toml
  cosim sweep --scenario experiment --methods proposed,conventional \\
      --param controller.dV_threshold=-1e6,-1.5e5,0 --seeds 100 --name threshold
  cosim sweep studies/disturbance.toml --engine fmu --fmus python   # through fmpy
  cosim sweep studies/robustness.toml --scheduler tls://10.0.0.5:8786 \\
      --tls-ca-file ca.pem --tls-cert client.pem --tls-key client.key
  cosim sweep studies/nonlinear.toml              # linear and nonlinear plant cells

Without --scheduler the command starts a local Dask cluster, one worker process
per core, listening on 127.0.0.1 only. A Dask scheduler runs whatever code a
client sends: a tls:// scheduler takes only clients with a certificate of its
CA (--tls-ca-file, --tls-cert, --tls-key, required); a tcp:// one runs code as
its workers' user for anyone who can reach its port (a trusted private network
or an SSH tunnel only). Certificates and the cluster's commands: docs/studies.md,
"The cluster". Results go to {DEFAULT_STUDIES}/NAME/results.sqlite (one row per run)
with a summary; running the same study again computes only the runs the store
lacks (after Ctrl-C, a lost worker, a grown grid or more seeds).
The plant model is the study's plant key or a grid axis (plant = ["linear",
"nonlinear"]); --plant replaces the study's. Every plant model's FMU is the
--fmus build's. The engine c (the default) runs the native FMUs with the
master's loop in C, a whole run per call (build/fmus/native/cosim_loop.so);
--engine fmu runs the same FMUs (or, with --fmus python, the pythonfmu ones)
through fmpy with the loop in Python: the same numbers for the native FMUs,
and the same run ids (a study stored by one engine is found by the other).
The study file format: docs/studies.md.
"""


def _sweep_parser(sub):
    sweep = sub.add_parser(
        "sweep", help="run a study (a grid of parameters x methods x seeds) on Dask",
        description="Run a study on a Dask cluster: every method of a base scenario in every "
                    "cell of a parameter grid, with many noise seeds; one row per run in a "
                    "SQLite store, then the summary (means and confidence intervals).",
        epilog=SWEEP_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sweep.add_argument("study", nargs="?", metavar="STUDY.toml",
                       help="the study file (or give the short form: --scenario and --param)")
    short = sweep.add_argument_group("short form (a one-sub-grid study without a file)")
    short.add_argument("--scenario", help=f"base scenario: {', '.join(SCENARIOS)}")
    short.add_argument("--methods", default=None,
                       help="comma-separated case keys (default: every closed-loop case)")
    short.add_argument("--param", action="append", default=[], metavar="NAME=V1,V2,...",
                       help="a grid axis, e.g. controller.dV_threshold=-1e6,-1.5e5,0 "
                            "(repeatable: their product)")
    short.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                       help="a parameter fixed in every cell (repeatable)")
    short.add_argument("--metrics", default=None, help="comma-separated (default: all)")
    short.add_argument("--name", default=None, help="the study's name (its results folder)")
    sweep.add_argument("--seeds", type=int, default=None,
                       help="number of noise seeds per cell and method (short form default: "
                            "10; replaces the file's)")
    sweep.add_argument("--first-seed", type=int, default=None,
                       help="first seed (default 1: seeds 1..N, as cosim run's runs)")
    sweep.add_argument("--engine", choices=ENGINES, default=None,
                       help=ENGINE_HELP.replace("(default)", "(default: the study's, else c)"))
    sweep.add_argument("--fmus", choices=BUILDS, default=None,
                       help="which build of the FMUs (default: the study's; native for the "
                            "engine c)")
    sweep.add_argument("--plant", choices=PLANT_MODELS, default=None,
                       help=PLANT_HELP + " (default: the study's plant; not with a plant "
                            "axis in the grid)")
    sweep.add_argument("--plant-fmu", default=None,
                       help="plant FMU to use for the study's plant model (not with a plant "
                            "axis in the grid)")
    sweep.add_argument("--disturbance", choices=DISTRIBUTIONS, default=None,
                       help=DISTURBANCE_HELP + " (default: the study's, else uniform; not with "
                            "a disturbance axis in the grid)")
    sweep.add_argument("--controller-fmu", default=None, help="controller FMU to use")
    sweep.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="use this running Dask scheduler instead of a local cluster: "
                            "tls://host:8786 with the three --tls-* files, or tcp://host:8786 "
                            "on a trusted network only (whoever reaches it runs code on its "
                            "workers)")
    tls = sweep.add_argument_group("TLS (for --scheduler tls://...: all three, PEM files)")
    tls.add_argument("--tls-ca-file", default=None, metavar="CA.pem",
                     help="the CA that signed the scheduler's and the workers' certificates")
    tls.add_argument("--tls-cert", default=None, metavar="CERT.pem",
                     help="this client's certificate, signed by the CA the scheduler trusts")
    tls.add_argument("--tls-key", default=None, metavar="KEY.pem",
                     help="the private key of --tls-cert (unencrypted)")
    sweep.add_argument("--workers", type=int, default=None,
                       help="worker processes of the local cluster (default: one per core)")
    sweep.add_argument("--chunk", type=int, default=None, help="runs per Dask task "
                       "(default: up to 100 for the engine c, 25 for the others)")
    sweep.add_argument("--out", default=None, metavar="FOLDER",
                       help=f"the study's folder (default: {DEFAULT_STUDIES}/NAME)")
    sweep.add_argument("--no-figures", action="store_true",
                       help="skip the summary's PNG figures (its tables are the same)")


def _list():
    width = max(len(n) for n in SCENARIOS)
    for name, s in SCENARIOS.items():
        runs = f", {s.runs} runs per case" if s.runs > 1 else ""
        print(f"{name:<{width}}  {s.paper:<22} {s.summary}{runs}")


def _shown(path):
    try:
        return str(Path(path).relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def _safe(text):
    return re.sub(r"[^A-Za-z0-9._=+-]", "-", text)


def variant_folder(seed=0, settings=(), engine="fmu", fmus=None, build="python",
                   plant="linear", disturbance="fixed", fmi="2", scheduled=False):
    """Folder name (under ``out/``) of a run with non-default settings, or None for the defaults.

    Parameters
    ----------
    seed : int
        Base noise seed (default 0).
    settings : sequence of str
        The ``--set`` texts as given.
    engine : str
    fmus : tuple of str, optional
        Identity of FMUs other than the built ones (e.g. their GUIDs and paths).
    build : {"python", "native"}
        Which build's FMUs (``--fmus``); the pythonfmu build is the default.
    plant : {"linear", "nonlinear"}
        The plant model (``--plant``); the linear plant is the default.
    disturbance : {"fixed", "uniform"}
        The impulse's distribution (``--disturbance``); the paper's fixed
        impulse is the default.
    fmi : {"2", "3"}
        The FMUs' FMI version (``--fmi``); FMI 3.0 FMUs are native builds only,
        so ``"fmi3"`` stands for both (``build`` is not named beside it).
    scheduled : bool
        The controller by FMI 3.0 Scheduled Execution (``--scheduled``):
        ``"fmi3_scheduled"``.

    Returns
    -------
    str or None
        E.g. ``"seed100"``, ``"set-impulse=0.5"``, ``"inprocess_seed3"``,
        ``"native_seed100"``, ``"nonlinear"``, ``"uniform"``, ``"fmi3"``.
    """
    parts = [plant] if plant != "linear" else []
    if disturbance != "fixed":
        parts.append(disturbance)
    if engine != "fmu":
        parts.append(engine)
    if fmi != "2":
        parts.append(f"fmi{fmi}")
        if scheduled:
            parts.append("scheduled")
    elif build != "python":
        parts.append(build)
    if seed:
        parts.append(f"seed{seed}")
    if settings:
        text = "+".join(sorted(_safe(item.replace(" ", "")) for item in settings))
        if len(text) > 60:
            text = hashlib.sha1(text.encode()).hexdigest()[:10]
        parts.append(f"set-{text}")
    if fmus:
        parts.append("fmus-" + hashlib.sha1("|".join(fmus).encode()).hexdigest()[:10])
    return "_".join(parts) or None


def _run(args, argv):
    if args.scenario != "all" and args.scenario not in SCENARIOS:
        raise UsageError(f"unknown scenario {args.scenario!r}; scenarios: "
                         f"{', '.join(SCENARIOS)}, or all")
    names = list(SCENARIOS) if args.scenario == "all" else [args.scenario]
    if args.plant_fmu and args.plant != "linear":
        raise UsageError(f"--plant {args.plant} chooses the built {args.plant} plant FMU and "
                         f"--plant-fmu names one: drop one or the other")
    chosen = [flag for flag, value in (("--plant-fmu", args.plant_fmu),
                                       ("--controller-fmu", args.controller_fmu)) if value]
    if args.scheduled and (args.engine != "fmu" or args.fmi != "3"):
        raise UsageError("--scheduled runs the controller by FMI 3.0 Scheduled Execution: "
                         "give it with --fmi 3 (and the engine fmu)")
    if args.engine == "inprocess" and args.fmi != "2":
        chosen.insert(0, f"--fmi {args.fmi}")
    if args.engine == "inprocess" and args.fmus is not None:
        chosen.insert(0, f"--fmus {args.fmus}")
    if args.engine == "inprocess" and chosen:
        raise UsageError(f"{' and '.join(chosen)} choose{'s' if len(chosen) == 1 else ''} FMUs, "
                         f"but --engine inprocess runs the "
                         f"Python cores without any FMU: drop one or the other")
    args.fmus = _run_build(args)
    if args.readme and args.scenario != "all":
        raise UsageError(f"--readme refreshes the README's table from every scenario: use it "
                         f"with 'run all', not with a single scenario ({args.scenario})")
    # Imported once the command line is known to be right: a mistake is told at once.
    from cosim.paper.runner import check_output_folder, run_scenario, text_progress
    from cosim.provenance import describe_fmu
    from cosim.report import update_readme, write_report
    from cosim.report.readme import update_figure
    from plant_fmu.parameters import plant_defaults
    fmus = None
    try:
        if args.engine == "fmu":
            if args.fmi == "3":
                from cosim.host.fmi3 import Fmu3Pair as FmuPair
            else:
                from cosim.host.fmus import FmuPair
            plant, controller = _fmu_paths(args)
            fmus = (FmuPair(plant, controller, scheduled=True) if args.scheduled
                    else FmuPair(plant, controller))
            overrides = parse_settings(args.set, fmus.parameters("plant"),
                                       fmus.parameters("controller"))
        else:
            overrides = parse_settings(args.set, plant_defaults(args.plant))
        _check_applicable(names, overrides)
        disturbance = Disturbance(args.disturbance)
        _check_runs(names, overrides, disturbance,
                    fmus.parameters("plant") if fmus else plant_defaults(args.plant),
                    args.plant if fmus is None else plant_model_of(
                        describe_fmu(fmus.plant)["model_name"]))
        variant = _variant(args, fmus, overrides)
        if args.readme and variant is not None:
            raise UsageError(f"--readme copies the main job's table, made with the default "
                             f"settings; this run is {variant!r}: drop --readme (its report "
                             f"is report.md in the output folder)")
        out = (Path(args.out) if args.out is not None else
               Path(DEFAULT_OUT) if variant is None else Path(DEFAULT_OUT) / variant)
        for name in names:
            check_output_folder(out, name)
        command = shlex.join(["cosim", *argv])
        for name in names:
            scenario = SCENARIOS[name]
            total = len(scenario.cases) * scenario.runs
            # A progress bar on a terminal only: piped, stderr carries nothing but errors.
            progress = text_progress() if total > 2 and sys.stderr.isatty() else None
            result = run_scenario(scenario, out, args.engine, fmus, args.seed, overrides,
                                  progress, figures=not args.no_figures, command=command,
                                  plant_model=args.plant, disturbance=disturbance)
            verdicts = [c["holds"] for c in result.metrics["claims"]]
            print(f"{name}: {len(result.runs)} runs -> {result.folder}; claims hold: "
                  f"{sum(v is True for v in verdicts)}/{sum(v is not None for v in verdicts)}")
    finally:
        if fmus is not None:
            fmus.close()
    report = write_report(out)
    print(f"report: {report}")
    if args.readme:
        update_readme(args.readme, out)
        print(f"updated the report table in {args.readme}")
        figure = update_figure(args.readme, out)
        print(f"drew Fig. 13 into {figure}")


def _check_runs(names, overrides, disturbance, defaults, model):
    """One line before any run: an impulse time outside a run, a valve lag longer than L."""
    from cosim.paper.runner import check_run
    for name in names:
        for case in SCENARIOS[name].cases:
            plant = {**defaults, **case.plant, **overrides.get("plant", {})}
            try:
                check_run(plant, case.schedule, disturbance, model, case.controller is not None,
                          "--disturbance")
            except ValueError as exc:
                raise UsageError(f"{name}, case {case.key}: {exc}") from None


def _check_applicable(names, overrides):
    from cosim.paper.runner import not_applicable
    unused = {name: not_applicable(SCENARIOS[name], overrides) for name in names}
    for item in sorted({i for items in unused.values() for i in items}):
        without = [n for n in names if item in unused[n]]
        if len(without) == len(names):
            which = (f"scenario {names[0]!r} is open loop" if len(names) == 1
                     else "these scenarios are open loop")
            raise UsageError(f"--set {item}: {which} (no controller), so the setting would "
                             f"be ignored")
        print(f"cosim: note: --set {item} does not apply to {', '.join(without)} (open loop, "
              f"no controller); its metrics.json records that", file=sys.stderr)
    _check_exclusive(names, overrides, unused)


def _check_exclusive(names, overrides, unused):
    """A note per case that skips an override its own settings exclude; an error if all do."""
    from cosim.paper.runner import EXCLUSIVE, not_applicable_cases
    skipped = {name: not_applicable_cases(SCENARIOS[name], overrides) for name in names}
    items = sorted({i for cases in skipped.values() for items in cases.values() for i in items})
    for item in items:
        bare = item.split(".", 1)[1]
        why = next(text for name, _, _, _, text in EXCLUSIVE if name == bare)
        where = [f"{name}/{key}" for name, cases in skipped.items()
                 for key, items in cases.items() if item in items]
        # The cases that take it: closed loop, and not skipping it.
        takers = [n for n in names if item not in unused[n] and any(
            c.controller is not None and c.key not in skipped[n]
            for c in SCENARIOS[n].cases)]
        value = overrides["controller"][bare]
        text = f"{item}={str(value).lower() if isinstance(value, bool) else value}"
        if not takers:
            raise UsageError(f"--set {text}: {why}, and every closed-loop case here has "
                             f"that setting ({', '.join(where)}), so it would be ignored")
        print(f"cosim: note: --set {text} does not apply to {', '.join(where)} ({why}): "
              f"those cases run without it; their metrics.json records that", file=sys.stderr)


def _run_build(args):
    """The FMUs' build of ``cosim run`` (``--fmus``, by default the ``--fmi`` version's), or
    UsageError: FMI 3.0 FMUs are native builds only."""
    if args.engine == "inprocess":
        return "python"                 # no FMUs (any --fmus or --fmi is refused before)
    if args.fmi == "3":
        if args.fmus == "python":
            raise UsageError("--fmi 3 --fmus python: there is no pythonfmu FMI 3.0 build "
                             "(pythonfmu3 fails the conformance tests, docs/pythonfmu3.md); "
                             "--fmi 3 runs the native FMI 3.0 FMUs: drop --fmus python")
        return "native"
    return args.fmus or "python"


def _engine_build(engine, fmus):
    """The FMUs' build of an engine given ``--fmus`` (None if not given), or UsageError."""
    if engine == "c":
        if fmus == "python":
            raise UsageError("--fmus python: the engine c steps the native FMUs; for the "
                             "pythonfmu FMUs give --engine fmu --fmus python")
        return "native"
    if engine == "inprocess":
        if fmus:
            raise UsageError(f"--fmus {fmus} chooses FMUs, but the engine inprocess runs the "
                             f"Python cores without any FMU: drop one or the other")
        return None
    return fmus or "python"


def _loop_library():
    """The engine c's library of the build (build/fmus/native/), loaded; or an error saying so."""
    from cosim.host.native_loop import LoopLibrary
    path = loop_library_path()
    if not path.is_file():
        raise FileNotFoundError(f"no C loop library at {path} (the engine c's); build it with "
                                f"python scripts/build_fmus.py, or give --engine fmu")
    return LoopLibrary(path)


def _library_text(library):
    """The engine c's library for a provenance: its path and SHA-256."""
    return {"path": str(library.path),
            "sha256": hashlib.sha256(library.path.read_bytes()).hexdigest()}


def _built(build, plant="linear", other="--plant-fmu to give another plant FMU", fmi="2"):
    """The built plant (of model ``plant``) and controller FMUs of one build and FMI version.

    The FMI 3.0 FMUs (native builds) are in ``build/fmus/fmi3/``.
    """
    if build not in plant_fmu(plant).builds:
        raise UsageError(f"the {plant} plant has no native build (its FMU is pythonfmu only): "
                         f"use --fmus python, or {other}")
    if fmi == "3":
        from fmu_build.fmi3_build import fmi3_fmu_path
        root = build_folder("python")           # build/fmus, the FMI 3.0 FMUs in fmi3/
        return (fmi3_fmu_path(plant_fmu(plant).model, root),
                fmi3_fmu_path(CONTROLLER, root))
    return fmu_path(plant_fmu(plant).model, build), fmu_path(CONTROLLER, build)


def _fmu_paths(args):
    """The plant and controller FMU paths: the ``--fmus`` build's unless named."""
    if args.plant_fmu:
        return Path(args.plant_fmu), Path(args.controller_fmu or
                                          _built(args.fmus, fmi=args.fmi)[1])
    plant, controller = _built(args.fmus, args.plant, fmi=args.fmi)
    return plant, Path(args.controller_fmu or controller)


def _variant(args, fmus, overrides):
    """The settings' folder name, or None for the default settings (see variant_folder).

    The settling mode alone (``overrides`` :data:`SETTLING_ONLY`, every other setting the
    default) is :data:`cosim.layout.SETTLING`.
    """
    from cosim.provenance import describe_fmu
    given = None
    if fmus is not None:
        chosen = _fmu_paths(args)
        built = all(a.resolve() == b.resolve()
                    for a, b in zip(chosen, _built(args.fmus, args.plant, fmi=args.fmi)))
        if not built:
            given = tuple(f"{d['guid']}:{d['sha256']}" for d in
                          (describe_fmu(fmus.plant), describe_fmu(fmus.controller)))
    rest = (args.seed, args.engine, given, args.fmus if args.engine == "fmu" else "python",
            args.plant, args.disturbance, args.fmi if args.engine == "fmu" else "2")
    scheduled = bool(getattr(args, "scheduled", False))
    if (overrides == SETTLING_ONLY and not scheduled
            and variant_folder(rest[0], (), *rest[1:]) is None):
        return SETTLING
    return variant_folder(rest[0], args.set, *rest[1:], scheduled=scheduled)


def _sweep_study(args):
    """The study of a ``cosim sweep`` command line: the file's, or the short form's."""
    from dataclasses import replace

    from cosim.studies.study_file import load_study, short_form
    given = [flag for flag, value in (("--scenario", args.scenario), ("--param", args.param),
                                      ("--methods", args.methods), ("--set", args.set),
                                      ("--metrics", args.metrics)) if value]
    if args.study is not None and given:
        raise UsageError(f"give either a study file or the short form, not both: "
                         f"{args.study} and {given[0]}")
    if args.study is None and not (args.scenario and args.param):
        raise UsageError("give a study file (cosim sweep STUDY.toml) or the short form "
                         "(--scenario NAME --param NAME=V1,V2,...)")
    for flag, value, least in (("--seeds", args.seeds, 1), ("--first-seed", args.first_seed, 0),
                               ("--workers", args.workers, 1), ("--chunk", args.chunk, 1)):
        if value is not None and value < least:
            raise UsageError(f"{flag} {value}: expected an integer >= {least}")
    if args.study is not None:
        study = load_study(args.study, disturbance=args.disturbance)
        if args.seeds is not None or args.first_seed is not None:
            first = args.first_seed if args.first_seed is not None else study.seeds[0]
            count = args.seeds if args.seeds is not None else len(study.seeds)
            study = replace(study, seeds=tuple(range(first, first + count)))
        if args.name is not None:
            raise UsageError("--name names a short-form study; a study file has its own name")
    else:
        scenario = SCENARIOS.get(args.scenario)
        cases = scenario.cases if scenario else ()
        # Every closed-loop case; an open-loop scenario's cases, for the error to name.
        methods = args.methods or ",".join(
            [c.key for c in cases if c.controller is not None] or [c.key for c in cases])
        name = args.name or "-".join([args.scenario] + [p.split("=", 1)[0].split(".")[-1]
                                                        for p in args.param])
        study = short_form(name, args.scenario, methods, args.param,
                           seeds=10 if args.seeds is None else args.seeds,
                           first_seed=1 if args.first_seed is None else args.first_seed,
                           metrics=args.metrics, settings=args.set,
                           # the plant first: its parameters are checked against it
                           plant=args.plant or "linear",
                           disturbance=args.disturbance or "uniform")
    engine = args.engine or study.engine
    chosen = [flag for flag, value in (("--fmus", args.fmus), ("--plant-fmu", args.plant_fmu),
                                       ("--controller-fmu", args.controller_fmu)) if value]
    if engine == "inprocess" and chosen:
        raise UsageError(f"{chosen[0]} chooses FMUs, but the engine inprocess runs the Python "
                         f"cores without any FMU: drop one or the other")
    if engine == "c":
        _engine_build("c", args.fmus)
    study = _sweep_plant(study, args)
    if args.disturbance is not None and "disturbance" in study.parameters:
        raise UsageError(f"--disturbance {args.disturbance} replaces the distribution of every "
                         f"cell, but study {study.name!r} has a disturbance axis in its grid: "
                         f"drop --disturbance")
    build = (None if engine == "inprocess" else "native" if engine == "c"
             else (args.fmus or study.build or "python"))
    return replace(study, engine=engine, build=build)


def _sweep_plant(study, args):
    """The study with ``--plant``'s plant model; UsageError where a plant axis decides."""
    from cosim.studies.study import PLANT_AXIS
    axis = PLANT_AXIS in study.parameters
    for flag, value in (("--plant", args.plant), ("--plant-fmu", args.plant_fmu)):
        if value is not None and axis:
            raise UsageError(f"{flag} {value} replaces the plant of every cell, but study "
                             f"{study.name!r} has a plant axis in its grid (each cell has its "
                             f"own plant model): drop {flag}")
    return study if args.plant is None else study.with_plant(args.plant)


TLS_FLAGS = ("--tls-ca-file", "--tls-cert", "--tls-key")


def _sweep_security(args):
    """The client's TLS settings of a sweep (None without ``tls://``), or UsageError.

    A ``tls://`` scheduler needs all three files; they are for one only.
    """
    from cosim.studies.sweep import tls_security
    values = dict(zip(TLS_FLAGS, (args.tls_ca_file, args.tls_cert, args.tls_key)))
    given = [flag for flag, value in values.items() if value]
    address = args.scheduler
    if address is None:
        if given:
            raise UsageError(f"{given[0]} is for a tls:// scheduler (--scheduler "
                             f"tls://HOST:PORT); the local cluster listens on 127.0.0.1 only "
                             f"and takes none")
        return None
    if not address.lower().startswith("tls://"):
        if given:
            raise UsageError(f"{given[0]} is for a tls:// scheduler, not --scheduler "
                             f"{address}: write tls://{address.split('://')[-1]}")
        return None
    missing = [flag for flag, value in values.items() if not value]
    if missing:
        raise UsageError(f"--scheduler {address}: a tls:// scheduler needs "
                         f"{', '.join(TLS_FLAGS[:-1])} and {TLS_FLAGS[-1]} (missing: "
                         f"{', '.join(missing)})")
    return tls_security(*values.values())


def _sweep(args, argv):
    import importlib.util

    study = _sweep_study(args)
    security = _sweep_security(args)
    # Dask's client side and fmpy, once the command line is known to be right.
    from cosim.provenance import git_state, package_versions
    from cosim.studies.sweep import LibraryBlob, fmu_blobs, run_study
    blobs = library = None
    if study.engine in ("c", "fmu"):
        blobs = fmu_blobs(*_sweep_fmus(study, args))
        if study.engine == "c":
            _native_only(blobs)
            library = _loop_library()
            blobs = (*blobs, LibraryBlob.read(library.path))
        from dataclasses import replace

        # The build of the FMUs the --fmus build chose: the linear plant's, else the
        # controller's.
        shown = blobs[0].get("linear", blobs[1])
        study = replace(study, build=shown.build)
    folder = Path(args.out) if args.out is not None else Path(DEFAULT_STUDIES) / study.name
    if folder.exists() and not folder.is_dir():
        raise NotADirectoryError(f"cannot write the study to {folder}: it is a file")
    store = folder / STORE
    provenance = {"command": shlex.join(["cosim", *argv]), "versions": package_versions(),
                  "git": git_state(), "scheduler": args.scheduler or "local",
                  "fmus": None if blobs is None else _described(study, blobs),
                  **({"loop_library": _library_text(library)} if library else {})}
    print(f"sweep {study.name}: {study.n_runs} runs ({_count(study.cells, 'cell')} x "
          f"{_count(study.methods, 'method')} x {_count(study.seeds, 'seed')}), engine "
          f"{study.engine}{_fmus_text(study, blobs)}; {_plants_text(study)}", flush=True)
    result = run_study(study, store, blobs, scheduler=args.scheduler, workers=args.workers,
                       chunk=args.chunk, provenance=provenance, security=security)
    rate = (f", {60 * result.computed / result.seconds:.0f} runs/min on {result.workers} "
            f"workers" if result.seconds > 0 and result.computed else "")
    print(f"sweep {study.name}: {result.computed} runs computed in {result.seconds:.1f} s"
          f"{rate}; {result.stored_before} were stored already; {result.failed} failed "
          f"-> {store}")
    if importlib.util.find_spec("cosim.studies.summary") is None:
        print("cosim: note: no summary (cosim.studies.summary is not installed)", file=sys.stderr)
        return
    from cosim.studies.summary import write_summary
    summary = write_summary(study, result.rows, folder, figures=not args.no_figures)
    print(f"summary: {summary}")


def _sweep_fmus(study, args):
    """``({plant model: path}, controller path)`` of a sweep: one plant FMU per plant model.

    Every plant model's FMU and the controller are the study's build's (``--fmus``;
    a plant model without that build would take its pythonfmu FMU). ``--plant-fmu``
    replaces the study-level plant model's FMU.
    """
    plants = {model: fmu_path(plant_fmu(model).model,
                              study.build if has_native(model) else "python")
              for model in study.plant_models}
    if args.plant_fmu:
        plants[study.plant] = Path(args.plant_fmu)
    return plants, Path(args.controller_fmu or fmu_path(CONTROLLER, study.build))


def _native_only(blobs):
    """UsageError unless every FMU of ``blobs`` (plants, controller) is a native build."""
    plants, controller = blobs[0], blobs[1]
    for what, blob in [*((f"{m} plant", b) for m, b in plants.items()),
                       ("controller", controller)]:
        if blob.build != "native":
            raise UsageError(f"the {what} FMU {blob.name} is a {blob.build} build: the engine c "
                             f"steps native FMUs only; give --engine fmu to run it")


def _described(study, blobs):
    """The FMUs of a sweep for its provenance: ``plants`` by model, ``controller``, ``plant``."""
    def text(b):
        return {"name": b.name, "guid": b.guid, "sha256": b.sha256, "build": b.build}
    plants, controller = blobs[0], blobs[1]
    out = {"plants": {m: text(b) for m, b in plants.items()}, "controller": text(controller)}
    if study.plant in plants:            # as before plant models: the study-level plant's
        out["plant"] = out["plants"][study.plant]
    return out


def _fmus_text(study, blobs):
    """``, native FMUs`` for the start line, or each FMU's build where they differ."""
    if blobs is None:
        return ""
    plants, controller = blobs[0], blobs[1]
    if len({b.build for b in plants.values()} | {controller.build}) == 1:
        return f", {controller.build} FMUs"
    # E.g. a study with --plant-fmu of another build than the controller's.
    parts = [f"{m} plant {b.build}" + ("" if has_native(m) else " (no native build)")
             for m, b in plants.items()]
    return ", FMUs: " + ", ".join(parts + [f"controller {controller.build}"])


def _plants_text(study):
    """``plant linear`` or ``plant models linear, nonlinear (grid axis)`` for the start line."""
    from cosim.studies.study import PLANT_AXIS
    models = study.plant_models
    if PLANT_AXIS in study.parameters:
        return f"plant model{'s' if len(models) > 1 else ''} {', '.join(models)} (grid axis)"
    return f"{study.plant} plant"


def _count(items, word):
    return f"{len(items)} {word}{'' if len(items) == 1 else 's'}"


def _export(args):
    from cosim.export.systems import OSP_FMI3_REFUSED, export_systems
    if args.fmu_dir and args.plant != "linear":
        raise UsageError(f"--fmu-dir packs the FMUs of a folder and --plant {args.plant} a "
                         f"built set: drop one or the other")
    if args.fmi == "3" and args.fmus == "python":
        raise UsageError("--fmi 3 --fmus python: there is no pythonfmu FMI 3.0 build "
                         "(docs/pythonfmu3.md); --fmi 3 packs the native FMI 3.0 FMUs: drop "
                         "--fmus python")
    args.fmus = args.fmus or ("native" if args.fmi == "3" else "python")
    if args.fmu_dir:
        folder = Path(args.fmu_dir)
    elif args.fmi == "3":
        folder = _built(args.fmus, args.plant, fmi="3")[0].parent
    else:
        folder = build_folder(args.fmus)
    plant = (f"{PLANT}.fmu" if args.fmu_dir else
             _built(args.fmus, args.plant, "--fmu-dir to pack the FMUs of a folder",
                    fmi=args.fmi)[0].name)
    transition = rate_transition_fmu().model
    fmus = {PLANT: folder / plant, CONTROLLER: folder / f"{CONTROLLER}.fmu",
            transition: folder / f"{transition}.fmu"}
    for name, path in fmus.items():
        if not path.is_file():
            hint = ("" if args.fmu_dir else
                    "; build the FMUs with python scripts/build_fmus.py"
                    + (" --fmi 3" if args.fmi == "3" else ""))
            raise FileNotFoundError(f"no {name} FMU at {path}{hint}")
    if args.out is not None:
        out = Path(args.out)
    else:
        build = (None if args.fmu_dir else f"fmi{args.fmi}" if args.fmi != "2" else
                 args.fmus if args.fmus != "python" else None)
        parts = [p for p in (args.plant if args.plant != "linear" else None, build) if p]
        out = Path(DEFAULT_SYSTEM).joinpath(*parts)
    ssp, osp = export_systems(out, fmus)
    if osp is None:
        print(f"wrote {ssp} (FMI 3.0 FMUs; no osp/: {OSP_FMI3_REFUSED})")
    else:
        print(f"wrote {ssp} and {osp}/ (OspSystemStructure.xml per case)")


def main(argv=None):
    """Entry point; returns the exit status.

    0 on success, 1 when a run fails (an FMU's refusal, a bad file), 2 for a
    command-line mistake, 130 after Ctrl-C. Every failure is one line on
    stderr, ``cosim: ...``; an interrupted run keeps the previous results.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = _parser()
    args = parser.parse_args(argv)
    own_handler = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, raise_interrupt) if own_handler else None
    try:
        if args.command == "list":
            _list()
        elif args.command == "export":
            _export(args)
        elif args.command == "run":
            _run(args, argv)
        elif args.command == "sweep":
            _sweep(args, argv)
        elif args.command == "lottery":
            _lottery(args, argv)
        else:
            parser.print_help()
            return 2
    except KeyboardInterrupt:
        own_handler = False         # SIGINT stays ignored: the process is on its way out
        print("cosim: interrupted", file=sys.stderr)
        return 130
    except (UsageError, StudyError) as exc:
        print(f"cosim: {_one_line(exc)}", file=sys.stderr)
        return 2
    except SweepError as exc:
        print(f"cosim: {_one_line(exc)}", file=sys.stderr)
        return 1
    except (FmuCallError, FmuFileError, ReportError, FileNotFoundError, NotADirectoryError,
            PermissionError) as exc:
        print(f"cosim: {_one_line(exc)}", file=sys.stderr)
        return 1
    except (ValueError, KeyError, OSError) as exc:
        print(f"cosim: {type(exc).__name__}: {_one_line(exc)}", file=sys.stderr)
        return 1
    finally:
        if own_handler:
            signal.signal(signal.SIGINT, previous)
    return 0


def _one_line(exc):
    text = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
    return " ".join(str(text).split())
