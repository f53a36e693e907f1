"""``cosim sweep`` on real Dask clusters: the same metrics as runs made one by one, FMUs
shipped to workers in another directory, resume, a killed worker, Ctrl-C, bad input.

Every sweep runs the real command in a subprocess (``.venv/bin/cosim``), on the FMUs
built for the test run; the cluster is the command's own LocalCluster of 2 workers
where that is what a test is about, else the test run's one ``dask scheduler`` with 2
``dask worker`` processes in another directory (conftest's ``dask_cluster``).
"""

import hashlib
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import psutil
import pytest

from cosim.cli import main
from cosim.host.fmi import ExtractedFmu
from cosim.host.fmus import run_cosim
from cosim.host.inprocess import run_inprocess
from cosim.paper.metrics import convergence_time
from cosim.studies.study_file import StudyError, load_study, study_from_dict
from cosim.studies.store import ResultsStore
from cosim.studies.sweep import FmuBlob, plan_runs
from fmu_build.catalogue import build_folder, plant_fmu
from helpers import CONTROLLER, PLANT, free_port

BIN = Path(sys.executable).parent
NONLINEAR = plant_fmu("nonlinear").model


@pytest.fixture()
def env(tmp_path):
    """A user's environment without the virtualenv activated, with a private TMPDIR."""
    tmp = tmp_path / "tmpdir"
    tmp.mkdir()
    base = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    base["TMPDIR"] = str(tmp)
    return base


def cosim(args, env, cwd, timeout=300):
    return subprocess.run([str(BIN / "cosim"), *map(str, args)], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=timeout)


def study_file(folder, name, grid, seeds, methods=("proposed", "conventional"),
               engine="fmu", scenario="experiment"):
    lines = [f'name = "{name}"', f'scenario = "{scenario}"',
             f"methods = {json.dumps(list(methods))}", f"seeds = {seeds}",
             f'engine = "{engine}"', "[[grid]]"]
    lines += [f'"{k}" = {json.dumps(v)}' for k, v in grid.items()]
    path = Path(folder) / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def stored(path, study):
    with ResultsStore(path) as store:
        return {(r["cell"], r["method"], r["seed"]): r for r in store.rows(study)}


def count(path):
    """Rows in the store, read as another process would while the sweep writes."""
    if not Path(path).exists():
        return 0
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=10)
    try:
        return db.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
    except sqlite3.OperationalError:        # the table is not there yet
        return 0
    finally:
        db.close()


def one_by_one(study, fmus=None):
    """Every run of ``study`` made here, one after the other, without Dask.

    Each cell on its plant model: the FMU of that model (``fmus`` by model name)
    or the in-process core of that model. The metrics straight from the samples:
    RMSE of z over 2-4 s, convergence time after the impulse (None: never
    settles), valve switchings of the held command, largest |z|.
    """
    if fmus is not None:
        plants = {m: ExtractedFmu(fmus[plant_fmu(m).model]) for m in study.plant_models}
        controller = ExtractedFmu(fmus[CONTROLLER])
    out = {}
    try:
        for cell in range(len(study.cells)):
            model = study.plant_model(cell)
            for method in study.methods:
                for seed in study.seeds:
                    p, c = study.run_parameters(cell, method, seed)
                    schedule = study.case(method).schedule
                    data = (run_cosim(schedule, plants[model], controller, p, c)
                            if fmus is not None
                            else run_inprocess(schedule, p, c, plant_model=model))
                    t, z, u = data["time"], data["z"], data["u"]
                    window = (t >= 2.0 - 1e-9) & (t <= 4.0 + 1e-9)
                    settle = convergence_time(t, z, p.get("impulse_time", 1.0))
                    out[(cell, method, seed)] = {
                        "rmse": float(np.sqrt(np.mean(z[window] ** 2))),
                        "convergence_time": None if np.isnan(settle) else settle,
                        "settles": not np.isnan(settle),
                        "switches": int(np.count_nonzero(np.diff(u[:-1]))),
                        # changes of u at samples after 3 s (the last sample's u is unset)
                        "tail_switches": int(np.count_nonzero(
                            (np.diff(u[:-1]) != 0) & (t[1:-1] > 3.0 + 1e-9))),
                        "peak": float(np.max(np.abs(z)))}
    finally:
        if fmus is not None:
            for fmu in (*plants.values(), controller):
                fmu.cleanup()
    return out


def assert_same_metrics(rows, expected):
    assert set(rows) == set(expected)
    for key, want in expected.items():
        row = rows[key]
        assert row["status"] == "ok" and row["message"] == "", row
        assert {m: row[m] for m in want} == want, key       # identical, not close


def assert_one_line_error(proc, *words):
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cosim: "), proc.stderr
    assert "Traceback" not in proc.stderr
    for word in words:
        assert word in lines[0], lines[0]


# -- the command's own LocalCluster ------------------------------------------------------------

@pytest.mark.dask
def test_local_cluster_gives_the_runs_made_one_by_one(fmus, tmp_path, env):
    path = study_file(tmp_path, "small", {"controller.dV_threshold": [-1e6, 0.0]}, seeds=3)
    out = tmp_path / "out"
    proc = cosim(["sweep", path, "--workers", "2", "--plant-fmu", fmus[PLANT],
                  "--controller-fmu", fmus[CONTROLLER], "--out", out], env, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "12 runs computed" in proc.stdout and "0 failed" in proc.stdout
    # the summary's figure of the one-parameter sub-grid (the other sweeps here skip it)
    assert [p.name for p in out.glob("*.png")] == ["subgrid01_controller.dV_threshold.png"]
    rows = stored(out / "results.sqlite", "small")
    study = load_study(path)
    assert_same_metrics(rows, one_by_one(study, fmus))
    guids = {FmuBlob.read(fmus[n]).guid for n in (PLANT, CONTROLLER)}
    for row in rows.values():
        assert {row["plant_guid"], row["controller_guid"]} == guids
        assert (row["engine"], row["build"]) == ("fmu", "python")
        assert row["params"] == study.cells[row["cell"]] and row["wall_s"] > 0
    # the workers extracted the FMUs into the temp folder and removed them at exit
    left = [p.name for p in Path(env["TMPDIR"]).iterdir() if p.name != "dask-scratch-space"]
    assert not left


@pytest.mark.dask
@pytest.mark.xdist_group("dask_cluster")
def test_resume_computes_only_the_missing_runs(dask_cluster, tmp_path, env):
    path = study_file(tmp_path, "resume", {"plant.z0": [0.0, 1e-4]}, seeds=4,
                      engine="inprocess")
    out = tmp_path / "out"
    # No figures: test_local_cluster_gives_the_runs_made_one_by_one checks the command
    # draws them, tests/test_study_summary.py what they show.
    args = ["sweep", path, "--scheduler", dask_cluster["address"], "--out", out, "--no-figures"]
    first = cosim(args, env, tmp_path)
    assert first.returncode == 0, first.stderr
    assert "16 runs computed" in first.stdout
    assert (out / "summary.md").is_file() and not list(out.glob("*.png"))
    db = out / "results.sqlite"

    def stamps():
        with sqlite3.connect(db) as c:
            return dict(c.execute("SELECT run_id, stored_at FROM runs"))

    before = stamps()
    again = cosim(args, env, tmp_path)
    assert again.returncode == 0, again.stderr
    assert "0 runs computed" in again.stdout and "16 were stored already" in again.stdout
    assert stamps() == before
    removed = sorted(before)[3:8]
    with ResultsStore(db) as store:
        assert store.delete(removed) == 5
    third = cosim(args, env, tmp_path)
    assert third.returncode == 0, third.stderr
    assert "5 runs computed" in third.stdout
    after = stamps()
    assert set(after) == set(before)
    assert {r for r in after if after[r] != before[r]} == set(removed)
    # (their metrics: checked with every row's below, the fourth run touching none of them)
    # Rows stored before a metric existed (NULL there) are computed again, and only those.
    stale = sorted(after)[:3]
    with sqlite3.connect(db) as c:
        c.executemany("UPDATE runs SET tail_switches = NULL WHERE run_id = ?",
                      [(r,) for r in stale])
    fourth = cosim(args, env, tmp_path)
    assert fourth.returncode == 0, fourth.stderr
    assert "3 runs computed" in fourth.stdout
    final = stamps()
    assert {r for r in final if final[r] != after[r]} == set(stale)
    assert_same_metrics(stored(db, "resume"), one_by_one(load_study(path)))


@pytest.mark.dask
def test_ctrl_c_keeps_every_finished_run_and_a_rerun_completes(tmp_path, env):
    path = study_file(tmp_path, "interrupt", {"plant.z0": [0.0, 1e-4, 2e-4, -1e-4]},
                      seeds=8, engine="inprocess")          # 64 runs, 32 chunks
    out = tmp_path / "out"
    db = out / "results.sqlite"
    args = ["sweep", path, "--workers", "2", "--chunk", "2", "--out", out, "--no-figures"]
    proc = subprocess.Popen([str(BIN / "cosim"), *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
    deadline = time.monotonic() + 120
    while count(db) < 4 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "cosim: interrupted" and "Traceback" not in err
    kept = count(db)
    assert 4 <= kept < 64
    with ResultsStore(db) as store:
        assert store.integrity() == "ok"
        rows = store.rows("interrupt")
    assert len(rows) == kept and all(r["status"] == "ok" and r["rmse"] > 0 for r in rows)
    rerun = cosim(args, env, tmp_path)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{64 - kept} runs computed" in rerun.stdout
    assert count(db) == 64


# -- a cluster started by hand, in another directory -------------------------------------------

@pytest.mark.dask
@pytest.mark.xdist_group("dask_cluster")
def test_workers_in_another_directory_get_the_fmus_shipped(dask_cluster, fmus, tmp_path, env):
    client_home = tmp_path / "client"
    client_home.mkdir()
    for name in (PLANT, CONTROLLER):        # relative paths: they mean nothing to the workers
        shutil.copy(fmus[name], client_home / f"{name}.fmu")
    path = study_file(client_home, "remote", {"plant.b_u": [2.2e9, 3.2e9]}, seeds=2)
    proc = cosim(["sweep", path.name, "--scheduler", dask_cluster["address"], "--plant-fmu",
                  f"{PLANT}.fmu", "--controller-fmu", f"{CONTROLLER}.fmu", "--out", "res",
                  "--no-figures"],
                 env, client_home)
    assert proc.returncode == 0, proc.stderr
    rows = stored(client_home / "res" / "results.sqlite", "remote")
    assert_same_metrics(rows, one_by_one(load_study(path), fmus))
    workers = {r["worker"] for r in rows.values()}
    assert workers and all(w.startswith("tcp://127.0.0.1:") for w in workers)
    # each worker extracted the FMUs into its own temp folder, not the client's
    for name in (PLANT, CONTROLLER):
        assert list((dask_cluster["home"] / "tmp").glob(f"{name}_*/modelDescription.xml"))
        assert not list(Path(env["TMPDIR"]).glob(f"{name}_*"))


@pytest.mark.dask
@pytest.mark.xdist_group("dask_cluster")
def test_a_run_the_fmu_refuses_is_recorded_as_failed_and_the_sweep_goes_on(dask_cluster, fmus,
                                                                            tmp_path, env):
    path = study_file(tmp_path, "refused", {"controller.step4_range": [1, 3]}, seeds=2,
                      methods=["proposed"])
    out = tmp_path / "out"
    proc = cosim(["sweep", path, "--scheduler", dask_cluster["address"], "--plant-fmu",
                  fmus[PLANT], "--controller-fmu", fmus[CONTROLLER], "--out", out,
                  "--no-figures"], env, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "2 failed" in proc.stdout
    rows = stored(out / "results.sqlite", "refused")
    assert len(rows) == 4
    for (cell, _, _), row in rows.items():
        if cell == 0:
            assert row["status"] == "ok" and row["rmse"] > 0
        else:
            assert row["status"] == "failed"
            assert "step4_range = 3 must be 1" in row["message"], row["message"]
            assert all(row[m] is None for m in ("rmse", "convergence_time", "settles",
                                                "switches", "tail_switches", "peak"))


@pytest.mark.dask
@pytest.mark.xdist_group("dask_cluster")
def test_a_killed_worker_is_retried_and_every_run_is_stored_once(dask_cluster, tmp_path, env):
    path = study_file(tmp_path, "killed", {"plant.z0": [0.0, 1e-4, 2e-4, -1e-4]},
                      seeds=10, engine="inprocess")         # 80 runs, 16 chunks
    out = tmp_path / "out"
    db = out / "results.sqlite"
    proc = subprocess.Popen([str(BIN / "cosim"), "sweep", str(path), "--scheduler",
                             dask_cluster["address"], "--chunk", "5", "--out", str(out),
                             "--no-figures"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, cwd=tmp_path)
    deadline = time.monotonic() + 120
    while count(db) < 10 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    # the worker process itself (the child of the `dask worker` nanny), mid-chunk
    victim = psutil.Process(dask_cluster["workers"][0].pid).children(recursive=True)[0]
    at_kill = count(db)
    victim.send_signal(signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert at_kill < 80
    study = load_study(path)
    with sqlite3.connect(db) as c:
        ids = [r[0] for r in c.execute("SELECT run_id FROM runs")]
    assert len(ids) == len(set(ids)) == 80
    assert set(ids) == {s.run_id for s in plan_runs(study)}
    assert_same_metrics(stored(db, "killed"), one_by_one(study))


# -- bad input ---------------------------------------------------------------------------------

@pytest.mark.parametrize("args, words", [
    (["--param", "controller.nope=1,2"], ["controller", "'nope'"]),
    (["--param", "controller.kalman=maybe"], ["controller.kalman", "true or false"]),
    (["--param", "controller.dV_threshold="], ["no values", "empty"]),
    (["--param", "controller.seed=1,2"], ["'seed'", "plant FMU"]),
    (["--param", "plant.L=0.02", "--metrics", "rmse,nope"], ["'nope'", "metrics"]),
    (["--param", "plant.L=0.02", "--methods", "proposed,exact"], ["'exact'"]),
])
def test_bad_input_is_one_line_before_any_run(args, words, tmp_path, capsys):
    out = tmp_path / "out"
    status = main(["sweep", "--scenario", "experiment", *args, "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cosim: "), err
    for word in words:
        assert word in lines[0], lines[0]
    assert not out.exists()


@pytest.mark.slow
def test_a_bad_study_file_is_one_line_naming_the_file(tmp_path, env):
    path = study_file(tmp_path, "bad", {"plant.L": []}, seeds=2)
    proc = cosim(["sweep", path, "--out", tmp_path / "out"], env, tmp_path)
    assert proc.returncode == 2
    assert_one_line_error(proc, "bad.toml", "plant.L", "empty")
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_an_unreachable_scheduler_fails_in_one_line_within_seconds(tmp_path, env):
    address = f"tcp://127.0.0.1:{free_port()}"
    start = time.monotonic()
    proc = cosim(["sweep", "--scenario", "experiment", "--param", "plant.L=0.02",
                  "--engine", "inprocess", "--scheduler", address, "--out", tmp_path / "out"],
                 env, tmp_path, timeout=60)
    elapsed = time.monotonic() - start
    assert proc.returncode == 1
    assert_one_line_error(proc, "cannot reach the Dask scheduler", address)
    assert elapsed < 20, elapsed          # a short connect timeout, not a hang
    assert not (tmp_path / "out").exists()


# -- the plant model as a study parameter ------------------------------------------------------

REPO = Path(__file__).resolve().parents[1]


def fake_blob(name, build):
    """An FmuBlob with a made-up identity: planning runs needs no FMU file."""
    return FmuBlob(name, "{" + name + "}", hashlib.sha256(name.encode()).hexdigest(), build,
                   b"")


def old_run_id(study, spec, blobs):
    """A run's id by the formula of the sweeps before plant models (no plant model in it)."""
    s = spec.schedule
    # (the engine c's runs are the engine fmu's: robustness.toml had engine = "fmu" then)
    identity = {"study": study.name, "method": spec.method, "seed": spec.seed,
                "engine": "fmu" if study.engine == "c" else study.engine,
                "build": blobs[0].build if blobs else None,
                "fmus": [(b.guid, b.sha256) for b in blobs],
                "schedule": [s.T_plant, s.T_y, s.stop_time, s.start_time, s.master_delay],
                "plant": spec.plant, "controller": spec.controller}
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:32]


def test_adding_a_plant_axis_keeps_the_ids_of_the_linear_runs():
    raw = tomllib.loads((REPO / "studies" / "robustness.toml").read_text(encoding="utf-8"))
    reduced = load_study(REPO / "studies" / "robustness_reduced.toml")
    # robustness_reduced as it was before its plant sub-grid
    before = study_from_dict({**raw, "name": reduced.name, "seeds": len(reduced.seeds),
                              "grid": [g for g in raw["grid"] if "plant" not in g]})
    linear, nonlinear = fake_blob(PLANT, "native"), fake_blob(NONLINEAR, "python")
    controller = fake_blob(CONTROLLER, "native")
    old = plan_runs(before, (linear, controller))           # one plant blob, as before
    assert all(s.run_id == old_run_id(before, s, (linear, controller)) for s in old)
    new = plan_runs(reduced, ({"linear": linear, "nonlinear": nonlinear}, controller))
    lin = [s for s in new if s.plant_model == "linear"]
    nl = [s for s in new if s.plant_model == "nonlinear"]
    assert {s.run_id for s in lin} == {s.run_id for s in old} and len(lin) == len(old)
    assert len(nl) == 5 * 2 * 20 and not {s.run_id for s in nl} & {s.run_id for s in old}
    # the nonlinear runs: their own plant blob (here of another build), the same controller
    assert {(s.build, s.plant_guid, s.controller_guid) for s in nl} == {
        ("python", nonlinear.guid, controller.guid)}
    assert {(s.build, s.plant_guid) for s in lin} == {("native", linear.guid)}
    assert all(s.params["plant"] == "nonlinear" and "b_u" not in s.plant for s in nl)
    # in process as well
    from dataclasses import replace
    ip_before = replace(before, engine="inprocess", build=None)
    ip_old = plan_runs(ip_before)
    ip_new = plan_runs(replace(reduced, engine="inprocess", build=None))
    assert all(s.run_id == old_run_id(ip_before, s, ()) for s in ip_old)
    assert {s.run_id for s in ip_new if s.plant_model == "linear"} == {s.run_id for s in ip_old}
    with pytest.raises(ValueError, match="runs the nonlinear plant, but no FMU of it"):
        plan_runs(reduced, (linear, controller))


@pytest.mark.dask
@pytest.mark.xdist_group("dask_cluster")
def test_a_rerun_after_adding_a_plant_axis_computes_only_the_nonlinear_runs(dask_cluster, tmp_path,
                                                                           env):
    head = ['name = "grow"', 'scenario = "impulse"', 'methods = ["proposed"]', "seeds = 2",
            'engine = "inprocess"', "[[grid]]", '"plant.z0" = [0.0, 1e-4]']
    path = tmp_path / "grow.toml"
    path.write_text("\n".join(head) + "\n", encoding="utf-8")
    out = tmp_path / "out"
    args = ["sweep", path, "--scheduler", dask_cluster["address"], "--out", out, "--no-figures"]
    first = cosim(args, env, tmp_path)
    assert first.returncode == 0, first.stderr
    assert "4 runs computed" in first.stdout
    path.write_text("\n".join(head + ["[[grid]]", 'plant = ["linear", "nonlinear"]']) + "\n",
                    encoding="utf-8")
    second = cosim(args, env, tmp_path)
    assert second.returncode == 0, second.stderr
    # the cell (z0 = 0, linear) is the stored one; (z0 = 0, nonlinear) is new: 2 seeds
    assert "2 runs computed" in second.stdout and "4 were stored already" in second.stdout
    assert "plant models linear, nonlinear (grid axis)" in second.stdout
    study = load_study(path)
    rows = stored(out / "results.sqlite", "grow")
    assert_same_metrics(rows, one_by_one(study))
    assert {r["params"]["plant"] for r in rows.values()} == {"linear", "nonlinear"}


@pytest.mark.dask
@pytest.mark.xdist_group("dask_cluster")
def test_nonlinear_rows_are_runs_of_the_nonlinear_plant_fmu(dask_cluster, fmus, tmp_path):
    from cosim.studies.sweep import fmu_blobs, run_chunk, run_metrics, run_study
    study = study_from_dict({"name": "physics", "scenario": "impulse", "engine": "fmu",
                             "methods": ["proposed", "conventional"], "seeds": 2,
                             "grid": [{"plant": ["linear", "nonlinear"],
                                       "plant.sensor_noise": [False, True]}]})
    blobs = fmu_blobs({"linear": fmus[PLANT], "nonlinear": fmus[NONLINEAR]}, fmus[CONTROLLER])
    # through Dask: both plant FMUs shipped to 2 workers
    result = run_study(study, tmp_path / "r.sqlite", blobs, scheduler=dask_cluster["address"],
                       progress=False)
    assert (result.total, result.computed, result.failed) == (16, 16, 0)
    rows = {(r["cell"], r["method"], r["seed"]): r for r in result.rows}
    assert_same_metrics(rows, one_by_one(study, fmus))
    nl_guid = FmuBlob.read(fmus[NONLINEAR]).guid
    plant_nl, controller = ExtractedFmu(fmus[NONLINEAR]), ExtractedFmu(fmus[CONTROLLER])
    try:
        for (cell, method, seed), row in rows.items():
            if study.plant_model(cell) != "nonlinear":
                assert row["plant_guid"] == FmuBlob.read(fmus[PLANT]).guid
                continue
            assert (row["params"]["plant"], row["build"], row["plant_guid"]) == \
                ("nonlinear", "python", nl_guid)
            p, c = study.run_parameters(cell, method, seed)
            data = run_cosim(study.case(method).schedule, plant_nl, controller, p, c)
            assert {m: row[m] for m in ("rmse", "convergence_time", "settles", "switches",
                                        "peak", "tail_switches")} == run_metrics(
                data, p["impulse_time"])
            # not the linear plant's run of the same settings
            twin = study.cells.index({**study.cells[cell], "plant": "linear"})
            assert row["rmse"] != rows[(twin, method, seed)]["rmse"]
    finally:
        plant_nl.cleanup()
        controller.cleanup()
    # in process: the nonlinear core, the same runs as the FMUs give
    from dataclasses import replace
    inproc = replace(study, engine="inprocess", build=None)
    ip_rows = {(r["cell"], r["method"], r["seed"]): r for r in run_chunk(plan_runs(inproc))}
    assert_same_metrics(ip_rows, one_by_one(inproc))
    for key, row in ip_rows.items():
        assert row["build"] is None and row["plant_guid"] is None
        assert (row["switches"], row["settles"]) == (rows[key]["switches"], rows[key]["settles"])
        assert row["rmse"] == pytest.approx(rows[key]["rmse"], rel=1e-9)


@pytest.mark.dask
@pytest.mark.xdist_group("dask_cluster")
def test_cli_plant_replaces_the_study_plant(dask_cluster, fmus, tmp_path, env):
    path = study_file(tmp_path, "onnl", {"plant.L": [0.02]}, seeds=2, methods=["proposed"],
                      scenario="impulse")
    out = tmp_path / "out"
    proc = cosim(["sweep", path, "--plant", "nonlinear", "--scheduler", dask_cluster["address"],
                  "--plant-fmu",
                  fmus[NONLINEAR], "--controller-fmu", fmus[CONTROLLER], "--out", out,
                  "--no-figures"],
                 env, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "python FMUs; nonlinear plant" in proc.stdout and "2 runs computed" in proc.stdout
    study = load_study(path).with_plant("nonlinear")
    rows = stored(out / "results.sqlite", "onnl")
    assert_same_metrics(rows, one_by_one(study, fmus))
    with ResultsStore(out / "results.sqlite") as store:
        definition, provenance = store.study_record("onnl")
    assert definition["plant"] == "nonlinear"
    assert provenance["fmus"]["plants"]["nonlinear"]["guid"] == FmuBlob.read(fmus[NONLINEAR]).guid
    # the linear plant's FMU cannot stand for the nonlinear plant
    bad = cosim(["sweep", path, "--plant", "nonlinear", "--plant-fmu", fmus[PLANT],
                 "--controller-fmu", fmus[CONTROLLER], "--out", tmp_path / "bad"],
                env, tmp_path)
    assert bad.returncode == 1
    assert_one_line_error(bad, "is the linear plant", "not the nonlinear one")


@pytest.mark.parametrize("grid, args, status, words", [
    ({"plant": ["linear", "nonlinear"]}, ["--plant", "nonlinear"], 2,
     ["--plant nonlinear", "plant axis", "drop --plant"]),
    ({"plant": ["linear", "nonlinear"]}, ["--plant-fmu", "x.fmu"], 2,
     ["--plant-fmu x.fmu", "plant axis", "drop --plant-fmu"]),
    ({"plant.b_u": [2.0e9]}, ["--plant", "nonlinear"], 2,
     ["--plant nonlinear: grid: plant.b_u = 2000000000.0", "the nonlinear plant has no b_u"]),
    ({"plant.L": [0.02]}, ["--plant", "nonlinear", "--plant-fmu", "missing.fmu"], 1,
     ["no plant FMU at missing.fmu"]),
])
def test_cli_plant_conflicts_are_one_line(grid, args, status, words, tmp_path, capsys):
    path = study_file(tmp_path, "conflict", grid, seeds=2)
    out = tmp_path / "out"
    assert main(["sweep", str(path), *args, "--out", str(out)]) == status
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cosim: "), err
    for word in words:
        assert word in lines[0], lines[0]
    assert not out.exists()


def test_short_form_checks_its_parameters_against_the_plant_given():
    # plant.tau_v is a parameter of the nonlinear plant only: fine with --plant nonlinear.
    from cosim.cli import _parser, _sweep_study
    argv = ["sweep", "--scenario", "impulse", "--param", "plant.tau_v=0,0.002", "--seeds", "2"]
    study = _sweep_study(_parser().parse_args(argv + ["--plant", "nonlinear"]))
    assert study.plant == "nonlinear" and [c["plant.tau_v"] for c in study.cells] == [0.0, 0.002]
    assert study.run_parameters(0, "proposed", 1)[0]["tau_v"] == 0.0
    with pytest.raises(StudyError, match="the linear plant has no tau_v"):
        _sweep_study(_parser().parse_args(argv))


def test_a_native_study_runs_every_plant_model_from_the_native_build():
    from argparse import Namespace

    from cosim.cli import _sweep_fmus
    study = study_from_dict({"name": "mixed", "scenario": "impulse", "methods": ["proposed"],
                             "build": "native",
                             "grid": [{"plant": ["linear", "nonlinear"]}]})
    args = Namespace(plant_fmu=None, controller_fmu=None)
    plants, controller = _sweep_fmus(study, args)
    assert plants == {"linear": build_folder("native") / f"{PLANT}.fmu",
                      "nonlinear": build_folder("native") / f"{NONLINEAR}.fmu"}
    assert controller == build_folder("native") / f"{CONTROLLER}.fmu"
