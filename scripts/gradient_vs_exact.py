"""How often the paper's gradient search finds the exact optimum, and how far off it is.

Usage: python scripts/gradient_vs_exact.py [--states N] [--seed S]

States: half drawn at random in closed-loop magnitudes, half from closed-loop
runs with sensor noise; the same states for both searches.
"""

import argparse

import numpy as np

from controller_fmu.controller import ControllerSettings, MultirateController
from controller_fmu.laws import exact_search, gradient_search
from cosim.host.inprocess import run_inprocess
from cosim.host.schedule import Schedule


def sample_states(controller, n, seed):
    rng = np.random.default_rng(seed)
    levels = controller.problem.levels
    random = np.column_stack([rng.normal(0, 3e-4, n // 2), rng.normal(0, 2e-2, n // 2),
                              rng.normal(0, 300, n // 2), rng.normal(0, 100, n // 2),
                              rng.choice(levels, (n // 2, controller.design.d))])
    run = run_inprocess(Schedule(stop_time=5.0), {"sensor_noise": True, "seed": seed},
                        {"method": 3})
    meas = np.column_stack([run[k] for k in ("z_meas", "dz_meas", "p_a_meas", "p_b_meas")])
    u = run["u"][:-1]
    idx = rng.integers(controller.design.d, len(u), n - n // 2)
    history = np.array([u[i - controller.design.d:i] for i in idx])
    loop = np.hstack([meas[idx], history])
    return np.vstack([random, loop])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    c = MultirateController(ControllerSettings(method=3))
    shortfall, iterations = [], []
    for x in sample_states(c, args.states, args.seed):
        lin = c.problem.linear_term(x)
        Ug, k = gradient_search(c.problem, x)
        Je = c.problem.cost(exact_search(c.problem, x), lin)
        Jg = c.problem.cost(Ug, lin)
        shortfall.append((Jg - Je) / abs(Je) if Je else 0.0)
        iterations.append(k)
    s = np.array(shortfall)
    miss = s[s > 1e-12]
    print(f"states: {len(s)} (n = 4, Q of Eq. 21)")
    print(f"gradient search finds the exact optimum: {np.mean(s <= 1e-12):.2%}")
    print(f"never better than exact: {bool(np.all(s >= -1e-12))}")
    if len(miss):
        q = np.percentile(miss, [50, 90, 99, 100])
        print(f"when it misses, (J_grad - J_exact) / |J_exact|: median {q[0]:.3f}, 90% {q[1]:.3f}, "
              f"99% {q[2]:.3f}, max {q[3]:.3f}")
        print(f"misses that end at U = 0 (J_grad = 0): {np.mean(np.isclose(miss, 1.0)):.2%}")
    counts = np.bincount(iterations)
    print("Step 2 iterations: " + ", ".join(f"{k}: {c}" for k, c in enumerate(counts) if c))


if __name__ == "__main__":
    main()
