"""A study over the disturbance, by hand: the fixed cell is the scenario's run, the drawn one
differs as the drawn impulses say."""

from pathlib import Path

import numpy as np
import pytest

from cosim.host.engines import make_engine
from cosim.paper.disturbance import draw_uniform
from cosim.paper.metrics import rmse
from cosim.paper.scenarios import SCENARIOS
from cosim.report.disturbance import section as disturbance_section
from cosim.studies.study_file import study_from_dict
from cosim.studies.summary import summary_data, write_summary
from cosim.studies.sweep import plan_runs, run_chunk
from table_model.model import BALL_DROP_IMPULSE

SEEDS = (1, 2, 3)


@pytest.fixture(scope="module")
def study_and_rows():
    # Fig. 13's noise-free settings in process: every seed of the fixed cell is one run.
    study = study_from_dict({"name": "disturbance", "scenario": "impulse",
                             "methods": ["proposed", "conventional"], "seeds": list(SEEDS),
                             "engine": "inprocess",
                             "grid": [{"disturbance": ["fixed", "uniform"]}]})
    return study, run_chunk(plan_runs(study))


def by_hand(method, impulse=None, impulse_time=None):
    """The RMSE of one run of the impulse scenario's case, through the engine directly."""
    case = {c.key: c for c in SCENARIOS["impulse"].cases}[method]
    plant = dict(case.plant)
    if impulse is not None:
        plant.update(impulse=impulse, impulse_time=impulse_time)
    data = make_engine("inprocess").run(case.schedule, plant, case.controller)
    return rmse(data["time"], data["z"])


def test_the_fixed_cell_is_todays_run_and_deterministic(study_and_rows):
    study, rows = study_and_rows
    fixed = {(r["method"], r["seed"]): r["rmse"] for r in rows if r["cell"] == 0}
    today = {m: by_hand(m) for m in study.methods}
    for (method, seed), value in fixed.items():
        assert value == today[method]                  # bit for bit: the same run
    cell = summary_data(study, rows)["cells"][0]
    d = cell["difference"]["rmse"]
    # Noise-free and one impulse: the three seeds are one sample, reported as such.
    assert d["deterministic"] and cell["verdict"] == "deterministic"
    assert d["mean"] == pytest.approx(today["proposed"] - today["conventional"], rel=1e-12)
    assert d["ci_low"] is None and cell["adjusted"]["verdict"] == "deterministic"


def test_the_drawn_cell_differs_as_the_drawn_impulses_say(study_and_rows):
    study, rows = study_and_rows
    diffs = []
    for seed in SEEDS:
        u1, u2 = draw_uniform(seed)
        J, t = BALL_DROP_IMPULSE * (0.8 + 0.4 * u1), 1.0 + 0.020 * u2
        hand = {m: by_hand(m, J, t) for m in study.methods}
        stored = {r["method"]: r["rmse"] for r in rows if r["cell"] == 1 and r["seed"] == seed}
        assert stored == pytest.approx(hand, rel=1e-12)
        diffs.append(hand["proposed"] - hand["conventional"])
    cell = summary_data(study, rows)["cells"][1]
    d = cell["difference"]["rmse"]
    # The seeds now sample the disturbance: three different differences, a t interval.
    assert len(set(diffs)) == 3 and not d["deterministic"]
    assert d["mean"] == pytest.approx(np.mean(diffs), rel=1e-12)
    half = 4.302652729911275 * np.std(diffs, ddof=1) / np.sqrt(3)      # t(0.975, 2)
    assert d["ci_low"] == pytest.approx(np.mean(diffs) - half, rel=1e-9)
    assert d["ci_high"] == pytest.approx(np.mean(diffs) + half, rel=1e-9)


def test_the_report_shows_both_cells(study_and_rows, tmp_path):
    study, rows = study_and_rows
    write_summary(study, rows, tmp_path / "studies" / "disturbance")
    text = disturbance_section(tmp_path)
    lines = [line for line in text.splitlines() if line.startswith("| fixed")
             or line.startswith("| uniform")]
    assert len(lines) == 2
    fixed = summary_data(study, rows)["cells"][0]["difference"]["rmse"]
    assert f"{fixed['mean'] * 1e6:+.3g} (every one of 3 seeds)" in lines[0]
    assert "deterministic (every seed)" in lines[0]
    # The words say the same numbers: the fixed margin, the drawn interval.
    drawn = summary_data(study, rows)["cells"][1]["difference"]["rmse"]
    words = next(line for line in text.splitlines() if line.startswith("- **Tab. 1 (RMSE)**"))
    assert f"smaller by {-fixed['mean'] * 1e6:.3g} um" in words or fixed["mean"] > 0
    assert f"the difference is {drawn['mean'] * 1e6:+.3g} [" in words


def test_cosim_run_draws_the_impulse_per_run_seed(tmp_path):
    import csv
    import json

    from cosim.cli import main, variant_folder
    assert main(["run", "impulse", "--engine", "inprocess", "--disturbance", "uniform",
                 "--no-figures", "--out", str(tmp_path)]) == 0
    metrics = json.loads((tmp_path / "impulse" / "metrics.json").read_text())
    origin = metrics["provenance"]
    assert origin["disturbance"]["distribution"] == "uniform"
    u1, u2 = draw_uniform(1)                       # run 1 of base seed 0: plant seed 1
    J, t = BALL_DROP_IMPULSE * (0.8 + 0.4 * u1), 1.0 + 0.020 * u2
    assert origin["cases"]["proposed"]["impulses"] == [[pytest.approx(J), pytest.approx(t)]]
    with open(tmp_path / "impulse" / "proposed.csv") as f:
        rows = list(csv.DictReader(f))
    time = np.array([float(r["time"]) for r in rows])
    z = np.array([float(r["z"]) for r in rows])
    # The ball hits at the drawn time, between two 5 ms steps: nothing moves before it.
    assert np.all(z[time < t] == 0.0) and z[time > t + 0.005].min() < -1e-4
    # The run equals the engine's run with the drawn impulse (the claims' convergence time
    # counts from the drawn time too).
    assert metrics["proposed"]["rmse"] == pytest.approx(by_hand("proposed", J, t), rel=1e-12)
    assert variant_folder(disturbance="uniform") == "uniform"


def test_sweep_disturbance_option_replaces_the_studys_and_is_checked():
    from cosim.cli import _parser, _sweep_study
    from cosim.studies.study_file import StudyError
    argv = ["sweep", "--scenario", "experiment", "--param", "plant.L=0.02", "--seeds", "2"]
    drawn = _sweep_study(_parser().parse_args(argv))
    fixed = _sweep_study(_parser().parse_args(argv + ["--disturbance", "fixed"]))
    assert drawn.disturbance.random and not fixed.disturbance.random
    assert "impulse" in drawn.run_parameters(0, "proposed", 1)[0]
    assert "impulse" not in fixed.run_parameters(0, "proposed", 1)[0]
    # A late impulse fits the fixed run but not its drawn window.
    late = ["--set", "plant.impulse_time=4.99"]
    _sweep_study(_parser().parse_args(argv + late + ["--disturbance", "fixed"]))
    with pytest.raises(StudyError, match=r"\[4\.99, 5\.01\) s lies outside the run"):
        _sweep_study(_parser().parse_args(argv + late))
    # A study file: its distribution replaced, its ranges kept; not over a disturbance axis.
    from cosim.cli import UsageError
    studies = Path(__file__).resolve().parents[1] / "studies"
    study = _sweep_study(_parser().parse_args(["sweep", str(studies / "robustness_reduced.toml"),
                                               "--disturbance", "fixed"]))
    assert not study.disturbance.random and len(study.cells) == 48
    with pytest.raises(UsageError, match="has a disturbance axis in its grid"):
        _sweep_study(_parser().parse_args(["sweep", str(studies / "disturbance.toml"),
                                           "--disturbance", "fixed"]))


def test_fixed_runs_keep_the_ids_of_the_studies_before_the_distribution():
    # The run id hashes the run's identity (plan_runs); a fixed impulse adds nothing to it,
    # so a store written before the distribution existed is found again, run for run.
    import hashlib
    import json
    fixed = study_from_dict({"name": "t", "scenario": "impulse", "methods": ["proposed"],
                             "seeds": [4], "engine": "inprocess", "disturbance": "fixed",
                             "grid": [{"plant.L": [0.02]}]})
    (spec,) = plan_runs(fixed)
    case = SCENARIOS["impulse"].cases[0]
    s = case.schedule
    identity = {"study": "t", "method": "proposed", "seed": 4, "engine": "inprocess",
                "build": None, "fmus": [],
                "schedule": [s.T_plant, s.T_y, s.stop_time, s.start_time, s.master_delay],
                "plant": {**case.plant, "L": 0.02, "seed": 4},
                "controller": dict(case.controller)}
    assert spec.run_id == hashlib.sha256(json.dumps(identity, sort_keys=True).encode()
                                         ).hexdigest()[:32]
    drawn = study_from_dict({"name": "t", "scenario": "impulse", "methods": ["proposed"],
                             "seeds": [4], "engine": "inprocess",
                             "grid": [{"plant.L": [0.02]}]})
    assert plan_runs(drawn)[0].run_id != spec.run_id     # another run: another id
