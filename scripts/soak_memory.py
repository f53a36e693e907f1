"""A long closed loop through the FMUs: resident memory stays flat and the outputs finite.

Usage: python scripts/soak_memory.py [--plant FMU] [--controller FMU] [--seconds S]
                                     [--warm-up S] [--json]

Runs the plant (5 ms) and the controller (20 ms) through fmpy for ``--seconds``
of simulated time (default one hour: 720 000 plant steps) with sensor noise,
the Kalman filter and the paper's impulse at 1 s, and prints the resident set
size after ``--warm-up`` seconds and at the end, with its growth. The FMUs
default to the main job's build/fmus/; pass --plant build/fmus/
PneumaticIsolationTableNonlinear.fmu for the nonlinear plant. The tests run a
reduced version of the same loop (tests/test_robustness.py); the full hour
belongs here, not in the test suite (about 3 min for the linear plant, 9 min
for the nonlinear one on a 2-core machine).

Exit status 0, or 1 when the outputs were not finite or the memory grew by
more than ``--max-growth`` KiB.
"""

import argparse
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.host.fmi import ExtractedFmu, FmuInstance  # noqa: E402
from cosim.host.interface import MEASUREMENTS, PLANT_OUTPUTS  # noqa: E402
from fmu_build.catalogue import controller_fmu, fmu_path, plant_fmu  # noqa: E402

H_PLANT, RATIO = 0.005, 4     # s; the controller steps every 4th plant step (20 ms)


def rss_kib():
    """Resident set size of this process [KiB], from /proc/self/status (Linux)."""
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError("no VmRSS line in /proc/self/status")


def soak(plant_path, controller_path, seconds=3600.0, warm_up=600.0):
    """Step both FMUs for ``seconds`` of simulated time; memory and finiteness.

    Parameters
    ----------
    plant_path, controller_path : path-like
        The plant and controller FMUs (either build, either plant model).
    seconds : float
        Simulated time [s], a whole number of 20 ms controller periods.
    warm_up : float
        Simulated time [s] after which the first memory reading is taken
        (caches, the allocator's pools and fmpy's buffers have grown by then).

    Returns
    -------
    dict
        ``t`` (the plant's final time [s]), ``z`` (final table position [m]),
        ``finite`` (every output finite, checked every 5 s), ``rss_warm`` and
        ``rss_end`` [KiB], ``growth`` [KiB].
    """
    steps = int(round(seconds / H_PLANT))
    at_warm = int(round(warm_up / H_PLANT))
    if steps % RATIO or not 0 < at_warm < steps:
        raise ValueError(f"seconds = {seconds}, warm_up = {warm_up}: expected a whole number "
                         "of 20 ms periods and 0 < warm_up < seconds")
    plant = FmuInstance(ExtractedFmu(str(plant_path)), "plant")
    ctrl = FmuInstance(ExtractedFmu(str(controller_path)), "controller")
    try:
        plant.instantiate(parameters={"sensor_noise": True, "seed": 3})
        ctrl.instantiate(parameters={"kalman": True, "dV_threshold": -1.5e5})
        get_y, set_u = plant.getter(PLANT_OUTPUTS), plant.real_setter(["u"])
        set_meas = ctrl.real_setter(MEASUREMENTS)
        get_U = ctrl.getter([f"U[{i}]" for i in range(1, RATIO + 1)])
        at = [PLANT_OUTPUTS.index(n) for n in MEASUREMENTS]
        y, U, finite, rss_warm = get_y(), None, True, None
        for k in range(steps):
            t = k * H_PLANT
            if k % RATIO == 0:
                set_meas([y[i] for i in at])
                ctrl.do_step(t, H_PLANT * RATIO)
                U = get_U()
            set_u([U[k % RATIO]])
            plant.do_step(t, H_PLANT)
            y = get_y()
            if k % 1000 == 0:
                finite = finite and all(math.isfinite(v) for v in y + U)
            if k == at_warm:
                rss_warm = rss_kib()
        rss_end = rss_kib()
        return {"t": plant.time, "z": y[0], "finite": finite and all(map(math.isfinite, y)),
                "rss_warm": rss_warm, "rss_end": rss_end, "growth": rss_end - rss_warm}
    finally:
        ctrl.free()
        plant.free()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plant", default=None, help="plant FMU (default build/fmus/)")
    parser.add_argument("--controller", default=None,
                        help="controller FMU (default build/fmus/)")
    parser.add_argument("--seconds", type=float, default=3600.0, help="simulated time [s]")
    parser.add_argument("--warm-up", type=float, default=600.0,
                        help="simulated time [s] before the first memory reading")
    parser.add_argument("--max-growth", type=int, default=4096,
                        help="allowed growth of the resident memory [KiB]")
    parser.add_argument("--json", action="store_true", help="print one JSON line")
    args = parser.parse_args(argv)
    plant = Path(args.plant) if args.plant else fmu_path(plant_fmu().model)
    ctrl = Path(args.controller) if args.controller else fmu_path(controller_fmu().model)
    for path in (plant, ctrl):
        if not path.is_file():
            parser.exit(2, f"soak_memory.py: error: {path} does not exist (run "
                           "scripts/build_fmus.py, or pass --plant / --controller)\n")
    try:
        r = soak(plant, ctrl, args.seconds, args.warm_up)
    except ValueError as e:
        parser.exit(2, f"soak_memory.py: error: {e}\n")
    ok = r["finite"] and r["growth"] <= args.max_growth
    if args.json:
        print(json.dumps(r))
    else:
        print(f"{plant.name}: {r['t']:.0f} s simulated, outputs finite: {r['finite']}, "
              f"resident memory {r['rss_warm']} KiB after {args.warm_up:.0f} s, "
              f"{r['rss_end']} KiB at the end: growth {r['growth']} KiB "
              f"(allowed {args.max_growth})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
