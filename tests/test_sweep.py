"""``cosim sweep`` on real Dask clusters: the same metrics as runs made one by one, FMUs
shipped to workers in another directory, resume, a killed worker, Ctrl-C, bad input.

Every sweep runs the real command in a subprocess (``.venv/bin/cosim``), on the FMUs
built for the test session; the cluster is the command's own LocalCluster of 2
workers, or a ``dask scheduler`` with 2 ``dask worker`` processes started here in
another directory.
"""

import json
import os
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from cosim.cli import main
from cosim.fmi import ExtractedFmu
from cosim.inprocess import run_inprocess
from cosim.master import run_cosim
from cosim.metrics import convergence_time
from cosim.study import load_study
from cosim.study_store import ResultsStore
from cosim.sweep import FmuBlob, plan_runs

BIN = Path(sys.executable).parent
PLANT, CONTROLLER = "PneumaticIsolationTable", "MultirateMPCController"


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

    The metrics straight from the samples: RMSE of z over 2-4 s, convergence
    time after the impulse (None: never settles), valve switchings of the held
    command, largest |z|.
    """
    if fmus is not None:
        plant, controller = ExtractedFmu(fmus[PLANT]), ExtractedFmu(fmus[CONTROLLER])
    out = {}
    try:
        for cell in range(len(study.cells)):
            for method in study.methods:
                for seed in study.seeds:
                    p, c = study.run_parameters(cell, method, seed)
                    schedule = study.case(method).schedule
                    data = (run_cosim(schedule, plant, controller, p, c) if fmus is not None
                            else run_inprocess(schedule, p, c))
                    t, z, u = data["time"], data["z"], data["u"]
                    window = (t >= 2.0 - 1e-9) & (t <= 4.0 + 1e-9)
                    settle = convergence_time(t, z, p.get("impulse_time", 1.0))
                    out[(cell, method, seed)] = {
                        "rmse": float(np.sqrt(np.mean(z[window] ** 2))),
                        "convergence_time": None if np.isnan(settle) else settle,
                        "settles": not np.isnan(settle),
                        "switches": int(np.count_nonzero(np.diff(u[:-1]))),
                        "peak": float(np.max(np.abs(z)))}
    finally:
        if fmus is not None:
            plant.cleanup()
            controller.cleanup()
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

def test_local_cluster_gives_the_runs_made_one_by_one(fmus, tmp_path, env):
    path = study_file(tmp_path, "small", {"controller.dV_threshold": [-1e6, 0.0]}, seeds=3)
    out = tmp_path / "out"
    proc = cosim(["sweep", path, "--workers", "2", "--plant-fmu", fmus[PLANT],
                  "--controller-fmu", fmus[CONTROLLER], "--out", out], env, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "12 runs computed" in proc.stdout and "0 failed" in proc.stdout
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


def test_resume_computes_only_the_missing_runs(tmp_path, env):
    path = study_file(tmp_path, "resume", {"plant.z0": [0.0, 1e-4]}, seeds=4,
                      engine="inprocess")
    out = tmp_path / "out"
    args = ["sweep", path, "--workers", "2", "--out", out]
    first = cosim(args, env, tmp_path)
    assert first.returncode == 0, first.stderr
    assert "16 runs computed" in first.stdout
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
    assert_same_metrics(stored(db, "resume"), one_by_one(load_study(path)))


def test_ctrl_c_keeps_every_finished_run_and_a_rerun_completes(tmp_path, env):
    path = study_file(tmp_path, "interrupt", {"plant.z0": [0.0, 1e-4, 2e-4, -1e-4]},
                      seeds=20, engine="inprocess")
    out = tmp_path / "out"
    db = out / "results.sqlite"
    args = ["sweep", path, "--workers", "2", "--chunk", "2", "--out", out]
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
    assert 4 <= kept < 160
    with ResultsStore(db) as store:
        assert store.integrity() == "ok"
        rows = store.rows("interrupt")
    assert len(rows) == kept and all(r["status"] == "ok" and r["rmse"] > 0 for r in rows)
    rerun = cosim(args, env, tmp_path)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{160 - kept} runs computed" in rerun.stdout
    assert count(db) == 160


# -- a cluster started by hand, in another directory -------------------------------------------

def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """``dask scheduler`` and 2 ``dask worker`` processes, started in their own folder."""
    home = tmp_path_factory.mktemp("cluster_home")
    (home / "tmp").mkdir()
    env = {**os.environ, "TMPDIR": str(home / "tmp")}
    address = f"tcp://127.0.0.1:{_free_port()}"
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1",
                               "--port", address.rsplit(":", 1)[1], "--no-dashboard"],
                              cwd=home, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        from distributed import Client
        client = Client(address, timeout=60)
        for _ in range(2):
            procs.append(subprocess.Popen(
                [str(BIN / "dask"), "worker", address, "--nthreads", "1", "--no-dashboard"],
                cwd=home, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        client.wait_for_workers(2, timeout=120)
        client.close()
        yield {"address": address, "home": home, "workers": procs[1:]}
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()


def test_workers_in_another_directory_get_the_fmus_shipped(cluster, fmus, tmp_path, env):
    client_home = tmp_path / "client"
    client_home.mkdir()
    for name in (PLANT, CONTROLLER):        # relative paths: they mean nothing to the workers
        shutil.copy(fmus[name], client_home / f"{name}.fmu")
    path = study_file(client_home, "remote", {"plant.b_u": [2.2e9, 3.2e9]}, seeds=2)
    proc = cosim(["sweep", path.name, "--scheduler", cluster["address"], "--plant-fmu",
                  f"{PLANT}.fmu", "--controller-fmu", f"{CONTROLLER}.fmu", "--out", "res"],
                 env, client_home)
    assert proc.returncode == 0, proc.stderr
    rows = stored(client_home / "res" / "results.sqlite", "remote")
    assert_same_metrics(rows, one_by_one(load_study(path), fmus))
    workers = {r["worker"] for r in rows.values()}
    assert workers and all(w.startswith("tcp://127.0.0.1:") for w in workers)
    # each worker extracted the FMUs into its own temp folder, not the client's
    for name in (PLANT, CONTROLLER):
        assert list((cluster["home"] / "tmp").glob(f"{name}_*/modelDescription.xml"))
        assert not list(Path(env["TMPDIR"]).glob(f"{name}_*"))


def test_a_run_the_fmu_refuses_is_recorded_as_failed_and_the_sweep_goes_on(cluster, fmus,
                                                                            tmp_path, env):
    path = study_file(tmp_path, "refused", {"controller.step4_range": [1, 3]}, seeds=2,
                      methods=["proposed"])
    out = tmp_path / "out"
    proc = cosim(["sweep", path, "--scheduler", cluster["address"], "--plant-fmu",
                  fmus[PLANT], "--controller-fmu", fmus[CONTROLLER], "--out", out],
                 env, tmp_path)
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
                                                "switches", "peak"))


def test_a_killed_worker_is_retried_and_every_run_is_stored_once(cluster, tmp_path, env):
    path = study_file(tmp_path, "killed", {"plant.z0": [0.0, 1e-4, 2e-4, -1e-4]},
                      seeds=20, engine="inprocess")
    out = tmp_path / "out"
    db = out / "results.sqlite"
    proc = subprocess.Popen([str(BIN / "cosim"), "sweep", str(path), "--scheduler",
                             cluster["address"], "--chunk", "5", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, cwd=tmp_path)
    deadline = time.monotonic() + 120
    while count(db) < 10 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    # the worker process itself (the child of the `dask worker` nanny), mid-chunk
    victim = psutil.Process(cluster["workers"][0].pid).children(recursive=True)[0]
    at_kill = count(db)
    victim.send_signal(signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert at_kill < 160
    study = load_study(path)
    with sqlite3.connect(db) as c:
        ids = [r[0] for r in c.execute("SELECT run_id FROM runs")]
    assert len(ids) == len(set(ids)) == 160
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


def test_a_bad_study_file_is_one_line_naming_the_file(tmp_path, env):
    path = study_file(tmp_path, "bad", {"plant.L": []}, seeds=2)
    proc = cosim(["sweep", path, "--out", tmp_path / "out"], env, tmp_path)
    assert proc.returncode == 2
    assert_one_line_error(proc, "bad.toml", "plant.L", "empty")
    assert not (tmp_path / "out").exists()


def test_an_unreachable_scheduler_fails_in_one_line_within_seconds(tmp_path, env):
    address = f"tcp://127.0.0.1:{_free_port()}"
    start = time.monotonic()
    proc = cosim(["sweep", "--scenario", "experiment", "--param", "plant.L=0.02",
                  "--engine", "inprocess", "--scheduler", address, "--out", tmp_path / "out"],
                 env, tmp_path, timeout=60)
    elapsed = time.monotonic() - start
    assert proc.returncode == 1
    assert_one_line_error(proc, "cannot reach the Dask scheduler", address)
    assert elapsed < 20, elapsed          # a short connect timeout, not a hang
    assert not (tmp_path / "out").exists()
