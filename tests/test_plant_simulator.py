"""Exact plant simulation: the paper's Fig. 6 and 7, the delay, step-size independence."""

import tracemalloc

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import null_space

from helpers import run_core, step_times
from plant_fmu import NoisySensors, PlantSimulator
from table_model.model import (BALL_DROP_IMPULSE, DEFAULT_COEFFICIENTS, VALVE_FLOW_PLUS,
                               continuous_matrices)

G1P = VALVE_FLOW_PLUS


def pulse(t_on, duration, level=G1P):
    return lambda t: level if t_on - 1e-12 <= t < t_on + duration - 1e-12 else 0.0


def analytic_steady_state(air_mass):
    """Equilibrium after adding ``air_mass`` kg, solved directly from A_c (not from the code)."""
    A, B, _ = continuous_matrices()
    w = null_space(A.T)[:, 0]                       # conserved combination of the state
    M = np.vstack([A, w])
    rhs = np.concatenate([np.zeros(4), [w @ B[:, 0] * air_mass]])
    return np.linalg.lstsq(M, rhs, rcond=None)[0]


@pytest.fixture(scope="module")
def pulse_responses():
    out = {}
    for Tu in (0.005, 0.020):
        steps = np.full(3000, 0.005)                  # 15 s: the 5.4 Hz mode decays by e^-43
        out[Tu] = run_core(steps, pulse(0.0, Tu), impulse=0.0)
    return out


def test_fig6_fig7_steady_state_is_the_integrator_value(pulse_responses):
    for Tu, (t, x) in pulse_responses.items():
        expected = analytic_steady_state(G1P * Tu)
        assert x[-1, 0] == pytest.approx(expected[0], rel=1e-6)
        assert x[-1, 2] == pytest.approx(expected[2], rel=1e-6)
        assert x[-1, 3] == pytest.approx(expected[3], rel=1e-6)


def test_fig6_fig7_twenty_ms_is_about_four_times_larger(pulse_responses):
    (_, x5), (_, x20) = pulse_responses[0.005], pulse_responses[0.020]
    assert x20[-1, 0] / x5[-1, 0] == pytest.approx(4.0, rel=1e-9)      # linear in air mass
    peak_ratio = x20[:, 0].max() / x5[:, 0].max()
    # A longer pulse spreads the same air over time: slightly under 4.
    assert 3.8 < peak_ratio < 4.0


@pytest.mark.parametrize("Tu", [0.005, 0.020])
def test_fig6_fig7_peak_matches_an_ode_solver(pulse_responses, Tu):
    # The peak of the pulse response, from an adaptive ODE solve of Eq. 1 (no discretization):
    # 6.88e-5 m for 5 ms, 2.72e-4 m for 20 ms, on the 5 ms grid.
    t, x = pulse_responses[Tu]
    first = t <= 1.0 + 1e-12                          # the peak comes in the first period
    pieces = reference_by_ode(0.020, 1.0, [(0.0, G1P), (Tu, 0.0)], 0.0, 0.0)   # L = 20 ms
    def z_ode(s):
        (a, b), f = next((ab, f) for ab, f in pieces.items() if ab[0] <= s <= ab[1] + 1e-12)
        return f(min(s, b))[0]
    z_grid = np.array([z_ode(s) for s in t[first]])
    assert np.abs(x[first, 0] - z_grid).max() <= 1e-9 * z_grid.max()
    assert np.argmax(x[first, 0]) == np.argmax(z_grid)
    # Between the 5 ms samples the continuous peak is at most a little higher.
    fine = np.linspace(0.0, 1.0, 20001)
    peak = max(z_ode(s) for s in fine)
    assert z_grid.max() <= peak <= 1.01 * z_grid.max()


def test_response_starts_exactly_L_after_the_pulse():
    sim = PlantSimulator(impulse=0.0)
    t_pulse, L = 0.1, sim.L
    times = step_times(np.full(300, 0.001))
    for t, t_next in zip(times[:-1], times[1:]):
        x = sim.advance(t_next, G1P if abs(t - t_pulse) < 1e-9 or 0 < t - t_pulse < 0.005 - 1e-9
                        else 0.0)
        if t_next <= t_pulse + L + 1e-12:
            assert np.all(x == 0.0), f"state moved at {t_next} s, before t_pulse + L"
            if t_next < t_pulse + L - 1e-12:
                assert sim.u_act == 0.0
        if abs(t_next - (t_pulse + L)) < 1e-12:
            assert sim.u_act == G1P            # right-continuous: the flow arrives now
        if abs(t_next - (t_pulse + L + 0.001)) < 1e-12:
            assert x[2] > 0 and sim.u_act == G1P


def grid_index(t, period):
    """Index of the input period that contains ``t`` (ZOH on a grid)."""
    return int(np.floor(t / period + 1e-9))


def square_wave(t):
    """A flow that switches on a 5 ms grid, like the controller's output."""
    k = grid_index(t, 0.005)
    return (G1P, 0.0, -2.57e-4, G1P, 0.0)[k % 5] if k % 7 else 0.0


def test_results_do_not_depend_on_the_master_step_size():
    horizon = 0.6
    rng = np.random.default_rng(3)
    # Irregular steps that still land on every 5 ms input change.
    irregular = []
    for _ in range(int(round(horizon / 0.005))):
        cut = np.sort(rng.uniform(0, 0.005, size=rng.integers(0, 3)))
        irregular += list(np.diff(np.concatenate([[0.0], cut, [0.005]])))
    runs = {name: run_core(steps, square_wave, impulse_time=0.2512)
            for name, steps in {
                "1 ms": np.full(600, 0.001), "5 ms": np.full(120, 0.005),
                "irregular": np.array(irregular)}.items()}
    t_ref, x_ref = runs["5 ms"]
    scale = np.abs(x_ref).max(axis=0)
    for name, (t, x) in runs.items():
        for k, tk in enumerate(t_ref):
            j = np.argmin(abs(t - tk))
            assert abs(t[j] - tk) < 1e-12
            assert np.all(abs(x[j] - x_ref[k]) <= 1e-9 * scale), f"{name} differs at {tk} s"


def test_twenty_ms_steps_agree_with_five_ms_steps():
    # The input changes on a 20 ms grid here, so a 20 ms master can represent it.
    u = lambda t: (G1P, 0.0, -2.57e-4)[grid_index(t, 0.02) % 3]
    t20, x20 = run_core(np.full(50, 0.02), u, impulse_time=0.5)
    t5, x5 = run_core(np.full(200, 0.005), u, impulse_time=0.5)
    scale = np.abs(x5).max(axis=0)
    assert np.all(abs(x5[::4] - x20) <= 1e-9 * scale)


def reference_by_ode(L, t_end, u_changes, impulse_time, impulse):
    """Second method: an adaptive ODE solver between the known discontinuities."""
    A, B, E = continuous_matrices()
    events = sorted({0.0, t_end, impulse_time, *[t + L for t, _ in u_changes if t + L < t_end]})
    def u_at(s):
        value = 0.0
        for t, v in u_changes:
            if t + L <= s + 1e-12:
                value = v
        return value
    x = np.zeros(4)
    samples = {}
    for a, b in zip(events[:-1], events[1:]):
        if abs(a - impulse_time) < 1e-12:
            x = x.copy()
            x[1] -= impulse / DEFAULT_COEFFICIENTS.m
        ua = u_at(a)
        sol = solve_ivp(lambda t, y: A @ y + B[:, 0] * ua, (a, b), x, method="DOP853",
                        rtol=1e-12, atol=1e-16, dense_output=True)
        x = sol.y[:, -1]
        samples[(a, b)] = sol.sol
    return samples


def test_delay_not_a_multiple_of_the_step_matches_an_ode_solver():
    L, h = 0.0137, 0.005
    changes = [(0.0, G1P), (0.005, 0.0), (0.015, -2.57e-4), (0.03, 0.0)]
    u_of_t = lambda t: next((v for tc, v in reversed(changes) if tc <= t + 1e-12), 0.0)
    t, x = run_core(np.full(40, h), u_of_t, L=L, impulse_time=0.0723)
    pieces = reference_by_ode(L, t[-1], changes, 0.0723, BALL_DROP_IMPULSE)
    scale = np.abs(x).max(axis=0)
    for tk, xk in zip(t[1:], x[1:]):
        (a, b), f = next(((ab, f) for ab, f in pieces.items() if ab[0] < tk <= ab[1] + 1e-12))
        ref = f(min(tk, b))
        assert np.all(abs(xk - ref) <= 2e-8 * scale), f"differs from the ODE solver at {tk} s"


def test_impulse_inside_a_step_and_right_continuous_outputs():
    J, m = 0.757, DEFAULT_COEFFICIENTS.m
    # Landing exactly on the impulse time: the state there already includes the jump.
    sim = PlantSimulator(impulse_time=0.01, impulse=J)
    x = sim.advance(0.01)
    assert x[1] == pytest.approx(-J / m, rel=1e-15)
    # The same impulse inside a 5 ms step gives what fine steps give.
    t_a, x_a = run_core(np.full(40, 0.005), lambda t: 0.0, impulse_time=0.0123, impulse=J)
    t_b, x_b = run_core(np.full(2000, 0.0001), lambda t: 0.0, impulse_time=0.0123, impulse=J)
    scale = np.abs(x_b).max(axis=0)
    assert np.all(abs(x_a - x_b[::50]) <= 1e-9 * scale)
    # At the start time it is applied at initialization; before the start, never.
    assert PlantSimulator(impulse_time=0.0, impulse=J).x[1] == pytest.approx(-J / m)
    assert PlantSimulator(impulse_time=-1.0, impulse=J).x[1] == 0.0


def test_constant_force_settles_where_the_equations_say():
    A, _, E = continuous_matrices()
    f = 3.0
    # Equilibrium: A x + E f = 0 and no air added (conserved combination stays 0).
    w = null_space(A.T)[:, 0]
    x_eq = np.linalg.lstsq(np.vstack([A, w]), np.concatenate([-E[:, 0] * f, [0.0]]), rcond=None)[0]
    sim = PlantSimulator(impulse=0.0)
    for k in range(1500):
        x = sim.advance((k + 1) * 0.01, 0.0, f)
    assert x[0] == pytest.approx(x_eq[0], rel=1e-6)
    assert x[0] > 0                               # an upward force lifts the table


@pytest.mark.slow
def test_delay_buffer_and_memory_stay_flat_over_ten_minutes():
    # Ten simulated minutes (120 000 steps): a retained object per step would show as
    # megabytes; traced memory needs no hour for that.
    sim = PlantSimulator(impulse=0.0)
    rng = np.random.default_rng(7)
    flows = rng.choice([-2.57e-4, 0.0, G1P], size=120_000)
    bound = int(round(sim.L / 0.005)) + 2
    tracemalloc.start()
    try:
        for k in range(120_000):                   # 600 s at 5 ms, the flow switching at random
            sim.advance((k + 1) * 0.005, flows[k])
            if k == 12_000:
                after_1_min, _ = tracemalloc.get_traced_memory()
            if k % 997 == 0:
                assert len(sim.delay_line) <= bound
        at_ten_min, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert sim.t == pytest.approx(600.0, rel=1e-12)
    assert at_ten_min - after_1_min < 64 * 1024, "memory grows with simulated time"
    assert np.all(np.isfinite(sim.x))


def test_sensor_noise_is_seeded_and_has_the_requested_spread():
    x = np.array([1e-5, 0.0, 10.0, -10.0])
    std = np.array([6.2e-6, 4.4e-3, 233.0, 225.0])
    a = NoisySensors(std, np.random.default_rng(5))
    b = NoisySensors(std, np.random.default_rng(5))
    ya = np.array([a.measure(x) for _ in range(20_000)])
    yb = np.array([b.measure(x) for _ in range(20_000)])
    assert np.array_equal(ya, yb)
    assert np.allclose(ya.std(axis=0) / std, 1, atol=0.03)
    assert np.allclose((ya.mean(axis=0) - x) / std, 0, atol=0.03)
    assert np.array_equal(NoisySensors(std, enabled=False).measure(x), x)
