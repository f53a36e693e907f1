"""Time per controller decision of each method, next to the 20 ms real-time budget.

Usage: python scripts/bench_controller.py [--decisions N] [--native FMU]

The states are taken from a closed-loop impulse response (so the searches see
realistic inputs); each decision is timed alone and the median is reported.
Then the settling mode's cost: each law with and without it, side by side in
this run, on the same measurements and on a table at rest 40 um off zero (the
law quiet, so the mode predicts and plans at every decision: its worst case).
With the native controller FMU (built by scripts/build_fmus.py), the same side by
side for its fmi2DoStep of one period (one decision, plus fmpy's ctypes call).
"""

import argparse
import shutil
import time
from pathlib import Path

import numpy as np

from controller_fmu.controller import ControllerSettings, MultirateController
from controller_fmu.design import paper_weights
from cosim.host.inprocess import run_inprocess
from cosim.host.schedule import Schedule

BUDGET = 0.020   # s: one measurement period
NATIVE = Path(__file__).resolve().parents[1] / "build/fmus/native/MultirateMPCController.fmu"


def states(n_samples):
    run = run_inprocess(Schedule(stop_time=3.0), {"sensor_noise": True, "seed": 0}, {"method": 3})
    x = np.column_stack([run[k] for k in ("z_meas", "dz_meas", "p_a_meas", "p_b_meas")])
    rng = np.random.default_rng(0)
    return x[rng.integers(0, len(x), n_samples)]


def median_decision_time(settings, ys):
    c = MultirateController(settings)
    times = []
    for y in ys:
        t0 = time.perf_counter()
        c.decide(y)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--decisions", type=int, default=2000, help="decisions timed per case")
    parser.add_argument("--native", type=Path, default=NATIVE,
                        help="the native controller FMU (skipped, saying so, when missing)")
    args = parser.parse_args(argv)
    ys = states(args.decisions)
    q17 = paper_weights(17, 16)
    cases = [
        ("conventional (20 ms, n = 1)", ControllerSettings(method=1, T_y=0.02, T_u=0.02, q=q17)),
        ("gradient MPC, n = 4", ControllerSettings(method=2)),
        ("exact MPC, n = 4 (81 candidates)", ControllerSettings(method=3)),
        ("gradient MPC, n = 4, Kalman", ControllerSettings(method=2, kalman=True)),
        ("exact MPC, n = 6 (729 candidates)", ControllerSettings(method=3, T_y=0.030)),
        ("exact MPC, n = 8 (6561 candidates)", ControllerSettings(method=3, T_y=0.040)),
    ]
    print(f"{'method':<38} {'median per decision':>20} {'share of 20 ms':>15}")
    for name, settings in cases:
        t = median_decision_time(settings, ys)
        print(f"{name:<38} {t * 1e6:>17.1f} us {t / BUDGET:>14.2%}")
    # A table at rest 40 um off zero (air for it in spring and tank), noise of Eq. 25.
    rest = np.array([40e-6, 0.0, 0.0, 0.0])
    rest[2] = rest[3] = 40e-6 * ControllerSettings().coeffs.k_m / ControllerSettings().coeffs.Ae_m
    noise = np.sqrt(np.array(ControllerSettings().R_e))
    at_rest = rest + np.random.default_rng(1).standard_normal((args.decisions, 4)) * noise * 0.01
    print(f"\n{'settling mode (defaults)':<38} {'off':>9} {'on':>9} {'on / off':>9}")
    for name, settings in cases[:4]:
        for where, inputs in (("impulse response", ys), ("at rest, planning", at_rest)):
            off = median_decision_time(settings, inputs)
            on = median_decision_time(settings.with_values(settle=True), inputs)
            print(f"{name + ', ' + where:<52} {off * 1e6:>6.1f} us {on * 1e6:>6.1f} us "
                  f"{on / off:>8.2f}")
    if args.native.is_file():
        native_side_by_side(args.native, ys, at_rest)
    else:
        print(f"\nno native controller FMU at {args.native}: build it with "
              f"python scripts/build_fmus.py")


def median_native_step_time(fmu, parameters, ys):
    """Median time of the native controller's fmi2DoStep over one period, per measurement."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from cosim.host.interface import MEASUREMENTS
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    folder = extract(fmu)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    try:
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        for name, value in parameters.items():
            if isinstance(value, bool):
                slave.setBoolean([vr[name]], [value])
            elif isinstance(value, int):
                slave.setInteger([vr[name]], [value])
            else:
                slave.setReal([vr[name]], [value])
        slave.exitInitializationMode()
        inputs = [vr[name] for name in MEASUREMENTS]
        times, t = [], 0.0
        for y in ys:
            slave.setReal(inputs, list(map(float, y)))
            t0 = time.perf_counter()
            slave.doStep(currentCommunicationPoint=t, communicationStepSize=0.02)
            times.append(time.perf_counter() - t0)
            t += 0.02
        slave.terminate()
        slave.freeInstance()
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return float(np.median(times))


def native_side_by_side(fmu, ys, at_rest):
    print(f"\n{'native FMU, settling mode (defaults)':<38} {'off':>9} {'on':>9} {'on / off':>9}")
    from cosim.paper.scenarios import SCENARIOS
    cases = {(s, c.key): c.controller for s in ("impulse", "experiment")
             for c in SCENARIOS[s].cases}
    laws = (("conventional (Fig. 13)", cases["impulse", "conventional"]),
            ("gradient MPC, n = 4 (Fig. 13)", cases["impulse", "proposed"]),
            ("exact MPC, n = 4 (Fig. 13)", cases["impulse", "exact"]),
            ("gradient MPC, Kalman (experiment)", cases["experiment", "proposed"]))
    for name, params in laws:
        for where, inputs in (("impulse response", ys), ("at rest, planning", at_rest)):
            off = median_native_step_time(fmu, params, inputs)
            on = median_native_step_time(fmu, {**params, "settle": True}, inputs)
            print(f"{name + ', ' + where:<52} {off * 1e6:>6.1f} us {on * 1e6:>6.1f} us "
                  f"{on / off:>8.2f}")


if __name__ == "__main__":
    main()
