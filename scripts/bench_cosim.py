"""Co-simulation speed, measured side by side in one run.

Usage: python scripts/bench_cosim.py [--repeat N] [--plant-seconds S]

Times, interleaved and repeated (median of N):

- the 5 s `impulse` closed loop (proposed method) through the two FMUs with
  fmpy, instantiation and termination included, once with the pythonfmu
  builds and once with the native (C) builds;
- the same loop on the in-process Python cores;
- the same loop with the nonlinear physical plant
  (PneumaticIsolationTableNonlinear) in place of the linear one, through the
  pythonfmu FMUs, through the native FMUs and on the in-process cores;
- the plant FMU in open loop, and a bare FMU with the same interface that
  does nothing per step, driven by the same master code: for the pythonfmu
  build a bare pythonfmu FMU, for the native build a bare C FMU built with
  the same native FMI layer (scripts/bench_support/model.c); the nonlinear
  plant FMU in the same open loop, both builds (one 5 ms supply pulse, the
  ball's impulse at 1 s: mostly near the equilibrium, where its integrator is
  exact on the linear part and cheapest; the closed loop shows its cost under
  control);
- then the closed loop again on a busy machine: the benchmark starts
  ``--busy`` processes that each keep a core busy with a numpy loop, times
  the loop with the BLAS library pinned to one thread (as the FMUs and the
  master do, fmu_support/threads.py) and, interleaved, with BLAS back at its
  default thread count (what it was before the pinning), and stops them.

and prints the real-time factor through the FMUs, idle and busy side by side
(target >= 100 idle), the native builds' real-time factor next to it (target
>= 500), the real-time factor with the nonlinear plant (target >= 20), the
ratio of the FMU loop to the in-process loop, each plant FMU's cost per tick
relative to its bare FMU's (pythonfmu: target <= 2; native: <= 1.5), the
nonlinear plant FMU's cost per tick in microseconds and relative to the
linear plant FMU's and to the bare FMU's, and the native nonlinear plant's
beside the pythonfmu one: the closed loop's real-time factor (target >= 300),
its ratio to the pythonfmu nonlinear loop's, and its cost per tick relative to
the native linear plant's (target <= 3).
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from threadpoolctl import threadpool_limits

from cosim.host.fmi import ExtractedFmu
from cosim.host.fmus import run_cosim
from cosim.host.inprocess import run_inprocess
from cosim.host.interface import PLANT_OUTPUTS
from cosim.host.schedule import Schedule
from cosim.paper.scenarios import SCENARIOS, Pulse
from fmu_build.catalogue import CATALOGUE, NativeSources
from fmu_build.native_build import build_native_all, build_native_fmu
from fmu_build.python_build import build_all
from fmu_support.threads import blas_threads

BENCH_SUPPORT = Path(__file__).resolve().parent / "bench_support"
REPO = BENCH_SUPPORT.parents[1]
# The bare C FMU: the plant's variable table (plant_fmu.slave), a model.c that does nothing.
BARE_NATIVE = replace(CATALOGUE["PneumaticIsolationTable"],
                      readme=str((BENCH_SUPPORT / "README.md").relative_to(REPO)),
                      native=NativeSources(str(BENCH_SUPPORT.relative_to(REPO))))

# One busy core per process: numpy work on one BLAS thread, never ending.
BUSY_LOOP = """
import numpy as np
a = np.random.default_rng(0).random((64, 64))
while True:
    a = np.tanh(a @ a)
"""

BARE_SLAVE = '''\
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class BareTable(Fmi2Slave):
    """The plant's interface (input u, its nine outputs) and nothing else."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        for name in {outputs!r}:
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous))

    def do_step(self, current_time, step_size):
        return True
'''


def build_bare(folder):
    from pythonfmu.builder import FmuBuilder
    script = Path(folder) / "BareTable.py"
    script.write_text(BARE_SLAVE.format(outputs=PLANT_OUTPUTS))
    return FmuBuilder.build_FMU(script, dest=folder)


def timed(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def busy_machine(n):
    """Start ``n`` processes that each keep one core busy; returns them (stop with ``idle``)."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    procs = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP], env=env) for _ in range(n)]
    time.sleep(1.0)                   # let them start and load numpy
    return procs


def idle(procs):
    for p in procs:
        p.kill()
    for p in procs:
        p.wait()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="repetitions (median reported)")
    parser.add_argument("--plant-seconds", type=float, default=20.0,
                        help="simulated time of the open-loop plant runs [s]")
    parser.add_argument("--busy", type=int, default=2,
                        help="busy processes for the busy-machine rows (default: %(default)s)")
    args = parser.parse_args(argv)
    default_threads = max(blas_threads().values(), default=1)   # before anything pins them
    with tempfile.TemporaryDirectory() as tmp:
        fmus = build_all(Path(tmp) / "fmus")
        native = build_native_all(Path(tmp) / "native", ["PneumaticIsolationTable",
                                                         "PneumaticIsolationTableNonlinear",
                                                         "MultirateMPCController"])
        bare_path = build_bare(tmp)
        bare_native_path = build_native_fmu(BARE_NATIVE, Path(tmp) / "bare_native")
        plant = ExtractedFmu(fmus["PneumaticIsolationTable"])
        nonlinear = ExtractedFmu(fmus["PneumaticIsolationTableNonlinear"])
        controller = ExtractedFmu(fmus["MultirateMPCController"])
        bare = ExtractedFmu(bare_path)
        native_plant = ExtractedFmu(native["PneumaticIsolationTable"])
        native_controller = ExtractedFmu(native["MultirateMPCController"])
        native_nonlinear = ExtractedFmu(native["PneumaticIsolationTableNonlinear"])
        bare_native = ExtractedFmu(bare_native_path)
        case = next(c for c in SCENARIOS["impulse"].cases if c.key == "proposed")
        horizon = case.schedule.stop_time - case.schedule.start_time
        open_loop = Schedule(stop_time=args.plant_seconds)
        pulses = Pulse(0.1, 0.005)
        ticks = open_loop.n_ticks
        closed = lambda: run_cosim(case.schedule, plant, controller, case.plant, case.controller)
        jobs = {
            "closed loop, FMUs": closed,
            "closed loop, native FMUs": lambda: run_cosim(case.schedule, native_plant,
                                                          native_controller, case.plant,
                                                          case.controller),
            "closed loop, in-process": lambda: run_inprocess(case.schedule, case.plant,
                                                             case.controller),
            "closed loop, nonlinear plant FMU": lambda: run_cosim(case.schedule, nonlinear,
                                                                  controller, case.plant,
                                                                  case.controller),
            "closed loop, native nonlinear plant FMU": lambda: run_cosim(
                case.schedule, native_nonlinear, native_controller, case.plant, case.controller),
            "closed loop, nonlinear in-process": lambda: run_inprocess(
                case.schedule, case.plant, case.controller, plant_model="nonlinear"),
            "plant FMU, open loop": lambda: run_cosim(open_loop, plant, open_loop_u=pulses),
            "nonlinear plant FMU, open loop": lambda: run_cosim(open_loop, nonlinear,
                                                                open_loop_u=pulses),
            "bare FMU, open loop": lambda: run_cosim(open_loop, bare, open_loop_u=pulses),
            "native plant FMU, open loop": lambda: run_cosim(open_loop, native_plant,
                                                             open_loop_u=pulses),
            "bare C FMU, open loop": lambda: run_cosim(open_loop, bare_native,
                                                       open_loop_u=pulses),
            "native nonlinear plant FMU, open loop": lambda: run_cosim(
                open_loop, native_nonlinear, open_loop_u=pulses),
        }
        for job in jobs.values():          # warm up: imports, caches
            job()
        pinned = max(blas_threads().values(), default=1)
        samples = {name: [] for name in jobs}
        for _ in range(args.repeat):       # interleaved, so drifts in machine load hit all alike
            for name, job in jobs.items():
                samples[name].append(timed(job))
        busy = {"pinned": [], "default": []}
        procs = busy_machine(args.busy)
        try:
            for _ in range(args.repeat):
                busy["pinned"].append(timed(closed))
                # The FMUs and the master pin once per process: undo it for this run only.
                with threadpool_limits(default_threads, user_api="blas"):
                    busy["default"].append(timed(closed))
        finally:
            idle(procs)
        t = {name: statistics.median(v) for name, v in samples.items()}
        tb = {name: statistics.median(v) for name, v in busy.items()}
        for f in (plant, nonlinear, controller, bare, native_plant, native_controller,
                  bare_native, native_nonlinear):
            f.cleanup()
    per_tick = {k: t[k] / ticks * 1e6 for k in t if "open loop" in k}
    print(f"median of {args.repeat} interleaved runs; BLAS threads: {pinned} (pinned), "
          f"{default_threads} (default)")
    print(f"{'run':<44} {'wall time':>12}")
    for name, value in t.items():
        print(f"{name:<44} {value * 1e3:>9.1f} ms")
    print(f"{f'closed loop, FMUs, {args.busy} busy processes':<44} {tb['pinned'] * 1e3:>9.1f} ms")
    print(f"{'  ... BLAS at its default thread count':<44} {tb['default'] * 1e3:>9.1f} ms")
    rtf = horizon / t["closed loop, FMUs"]
    print()
    print("| measure | value | target |")
    print("|---|---|---|")
    print(f"| real-time factor of the {horizon:g} s impulse loop through the FMUs, idle machine "
          f"/ {args.busy} busy processes | {rtf:.0f} / {horizon / tb['pinned']:.0f} | >= 100 idle |")
    print(f"| ... busy, with BLAS at its default {default_threads} threads (no pinning) | "
          f"{horizon / tb['default']:.0f} | - |")
    print(f"| real-time factor of the same loop through the native (C) FMUs, idle machine | "
          f"{horizon / t['closed loop, native FMUs']:.0f} | >= 500 |")
    print(f"| FMU loop / in-process loop (pythonfmu / native) | "
          f"{t['closed loop, FMUs'] / t['closed loop, in-process']:.2f} / "
          f"{t['closed loop, native FMUs'] / t['closed loop, in-process']:.2f} | - |")
    print(f"| plant FMU per tick / bare pythonfmu FMU per tick | "
          f"{per_tick['plant FMU, open loop']:.1f} us / {per_tick['bare FMU, open loop']:.1f} us = "
          f"{per_tick['plant FMU, open loop'] / per_tick['bare FMU, open loop']:.2f} | <= 2 |")
    print(f"| native plant FMU per tick / bare C FMU per tick | "
          f"{per_tick['native plant FMU, open loop']:.2f} us / "
          f"{per_tick['bare C FMU, open loop']:.2f} us = "
          f"{per_tick['native plant FMU, open loop'] / per_tick['bare C FMU, open loop']:.2f} | "
          f"<= 1.5 |")
    nl_tick, lin_tick = per_tick["nonlinear plant FMU, open loop"], per_tick["plant FMU, open loop"]
    print(f"| real-time factor of the same loop with the nonlinear plant FMU, idle machine | "
          f"{horizon / t['closed loop, nonlinear plant FMU']:.0f} | >= 20 |")
    print(f"| ... nonlinear FMU loop / nonlinear in-process loop | "
          f"{t['closed loop, nonlinear plant FMU'] / t['closed loop, nonlinear in-process']:.2f}"
          f" | - |")
    print(f"| nonlinear plant FMU per tick; / linear plant FMU; / bare pythonfmu FMU | "
          f"{nl_tick:.1f} us; {nl_tick / lin_tick:.2f}; "
          f"{nl_tick / per_tick['bare FMU, open loop']:.2f} | - |")
    native_nl_loop = t["closed loop, native nonlinear plant FMU"]
    print(f"| real-time factor of the same loop with the native nonlinear plant and controller, "
          f"idle machine; / the pythonfmu nonlinear loop's | {horizon / native_nl_loop:.0f}; "
          f"{t['closed loop, nonlinear plant FMU'] / native_nl_loop:.1f} | >= 300; - |")
    nnl_tick = per_tick["native nonlinear plant FMU, open loop"]
    nlin_tick = per_tick["native plant FMU, open loop"]
    print(f"| native nonlinear plant FMU per tick; / native linear plant FMU; / bare C FMU | "
          f"{nnl_tick:.2f} us; {nnl_tick / nlin_tick:.2f}; "
          f"{nnl_tick / per_tick['bare C FMU, open loop']:.2f} | -; <= 3; - |")


if __name__ == "__main__":
    main()
