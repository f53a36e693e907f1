"""The large-signal comparison of the linear and nonlinear plant FMUs: numbers, figure, script."""

import json

import matplotlib.image
import numpy as np
import pytest

from cosim.paper.plant_comparison import (CASES, FIGURE, LINEAR_MODEL, NONLINEAR_MODEL, NUMBERS,
                                          PlantComparisonError, compare_plants, departure, figure,
                                          write_outputs)
from fmu_build.python_build import build_all
from plant_fmu.nonlinear.plant import (DEFAULT_NONLINEAR_PARAMETERS, NonlinearPlantSimulator,
                                       derive_parameters)
from plant_fmu.parameters import NONLINEAR_DEFAULT_PARAMETERS
from plant_fmu.simulator import PlantSimulator
from table_model.model import (DEFAULT_COEFFICIENTS, TRANSPORT_DELAY, VALVE_FLOW_MINUS,
                               VALVE_FLOW_PLUS, continuous_matrices)

STOP, STEP = 3.0, 0.005
TAU_V = DEFAULT_NONLINEAR_PARAMETERS.tau_v
P0 = DEFAULT_NONLINEAR_PARAMETERS.P0


@pytest.fixture(scope="module")
def plant_fmus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plants")
    built = build_all(folder, names=[LINEAR_MODEL, NONLINEAR_MODEL])
    return folder, built[LINEAR_MODEL], built[NONLINEAR_MODEL]


@pytest.fixture(scope="module")
def result(plant_fmus):
    _, linear, nonlinear = plant_fmus
    return compare_plants(linear, nonlinear, stop_time=STOP, T_plant=STEP)


def steady_state_gain_z():
    """Final z per kilogram of air added [m/kg], from A_c's null vectors (not the model's formula).

    The right null vector v is the direction of the rest states; the left one w
    is conserved but for the inflow, ``w @ x`` grows by ``w @ B_c`` per kg.
    """
    A, B, _ = continuous_matrices(DEFAULT_COEFFICIENTS)
    _, _, vt = np.linalg.svd(A)
    v = vt[-1]                                   # A v = 0
    _, _, vt_left = np.linalg.svd(A.T)
    w = vt_left[-1]                              # w A = 0
    return float(v[0] * (w @ B[:, 0]) / (w @ v))


def core_run(sim, u_of_t):
    """z and p_a of a plain-Python plant at every 5 ms point over STOP seconds."""
    times = np.arange(round(STOP / STEP) + 1) * STEP
    rows = [sim.x.copy()]
    for t, t_next in zip(times[:-1], times[1:]):
        rows.append(sim.advance(t_next, u_of_t(t)).copy())
    rows = np.array(rows)
    return rows[:, 0], rows[:, 2]


# --- numbers on synthetic arrays -----------------------------------------------------------

def test_departure_numbers_of_known_arrays():
    t = np.linspace(0.0, 1.0, 101)
    z_lin = 1e-3 * (1.0 - np.exp(-5 * t))
    z_nl = 1.02 * z_lin
    p_lin, p_nl = np.full_like(t, 1000.0), np.full_like(t, -2000.0)
    d = departure(z_lin, z_nl, p_lin, p_nl, P0=1e5)
    assert d["peak_linear"] == pytest.approx(z_lin.max())
    assert d["peak_nonlinear"] == pytest.approx(1.02 * z_lin.max())
    assert d["departure"] == pytest.approx(0.02)
    assert d["final_relative_difference"] == pytest.approx(0.02)
    assert d["pressure_peak_linear"] == pytest.approx(0.01)
    assert d["pressure_peak_nonlinear"] == pytest.approx(0.02)
    # A response that returns to rest has no permanent displacement to compare.
    ring = 1e-3 * np.exp(-10 * t) * np.sin(40 * t)
    assert departure(ring, 1.01 * ring, p_lin, p_nl, 1e5)["final_relative_difference"] is None
    with pytest.raises(ValueError, match="same non-empty shape"):
        departure(z_lin, z_nl[:-1], p_lin, p_nl, 1e5)


def test_equilibrium_pressure_is_the_weight_over_the_area():
    # The spring carries the table: A_e (P0 - P_atm) = m g.
    p = DEFAULT_NONLINEAR_PARAMETERS
    assert p.A_e * (p.P0 - p.P_atm) == pytest.approx(p.m * p.g, rel=1e-12)


# --- through the FMUs ---------------------------------------------------------------------

def test_the_numbers_are_those_of_the_recorded_runs(result):
    assert set(result["cases"]) == {c.key for c in CASES}
    assert result["settings"]["P0"] == pytest.approx(P0, rel=1e-12)
    assert result["settings"]["tau_v"] == TAU_V
    for key, c in result["cases"].items():
        runs = result["runs"][key]
        lin, nl = runs["linear"], runs["nonlinear"]
        assert lin["time"][-1] == pytest.approx(STOP) and len(lin["time"]) == 601
        peak = np.abs(lin["z"]).max()
        assert c["peak_linear"] == peak
        assert c["departure"] == pytest.approx(np.abs(nl["z"] - lin["z"]).max() / peak,
                                               rel=1e-12)
        assert c["pressure_peak_nonlinear"] == pytest.approx(np.abs(nl["p_a"]).max() / P0,
                                                             rel=1e-12)


def test_the_fmus_give_the_cores_responses(result):
    # Independent of the FMI layer and the master: the plain-Python plants directly.
    pulse = CASES[0].pulse
    z_lin, p_lin = core_run(PlantSimulator(impulse=0.0), pulse)
    # The FMU's L = 20 ms includes the valve lag: the core's command waits L - tau_v.
    z_nl, p_nl = core_run(NonlinearPlantSimulator(impulse=0.0, L=TRANSPORT_DELAY - TAU_V), pulse)
    runs = result["runs"]["pulse_5ms"]
    scale = np.abs(z_lin).max()
    assert np.abs(runs["linear"]["z"] - z_lin).max() <= 1e-9 * scale
    assert np.abs(runs["nonlinear"]["z"] - z_nl).max() <= 1e-6 * scale
    assert np.abs(runs["nonlinear"]["p_a"] - p_nl).max() <= 1e-6 * np.abs(p_lin).max()


def test_small_pulse_is_within_one_percent_with_the_lag_inside_L(result):
    c = result["cases"]["pulse_5ms"]
    # The valve lag counted inside the 20 ms (the default): the small-signal agreement the
    # linearization promises, with no second linear run (the total delays are equal).
    assert result["settings"]["tau_v_in_L"] is True
    assert result["settings"]["L_equivalent"] == pytest.approx(TRANSPORT_DELAY)
    assert c["departure"] < 0.01 and "against_lagged" not in c
    assert "linear_lagged" not in result["runs"]["pulse_5ms"]
    # Both plants add the commanded air (the lag delays the flow, it keeps its area).
    assert c["air"]["linear"] == pytest.approx(VALVE_FLOW_PLUS * 0.005, rel=1e-9)
    assert c["air"]["nonlinear"] == pytest.approx(VALVE_FLOW_PLUS * 0.005, rel=1e-6)


def test_lag_on_top_of_L_is_compared_against_L_plus_tau_v(plant_fmus):
    _, linear, nonlinear = plant_fmus
    r = compare_plants(linear, nonlinear, cases=CASES[:1], stop_time=STOP, T_plant=STEP,
                       nonlinear_overrides={"tau_v_in_L": False})
    c, runs = r["cases"]["pulse_5ms"], r["runs"]["pulse_5ms"]
    # Against L alone the 2 ms lag on top shows (about 4 % of the peak) ...
    assert 0.02 < c["departure"] < 0.08
    # ... against L + tau_v it is the small-signal agreement again, over that run's peak.
    lag = c["against_lagged"]
    assert lag["L"] == pytest.approx(TRANSPORT_DELAY + TAU_V) and lag["departure"] < 0.01
    peak = np.abs(runs["linear_lagged"]["z"]).max()
    assert lag["peak_linear"] == peak
    assert lag["departure"] == pytest.approx(
        np.abs(runs["nonlinear"]["z"] - runs["linear_lagged"]["z"]).max() / peak, rel=1e-12)


def test_200ms_pulse_departs_boundedly_and_the_linear_plant_integrates(result):
    c = result["cases"]["pulse_200ms_plus"]
    assert 1e-3 < c["departure"] < 0.05
    # The linear plant's permanent rise: G+ * 0.2 s of air times its steady-state gain.
    analytic = VALVE_FLOW_PLUS * 0.2 * steady_state_gain_z()
    assert c["final_linear"] == pytest.approx(analytic, rel=1e-3)
    # The nonlinear plant adds the same air (choked supply), the polytrope bends the rise.
    assert c["air"]["nonlinear"] == pytest.approx(VALVE_FLOW_PLUS * 0.2, rel=1e-6)
    assert 1e-4 < abs(c["final_relative_difference"]) < 0.01
    assert 0.02 < c["pressure_peak_nonlinear"] < 0.1          # kPa, not Pa: a large signal


def test_200ms_exhaust_pulse_removes_less_air(result):
    c = result["cases"]["pulse_200ms_minus"]
    commanded = VALVE_FLOW_MINUS * 0.2
    assert c["air"]["commanded"] == pytest.approx(commanded)
    assert c["air"]["linear"] == pytest.approx(commanded, rel=1e-9)
    # The exhaust's flow falls with the spring pressure: a few per cent less air leaves.
    assert 0.9 * abs(commanded) < -c["air"]["nonlinear"] < abs(commanded)
    assert c["air"]["relative_difference"] == pytest.approx(
        (c["air"]["nonlinear"] - c["air"]["linear"]) / abs(c["air"]["linear"]))
    # Less air out: the table ends higher than the linear plant's.
    assert c["final_nonlinear"] > c["final_linear"] and c["final_relative_difference"] > 0


def test_ball_impulse_stays_close_and_returns_to_rest(result):
    c = result["cases"]["ball_impulse"]
    assert 1e-5 < c["departure"] < 0.005
    assert c["final_relative_difference"] is None and "air" not in c
    assert c["impulse"] == {"time": 0.5,
                            "size": NONLINEAR_DEFAULT_PARAMETERS["impulse"]}
    # The impulse displaces the table by millimetres, at 0.5 s (not before).
    z = result["runs"]["ball_impulse"]["linear"]["z"]
    t = result["runs"]["ball_impulse"]["linear"]["time"]
    assert c["peak_linear"] > 1e-3 and np.all(z[t < 0.5 - 1e-9] == 0.0)


def test_instant_valves_make_the_small_pulse_linear(plant_fmus):
    _, linear, nonlinear = plant_fmus
    r = compare_plants(linear, nonlinear, cases=CASES[:1], stop_time=STOP, T_plant=STEP,
                       nonlinear_overrides={"tau_v": 0.0})
    c = r["cases"]["pulse_5ms"]
    assert r["settings"]["tau_v"] == 0.0 and "against_lagged" not in c
    assert c["departure"] < 0.01
    # And the same through the core with tau_v = 0.
    z_nl, _ = core_run(NonlinearPlantSimulator(derive_parameters(tau_v=0.0), impulse=0.0),
                       CASES[0].pulse)
    assert np.abs(r["runs"]["pulse_5ms"]["nonlinear"]["z"] - z_nl).max() <= \
        1e-6 * c["peak_linear"]


def test_swapped_fmus_are_refused_by_name(plant_fmus):
    _, linear, nonlinear = plant_fmus
    with pytest.raises(PlantComparisonError,
                       match=f"is the FMU of model {NONLINEAR_MODEL}, not {LINEAR_MODEL}$"):
        compare_plants(nonlinear, linear, cases=CASES[:1])


# --- outputs ------------------------------------------------------------------------------

def test_figure_has_a_column_per_case_with_z_difference_and_pressure(result):
    import matplotlib.pyplot as plt
    fig = figure(result)
    try:
        labels = [ax.get_label() for ax in fig.axes]
        assert len(fig.axes) == 3 * len(CASES)
        assert labels == [f"{row} {c.key}" for row in ("z", "difference", "p_a") for c in CASES]
        by = {ax.get_label(): ax for ax in fig.axes}
        assert by["p_a pulse_5ms"].get_ylabel().endswith("[kPa]")
        assert by["z pulse_5ms"].get_ylabel() == "z [um]"          # 69 um peak
        assert by["z pulse_200ms_plus"].get_ylabel() == "z [mm]"   # 1.4 mm peak
        title = by["z pulse_200ms_plus"].get_title()
        assert f"{result['cases']['pulse_200ms_plus']['departure'] * 100:.2g} %" in title
        # The lag counted inside L: no third curve (L + tau_v) for the pulses.
        assert len(by["z pulse_5ms"].get_lines()) == 2
        assert len(by["z ball_impulse"].get_lines()) == 2
    finally:
        plt.close(fig)


@pytest.mark.slow
def test_outputs_are_a_png_and_the_numbers(result, tmp_path):
    png, numbers = write_outputs(result, tmp_path / "ls")
    assert png == tmp_path / "ls" / FIGURE and numbers == tmp_path / "ls" / NUMBERS
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    height, width = matplotlib.image.imread(png).shape[:2]
    assert (width, height) == (round(4.2 * len(CASES) * 110), round(9.0 * 110))
    data = json.loads(numbers.read_text())
    assert data["format"] == 1 and "runs" not in data
    assert data["cases"]["pulse_5ms"]["departure"] == result["cases"]["pulse_5ms"]["departure"]
    # The lag inside L: no second linear run, so no number against L + tau_v.
    assert "against_lagged" not in data["cases"]["pulse_5ms"]
    assert data["settings"]["tau_v_in_L"] is True
    assert data["settings"]["fmus"]["nonlinear"]["guid"]
    assert sorted(p.name for p in (tmp_path / "ls").iterdir()) == sorted([FIGURE, NUMBERS])


@pytest.mark.slow
def test_script_writes_both_files_and_names_missing_fmus(plant_fmus, tmp_path, capsys):
    import importlib.util

    from fmu_build.catalogue import REPO
    spec = importlib.util.spec_from_file_location("compare_plants",
                                                  REPO / "scripts" / "compare_plants.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    folder, _, _ = plant_fmus
    assert script.main(["--fmus", str(folder), "--out", str(tmp_path / "o")]) == 0
    text = capsys.readouterr().out
    assert all(f"  {c.key}: peak |z|" in text for c in CASES)
    assert (tmp_path / "o" / FIGURE).is_file() and (tmp_path / "o" / NUMBERS).is_file()
    assert script.main(["--fmus", str(tmp_path / "none"), "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "scripts/build_fmus.py" in err
    assert not (tmp_path / "p").exists()
