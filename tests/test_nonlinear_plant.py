"""The nonlinear physical plant: its linearization is Eq. 1, conservation, small/large signals."""

import dataclasses

import numpy as np
import pytest

from plant_fmu import PlantSimulator
from plant_fmu.nonlinear.plant import (DEFAULT_NONLINEAR_PARAMETERS, DomainError,
                                       NonlinearParameters, NonlinearPlantSimulator,
                                       derive_parameters, jacobian, orifice_flow, rhs,
                                       valve_command)
from table_model.model import (DEFAULT_COEFFICIENTS, VALVE_FLOW_MINUS, VALVE_FLOW_PLUS,
                               continuous_matrices)

G1P = VALVE_FLOW_PLUS


def physical_state(x, p, valves=(0.0, 0.0)):
    """[z, dz, p_a, p_b] -> [z, dz, M_a, M_b, v]: ideal gas on the polytrope through (P0, rho0)."""
    z, dz, pa, pb = x
    rho0 = p.P0 / (p.R * p.T)
    M_a = rho0 * (p.V_a0 + p.A_e * z) * ((p.P0 + pa) / p.P0) ** (1 / p.n_poly)
    M_b = rho0 * p.V_b * ((p.P0 + pb) / p.P0) ** (1 / p.n_poly)
    return np.array([z, dz, M_a, M_b, *valves])


def linear_coordinates_rate(x, p, v=(0.0, 0.0), v_cmd=(0.0, 0.0)):
    """d[z, dz, p_a, p_b]/dt from the right-hand side, by the chain rule of P = P(M, V)."""
    X = physical_state(x, p, v)
    d = rhs(X, np.array(v_cmd), 0.0, p)
    P_a, P_b = p.P0 + x[2], p.P0 + x[3]
    V_a = p.V_a0 + p.A_e * x[0]
    dP_a = p.n_poly * P_a * (d[2] / X[2] - p.A_e * d[0] / V_a)
    dP_b = p.n_poly * P_b * d[3] / X[3]
    return np.array([d[0], d[1], dP_a, dP_b])


@pytest.mark.parametrize("n_poly", [1.0, 1.4, 1.67])
def test_linearization_is_the_identified_model(n_poly):
    p = derive_parameters(n_poly=n_poly)
    A_c, B_c, _ = continuous_matrices(DEFAULT_COEFFICIENTS)
    steps = np.array([1e-6, 1e-5, 1e-2, 1e-2])           # m, m/s, Pa, Pa: inside the laminar region
    J = np.zeros((4, 4))
    for j, h in enumerate(steps):
        e = np.zeros(4)
        e[j] = h
        J[:, j] = (linear_coordinates_rate(e, p) - linear_coordinates_rate(-e, p)) / (2 * h)
    for i in range(4):
        for j in range(4):
            if A_c[i, j] != 0:
                assert J[i, j] == pytest.approx(A_c[i, j], rel=1e-6), (i, j)
            else:
                # Zero entries: negligible against the row's largest entry times the step ratio.
                assert abs(J[i, j]) <= 1e-9 * np.abs(A_c[i]).max() * steps.max() / steps[j], (i, j)
    # Input: the quasi-steady valve (v = v_cmd), the opening's slope d v / d u of the command.
    for u_sign, k in ((1.0, 0), (-1.0, 1)):
        h = 1e-3 * abs(G1P)
        dv_du = valve_command(u_sign * h, p)[k] / (u_sign * h)
        v = np.zeros(2)
        v[k] = 1e-4
        B = (linear_coordinates_rate(np.zeros(4), p, v=v, v_cmd=v)
             - linear_coordinates_rate(np.zeros(4), p)) / 1e-4 * dv_du
        assert B[2] == pytest.approx(B_c[2, 0], rel=1e-6)
        assert np.abs(B[[0, 1, 3]]).max() <= 1e-12 * B_c[2, 0]


@pytest.mark.parametrize("dp_a, dp_b, valves", [
    # Openings inside (0, 1): the clip to [0, 1] has a kink at its ends.
    (50.0, -30.0, (0.01, 0.02)),          # spring-tank orifice laminar
    (4e3, -2e3, (0.3, 0.01)),             # turbulent link, supply valve partly open
    (-6e3, 1e3, (0.01, 0.7)),             # reverse link flow, exhaust valve open
    (9e4, 0.0, (0.01, 0.99)),             # exhaust choked: P_atm / P_a < b
    (2e5, 0.0, (0.99, 0.01)),             # supply subsonic: P_a / P_s > b
])
def test_analytic_jacobian_equals_finite_differences(dp_a, dp_b, valves):
    p = DEFAULT_NONLINEAR_PARAMETERS
    X = physical_state([3e-4, -2e-3, dp_a, dp_b], p, valves)
    v_cmd = np.array([0.5, 0.2])
    J = jacobian(X, v_cmd, 1.5, p)
    scale = np.array([1e-7, 1e-6, 1e-11, 1e-11, 1e-7, 1e-7]) # steps: small, no regime change
    for j in range(6):
        e = np.zeros(6)
        e[j] = scale[j]
        fd = (rhs(X + e, v_cmd, 1.5, p) - rhs(X - e, v_cmd, 1.5, p)) / (2 * scale[j])
        # Per row: relative to the row's largest entry (rows mix units).
        row_scale = np.abs(J).max(axis=1)
        assert np.all(np.abs(J[:, j] - fd) <= 1e-5 * np.abs(fd) + 1e-7 * row_scale), j


def test_valve_levels_at_the_equilibrium():
    p = DEFAULT_NONLINEAR_PARAMETERS
    assert p.P0 == pytest.approx(1.385e5, rel=1e-3)
    q_sup = orifice_flow(p.P_s, p.P0, p.C_sup, p.b, p.r_lam, p.T)
    q_exh = orifice_flow(p.P0, p.P_atm, p.C_exh, p.b, p.r_lam, p.T)
    assert q_sup == pytest.approx(VALVE_FLOW_PLUS, rel=1e-12)
    assert -q_exh == pytest.approx(VALVE_FLOW_MINUS, rel=1e-12)
    # Choked supply: its flow does not depend on the spring pressure while P_a / P_s <= b.
    assert orifice_flow(p.P_s, 1.2 * p.P0, p.C_sup, p.b, p.r_lam, p.T) == pytest.approx(q_sup)
    # The laminar and turbulent branches meet at r_lam (continuous flow).
    lo = p.P0 * p.r_lam
    below = orifice_flow(p.P0, lo * (1 - 1e-12), p.C_ab, p.b, p.r_lam, p.T)
    above = orifice_flow(p.P0, lo * (1 + 1e-12), p.C_ab, p.b, p.r_lam, p.T)
    assert below == pytest.approx(above, rel=1e-9)


def test_valve_command_clips_and_chooses_the_valve():
    p = DEFAULT_NONLINEAR_PARAMETERS
    assert valve_command(VALVE_FLOW_PLUS, p).tolist() == [1.0, 0.0]
    assert valve_command(VALVE_FLOW_MINUS, p).tolist() == [0.0, 1.0]
    assert valve_command(3 * VALVE_FLOW_PLUS, p).tolist() == [1.0, 0.0]
    assert valve_command(0.5 * VALVE_FLOW_MINUS, p).tolist() == [0.0, 0.5]
    assert valve_command(0.0, p).tolist() == [0.0, 0.0]


def run(sim, steps, u_of_t):
    t = sim.t
    xs = [sim.x.copy()]
    for h in steps:
        xs.append(sim.advance(t + h, u_of_t(t)))
        t += h
    return np.array(xs)


def test_closed_valves_conserve_the_air_mass_through_an_impulse():
    sim = NonlinearPlantSimulator(impulse_time=0.5, tolerance=1e-8)
    m0 = sim.air_mass
    masses, zs = [], []
    for k in range(1000):                               # 10 s, 10 ms steps
        sim.advance((k + 1) * 0.01, 0.0)
        masses.append(sim.air_mass)
        zs.append(sim.x[0])
    assert min(zs) < -1e-3                               # the impulse moved the table by mm
    assert np.abs(np.array(masses) - m0).max() <= 1e-8 * m0


def test_equilibrium_is_a_fixed_point():
    sim = NonlinearPlantSimulator(impulse=0.0)
    for k in range(60):
        x = sim.advance(k + 1.0, 0.0)
    # Round-off only: against the 7e-5 m, 3.7e3 Pa a single 5 ms pulse causes. The pressure
    # deviations are differences of absolute pressures near P0 = 1.38e5 Pa, so their
    # round-off scales with P0 (and with the BLAS summation order: a few 1e-11 of P0 seen).
    assert abs(x[0]) <= 1e-10 and abs(x[1]) <= 1e-9
    assert np.abs(x[2:]).max() <= 1e-9 * DEFAULT_NONLINEAR_PARAMETERS.P0


def pulse(duration, level=G1P):
    return lambda t: level if t < duration - 1e-12 else 0.0


def test_small_pulse_matches_the_linear_plant():
    # With instantaneous valves the 5 ms pulse is a small signal: within 1 % of the peak.
    steps = np.full(400, 0.005)
    lin = run(PlantSimulator(impulse=0.0), steps, pulse(0.005))
    nl = run(NonlinearPlantSimulator(derive_parameters(tau_v=0.0), impulse=0.0), steps,
             pulse(0.005))
    peak = np.abs(lin[:, 0]).max()
    assert np.abs(nl[:, 0] - lin[:, 0]).max() <= 0.01 * peak
    p_peak = np.abs(lin[:, 2]).max()
    assert np.abs(nl[:, 2] - lin[:, 2]).max() <= 0.01 * p_peak
    # A first-order valve lag tau_v acts at low frequency like an extra delay tau_v.
    tau = 0.002
    lin_tau = run(PlantSimulator(impulse=0.0, L=0.020 + tau), steps, pulse(0.005))
    nl_tau = run(NonlinearPlantSimulator(derive_parameters(tau_v=tau), impulse=0.0), steps,
                 pulse(0.005))
    assert np.abs(nl_tau[:, 0] - lin_tau[:, 0]).max() <= 0.01 * peak
    # So a lag counted inside the identified delay (the FMU's default, tau_v_in_L: the
    # command waits L - tau_v) gives back the identified plant with its own L.
    nl_in = run(NonlinearPlantSimulator(derive_parameters(tau_v=tau), impulse=0.0, L=0.020 - tau),
                steps, pulse(0.005))
    assert np.abs(nl_in[:, 0] - lin[:, 0]).max() <= 0.01 * peak


def test_large_signals_depart_boundedly():
    steps = np.full(600, 0.005)
    p = derive_parameters(tau_v=0.0)
    lin = run(PlantSimulator(impulse=0.0), steps, pulse(0.2))
    nl = run(NonlinearPlantSimulator(p, impulse=0.0), steps, pulse(0.2))
    peak = np.abs(lin[:, 0]).max()
    departure = np.abs(nl[:, 0] - lin[:, 0]).max() / peak
    # The spring pressure rises 3.7 % of P0: the departure is measurable but small.
    assert 1e-3 < departure < 0.02
    # Both add the same air (the supply is choked), so the final rise differs only by the
    # polytrope's curvature.
    assert nl[-1, 0] == pytest.approx(lin[-1, 0], rel=0.01)
    assert nl[-1, 0] != pytest.approx(lin[-1, 0], rel=1e-4)
    # The exhaust valve's flow falls with the spring pressure: a 200 ms G- pulse removes
    # less air than G- * 0.2 s.
    sim = NonlinearPlantSimulator(p, impulse=0.0)
    m0 = sim.air_mass
    run(sim, np.full(100, 0.005), pulse(0.2, VALVE_FLOW_MINUS))
    removed = m0 - sim.air_mass
    assert 0.9 * 0.2 * abs(VALVE_FLOW_MINUS) < removed < 0.2 * abs(VALVE_FLOW_MINUS)


def test_ball_impulse_response_close_to_linear():
    steps = np.full(400, 0.005)
    lin = run(PlantSimulator(impulse_time=0.1), steps, lambda t: 0.0)
    nl = run(NonlinearPlantSimulator(impulse_time=0.1), steps, lambda t: 0.0)
    peak = np.abs(lin[:, 0]).max()
    departure = np.abs(nl[:, 0] - lin[:, 0]).max() / peak
    assert 1e-5 < departure < 0.005


def test_results_do_not_depend_on_the_master_step():
    tol = 1e-8
    finals = []
    for h in (0.001, 0.005, 0.020):
        sim = NonlinearPlantSimulator(impulse_time=0.33, tolerance=tol)
        n = round(0.6 / h)
        x = run(sim, np.full(n, h), lambda t: G1P if 0.1 - 1e-12 <= t < 0.14 - 1e-12 else 0.0)
        finals.append(x[-1])
    scale = np.array([1e-3, 1e-1, 1e4, 1e4])         # the response's size [m, m/s, Pa, Pa]
    for f in finals[1:]:
        assert np.all(np.abs(f - finals[0]) <= 100 * tol * scale)


@pytest.mark.slow
def test_exponential_integrator_agrees_with_radau():
    # A controller-like command (G+, 0 or G- held for 20 ms), the ball impulse on top:
    # two independent integrators, each at its own tolerance, against a tight Radau run.
    rng = np.random.default_rng(7)
    levels = rng.choice([VALVE_FLOW_PLUS, 0.0, VALVE_FLOW_MINUS], size=40)
    u = lambda t: levels[int(t / 0.02 + 1e-9)]
    steps = np.full(160, 0.005)
    ref = run(NonlinearPlantSimulator(impulse_time=0.4, method="Radau", tolerance=1e-10),
              steps, u)
    scale = np.abs(ref).max(axis=0)
    for tol in (1e-5, 1e-7):
        sim = NonlinearPlantSimulator(impulse_time=0.4, tolerance=tol)
        x = run(sim, steps, u)
        assert np.all(np.abs(x - ref) <= 20 * tol * scale), tol
    assert sim.steps >= 160


@pytest.mark.parametrize("name, value, bound", [
    ("V_a0", 0.0, "> 0"), ("V_b", -1e-3, "> 0"), ("A_e", 0.0, "> 0"), ("P_atm", 0.0, "> 0"),
    ("C_sup", 0.0, "> 0"), ("C_exh", -1.0, "> 0"), ("C_ab", 0.0, "> 0"),
    ("n_poly", 0.9, "[1, 1.67]"), ("n_poly", 1.7, "[1, 1.67]"), ("P_s", 1.2e5, "P0"),
])
def test_bad_parameters_are_refused_by_name(name, value, bound):
    good = DEFAULT_NONLINEAR_PARAMETERS.as_dict()
    with pytest.raises(ValueError) as err:
        NonlinearParameters(**{**good, name: value})
    assert name in str(err.value) and bound in str(err.value)


def test_good_parameters_pass():
    assert dataclasses.replace(DEFAULT_NONLINEAR_PARAMETERS, n_poly=1.0).n_poly == 1.0


def test_initial_state_outside_the_domain_is_refused():
    with pytest.raises(DomainError, match="spring pressure"):
        NonlinearPlantSimulator(x0=(0.0, 0.0, -2e5, 0.0))
    with pytest.raises(DomainError, match="spring volume"):
        NonlinearPlantSimulator(x0=(-1.0, 0.0, 0.0, 0.0))


def test_leaving_the_domain_refuses_the_step_and_keeps_the_state():
    # The table driven into the spring at 100 m/s: the gas cannot stop it before the volume
    # vanishes numerically (isothermal: V / V0 = exp(-kinetic energy / (P0 V0))).
    p = derive_parameters(n_poly=1.0)
    sim = NonlinearPlantSimulator(p, impulse=0.0, x0=(0.0, -100.0, 0.0, 0.0))
    x_before, t_before, X_before = sim.x.copy(), sim.t, sim.X.copy()
    with pytest.raises(DomainError, match="refused: the state would leave the physical domain"):
        sim.advance(0.005, 0.0)
    assert sim.t == t_before
    np.testing.assert_array_equal(sim.x, x_before)
    np.testing.assert_array_equal(sim.X, X_before)


# -- the FMU, built by pythonfmu and driven through fmpy ----------------------------------------

from fmpy.validation import validate_fmu  # noqa: E402

from cosim.host.fmi import ExtractedFmu, FmuInstance  # noqa: E402
from fmu_build.catalogue import CATALOGUE  # noqa: E402
from fmu_build.python_build import build_fmu  # noqa: E402
from helpers import NONLINEAR, run_fmu  # noqa: E402
from warm_python import run_warm  # noqa: E402
from plant_fmu import NoisySensors  # noqa: E402
from plant_fmu.noise import NoiseGenerator  # noqa: E402

OUT = ("z", "dz", "p_a", "p_b", "z_meas", "dz_meas", "p_a_meas", "p_b_meas", "u_act")


@pytest.fixture(scope="module")
def nonlinear_fmu(tmp_path_factory):
    return build_fmu(CATALOGUE[NONLINEAR], tmp_path_factory.mktemp("nl"))


def test_fmu_passes_fmpy_validation(nonlinear_fmu):
    assert validate_fmu(str(nonlinear_fmu)) == []


def fmu_inputs(t):
    k = int(np.floor(t / 0.005 + 1e-9))
    return {"u": (G1P, 0.0, VALVE_FLOW_MINUS, 0.0)[k % 4] if 20 <= k < 60 else 0.0,
            "f_d": 0.5 if 0.3 <= t < 0.35 else 0.0}


@pytest.mark.parametrize("lag_in_L, command_delay", [(True, 0.0173 - 0.003), (False, 0.0173)])
def test_fmu_matches_the_python_core(nonlinear_fmu, lag_in_L, command_delay):
    # tau_v_in_L (the default): the FMU's L = 17.3 ms includes the 3 ms valve lag, so the
    # core's command line delays by 14.3 ms; the other reading delays by all of L.
    rng = np.random.default_rng(1)
    steps = rng.choice([0.001, 0.0025, 0.005], size=200)
    params = {"sensor_noise": True, "seed": 7, "impulse_time": 0.2013, "L": 0.0173,
              "n_poly": 1.4, "tau_v": 0.003, "P_s": 7e5, "tolerance": 1e-7,
              "tau_v_in_L": lag_in_L}
    times, out = run_fmu(nonlinear_fmu, steps, fmu_inputs, params, outputs=OUT)
    p = dataclasses.replace(DEFAULT_NONLINEAR_PARAMETERS, tau_v=0.003, P_s=7e5)
    sim = NonlinearPlantSimulator(p, impulse_time=0.2013, L=command_delay, tolerance=1e-7)
    sensors = NoisySensors(rng=NoiseGenerator(7))
    rows = [np.concatenate([sim.x, sensors.measure(sim.x), [sim.u_act]])]
    for t, t_next in zip(times[:-1], times[1:]):
        inp = fmu_inputs(t)
        x = sim.advance(t_next, inp["u"], inp["f_d"])
        rows.append(np.concatenate([x, sensors.measure(x), [sim.u_act]]))
    core = np.array(rows)
    scale = np.maximum(np.abs(core).max(axis=0), 1e-300)
    assert np.all(np.abs(out - core) <= 1e-12 * scale)
    assert np.abs(core[:, 0]).max() > 1e-5


def test_fmu_saved_state_and_reset_repeat_the_run(nonlinear_fmu):
    fmu = ExtractedFmu(nonlinear_fmu)
    inst = FmuInstance(fmu, "nl")
    params = {"impulse_time": 0.1, "sensor_noise": True, "seed": 2}

    def run(k0, n):
        rows = []
        for k in range(k0, k0 + n):
            inst.set(fmu_inputs(k * 0.005))
            inst.do_step(k * 0.005, 0.005)
            rows.append(inst.get(OUT))
        return np.array(rows)
    try:
        inst.instantiate(parameters=params)
        first = run(0, 40)
        saved = inst.get_state()
        a = run(40, 40)
        inst.set_state(saved)
        b = run(40, 40)
        assert np.array_equal(a, b)
        inst.reset()
        inst.setup(parameters=params)
        again = run(0, 40)
        assert np.array_equal(first, again)
    finally:
        inst.free()
        fmu.cleanup()


def test_fmu_refuses_bad_parameters_and_domain_exits(nonlinear_fmu):
    proc = run_warm(f"""
        from cosim.host.fmi import ExtractedFmu, FmuInstance, FmuCallError
        fmu = ExtractedFmu({str(nonlinear_fmu)!r})
        for name, value in (("V_b", 0.0), ("P_s", 1.2e5), ("n_poly", 2.0), ("tau_v", 0.025)):
            p = FmuInstance(fmu, "p")
            try:
                p.instantiate(parameters={{name: value}})
                print("ACCEPTED", name)
            except FmuCallError as e:
                print("REFUSED", name, "|", str(e).replace(chr(10), " "))
            p.free()
        p = FmuInstance(fmu, "q")
        p.instantiate(parameters={{"n_poly": 1.0, "V_a0": 30.936588441682062e-6,
                                   "impulse": 0.0, "dz0": -100.0}})
        before = p.get(["z", "dz", "p_a"])
        try:
            p.do_step(0.0, 0.005)
            print("STEPPED")
        except FmuCallError as e:
            print("DISCARD", e.status, "|", str(e).replace(chr(10), " "))
        print("KEPT", p.get(["z", "dz", "p_a"]) == before)
    """)
    out = proc.stdout
    assert proc.returncode == 0, proc.stderr
    # A valve lag longer than the 20 ms that holds it: the command's delay would be negative.
    for name, bound in (("V_b", "> 0"), ("P_s", "P0"), ("n_poly", "[1, 1.67]"),
                        ("tau_v", "longer than the transport delay L = 0.02 s")):
        line = next(s for s in out.splitlines() if s.split()[1:2] == [name])
        assert line.startswith("REFUSED") and bound in line, line
    assert "DISCARD 2" in out and "refused" in out and "KEPT True" in out, out
