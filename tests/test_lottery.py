"""The lottery: the rest position counted in air quanta, the bands, the outputs, bad input."""

import json

import pytest

from cosim.cli import main
from cosim.layout import LOTTERY_CSV, LOTTERY_FIGURE, LOTTERY_JSON, lottery_folder
from cosim.report.lottery import section as lottery_section
from cosim.studies.lottery import (FIELDS, bands, pulse_offsets, rest_offset, run_lottery,
                                   summarise, write_outputs)
from plant_fmu.simulator import PlantSimulator
from table_model.model import VALVE_FLOW_MINUS, VALVE_FLOW_PLUS


@pytest.fixture(scope="module")
def ten_runs():
    # The Fig. 13 settings in process (the Python cores): 5 impulses x 2 laws.
    return run_lottery(None, "impulse", impulses=[0.3, 0.6, 0.757, 1.0, 1.3], delays=[0.020])


def test_one_quantum_moves_the_rest_as_a_long_open_loop_run_shows():
    # Independent of the formula: the exact plant, one 5 ms pulse, 40 s to come to rest.
    for level, expected in ((VALVE_FLOW_PLUS, 31.6e-6), (VALVE_FLOW_MINUS, -30.1e-6)):
        sim = PlantSimulator(impulse=0.0)
        sim.advance(0.005, level, 0.0)
        for k in range(2, 8001):
            sim.advance(0.005 * k, 0.0, 0.0)
        plus, minus = pulse_offsets(VALVE_FLOW_PLUS, VALVE_FLOW_MINUS, 0.005)
        offset = plus if level > 0 else minus
        assert sim.x[0] == pytest.approx(offset, rel=1e-9, abs=1e-15)
        assert offset == pytest.approx(expected, abs=0.1e-6)     # the figures users quote


def test_rest_offset_counts_quanta_and_the_initial_state():
    T = 0.005
    u = [0, VALVE_FLOW_PLUS, VALVE_FLOW_PLUS, VALVE_FLOW_MINUS, 0, VALVE_FLOW_PLUS]  # last: after
    r = rest_offset(u, T)
    plus, minus = pulse_offsets(VALVE_FLOW_PLUS, VALVE_FLOW_MINUS, T)
    assert (r["n_plus"], r["n_minus"]) == (2, 1)
    assert r["net_air"] == pytest.approx((2 * VALVE_FLOW_PLUS + VALVE_FLOW_MINUS) * T)
    assert r["rest"] == pytest.approx(2 * plus + minus, rel=1e-12)
    # A state off the equilibrium rests where its own air content puts it: an initial z0
    # alone (no air added) comes back to less than z0 (the spring's pressure drives it).
    sim = PlantSimulator(impulse=0.0, x0=[1e-4, 0.0, 0.0, 0.0])
    for k in range(1, 8001):
        sim.advance(0.005 * k, 0.0, 0.0)
    assert rest_offset([0.0, 0.0], T, x0=[1e-4, 0, 0, 0])["rest"] == pytest.approx(sim.x[0],
                                                                                  rel=1e-9)


def test_ten_runs_rest_where_their_net_air_says_to_1um(ten_runs):
    assert len(ten_runs) == 10 and {r["method"] for r in ten_runs} == {"proposed",
                                                                       "conventional"}
    for r in ten_runs:
        assert set(r) == set(FIELDS)
        assert r["quiet_for"] >= 1.0, r                     # the valve is quiet at the end
        assert abs(r["rest_predicted"] - r["rest_measured"]) <= 1e-6, r
        # Every run ends on the lattice: n+ G+ + n- G- quanta, whatever they add up to.
        plus, minus = pulse_offsets(VALVE_FLOW_PLUS, VALVE_FLOW_MINUS)
        assert r["rest_predicted"] == pytest.approx(r["n_plus"] * plus + r["n_minus"] * minus,
                                                    rel=1e-9, abs=1e-12)
    # Runs differ by the quanta they end with, not by a continuum: the rests are lattice
    # points far apart compared with the 1 um agreement.
    rests = sorted({round(r["rest_measured"] * 1e6, 1) for r in ten_runs})
    assert len(rests) >= 3


def test_bands_join_neighbouring_grid_points():
    js = [0.20, 0.21, 0.22, 0.23, 0.24, 0.25]
    assert bands(js, [True, True, False, True, False, True]) == [(0.20, 0.21), (0.23, 0.23),
                                                                 (0.25, 0.25)]
    assert bands(js, [False] * 6) == []
    assert bands([0.1, 0.3, 0.5], [True, True, False], step=0.1) == [(0.1, 0.1), (0.3, 0.3)]


def _row(L, J, method, rmse, settles=True):
    return {"scenario": "s", "L": L, "impulse": J, "method": method, "rmse": rmse,
            "settles": settles, "convergence_time": 1.0 if settles else None, "n_plus": 1,
            "n_minus": 0, "net_air": 1e-6, "rest_predicted": 2e-5, "rest_measured": 2.05e-5,
            "last_switch": 1.5, "quiet_for": 3.5}


def test_summary_by_hand():
    rows = [_row(0.02, j, m, r, s) for j, m, r, s in (
        (0.7, "proposed", 5e-5, True), (0.7, "conventional", 4e-5, True),
        (0.75, "proposed", 5e-5, True), (0.75, "conventional", 1.6e-4, False),
        (0.8, "proposed", 6e-5, True), (0.8, "conventional", 1.6e-4, False))]
    s = summarise(rows, paper_impulse=0.757)
    (e,) = s["delays"]
    assert e["paper_grid_impulse"] == 0.75 and e["proposed_better"] == pytest.approx(2 / 3)
    assert e["methods"]["conventional"]["never_settles"] == [(0.75, 0.8)]
    assert e["methods"]["conventional"]["settle_share"] == pytest.approx(1 / 3)
    assert e["methods"]["proposed"]["rmse_at_paper"] == 5e-5
    assert e["methods"]["conventional"]["rmse_median"] == 1.6e-4
    assert s["lattice"]["runs"] == 6 and s["lattice"]["max_error"] == pytest.approx(5e-7)


def test_outputs_and_the_report_section(ten_runs, tmp_path):
    paths = write_outputs(ten_runs, lottery_folder("impulse", tmp_path))
    assert [paths[k].name for k in ("json", "csv", "figure")] == [LOTTERY_JSON, LOTTERY_CSV,
                                                                  LOTTERY_FIGURE]
    data = json.loads(paths["json"].read_text())
    assert data["rows"] == json.loads(json.dumps(ten_runs))
    assert paths["figure"].stat().st_size > 10_000
    lines = paths["csv"].read_text().splitlines()
    assert lines[0] == ",".join(FIELDS) and len(lines) == 11
    text = lottery_section(tmp_path)
    assert "### `impulse` settings, noise-free" in text
    r = next(r for r in ten_runs if r["impulse"] == 0.757 and r["method"] == "conventional")
    assert f"{r['rest_predicted'] * 1e6:+.1f} / {r['rest_measured'] * 1e6:+.1f}" in text
    assert "lottery/impulse/lottery.png" in text


@pytest.mark.parametrize("argv, words", [
    (["--impulses", "1:0.5:0.1"], "--impulses 1:0.5:0.1: the range is empty"),
    (["--impulses", "a:b"], "expected LO:HI:STEP"),
    (["--delays", "0.0123", "--impulses", "0.7:0.7:0.1", "--engine", "inprocess"],
     "delay L = 0.0123 s: expected a multiple >= 0 of the plant step 0.005 s"),
    (["--scenario", "pulse", "--engine", "inprocess"], "scenario 'pulse' has no closed-loop case"),
    (["--scenario", "nope", "--engine", "inprocess"], "unknown scenario 'nope'"),
])
def test_bad_input_is_one_line_before_any_run(argv, words, capsys, tmp_path):
    assert main(["lottery", "--out", str(tmp_path / "x"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert not (tmp_path / "x").exists()
