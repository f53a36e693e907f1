"""The store keeps the first row of a run; a rerun of a study computes only what it lacks.

No Dask cluster here: ``connect`` and ``distributed.as_completed`` are replaced by
a client that runs each submitted task at once and records it, and the runs'
engine by one that returns a synthetic trajectory and counts its runs. So the
tests see exactly which runs a sweep submits and computes, which the store
alone cannot show (``INSERT OR IGNORE`` hides a recomputed run).
"""

import numpy as np
import pytest

from cosim.studies import sweep
from cosim.studies.study_file import study_from_dict
from cosim.studies.store import COLUMNS, ResultsStore


def row(run_id, **changes):
    base = {"run_id": run_id, "study": "s", "cell": 0, "params": {"plant.z0": 0.0},
            "method": "proposed", "seed": 1, "engine": "inprocess", "build": None,
            "plant_guid": None, "controller_guid": None, "status": "ok", "message": "",
            "rmse": 1e-6, "convergence_time": 0.25, "settles": True, "switches": 12,
            "tail_switches": 1,
            "peak": 3e-5, "wall_s": 0.5, "worker": "w1"}
    base.update(changes)
    assert set(base) == set(COLUMNS)
    return base


def test_a_second_insert_of_a_run_leaves_the_stored_row_unchanged(tmp_path):
    path = tmp_path / "r.sqlite"
    with ResultsStore(path) as store:
        first = row("a")
        assert store.insert([first]) == 1
        other = row("a", rmse=9e-3, convergence_time=None, settles=False, switches=99,
                    peak=1.0, status="failed", message="recomputed", worker="w2")
        assert store.insert([other]) == 0
        assert store.insert([other, row("b", seed=2)]) == 1          # only the new one
        assert store.rows("s") == [first, row("b", seed=2)]
        assert store.count("s") == 2
    with ResultsStore(path) as store:                                 # and on disk
        assert store.rows("s", {"a"}) == [first]


# -- a sweep's resume ----------------------------------------------------------------------------
class Done:
    """A finished task, as far as run_study looks at it."""

    def __init__(self, result):
        self.result = result

    def done(self):
        return True

    def cancel(self):
        raise AssertionError("a finished task is not cancelled")


class RecordingClient:
    """Runs each submitted task at once; records the runs of every submission."""

    def __init__(self):
        self.submitted, self.closed = [], False

    def scheduler_info(self, n_workers=-1):
        return {"workers": {"tcp://fake:1": {}}}

    def scatter(self, data, broadcast=False, hash=True):
        return data

    def submit(self, fn, *args, key=None, retries=None, pure=None):
        assert fn is sweep.run_chunk
        self.submitted.append([spec.run_id for spec in args[0]])
        return Done(fn(*args))

    def close(self, timeout=None):
        self.closed = True


class CountingEngine:
    """An engine whose runs are counted; z decays from a value set by the run's parameters."""

    runs = []

    def __init__(self, name, plant, controller, plant_model):
        self.name = name

    def run(self, schedule, plant_params, controller_params=None, open_loop_u=None):
        CountingEngine.runs.append((plant_params["seed"], plant_params.get("z0", 0.0)))
        t = schedule.start_time + schedule.T_plant * np.arange(schedule.n_ticks + 1)
        z = (plant_params.get("z0", 0.0) + 1e-5 * plant_params["seed"]) * np.exp(-t)
        u = np.where(np.arange(t.size) % 7 == 0, 2.7e-4, 0.0)
        return {"time": t, "z": z, "u": u}


@pytest.fixture
def fake_dask(monkeypatch):
    """``connect`` gives a recording client (each call counted); the engine counts runs."""
    clients = []

    def connect(scheduler=None, workers=None, timeout=None, security=None):
        clients.append(RecordingClient())
        return clients[-1], None

    def as_completed(futures, with_results=False, raise_errors=True):
        for f in list(futures):
            yield f, f.result

    monkeypatch.setattr(sweep, "connect", connect)
    monkeypatch.setattr("distributed.as_completed", as_completed)
    monkeypatch.setattr(sweep, "make_engine", CountingEngine)
    CountingEngine.runs = []
    return clients


def small_study():
    return study_from_dict({"name": "resume", "scenario": "experiment",
                            "methods": ["proposed", "conventional"], "seeds": 2,
                            "engine": "inprocess", "grid": [{"plant.z0": [0.0, 1e-4]}]})


def test_a_rerun_of_a_complete_study_submits_nothing_and_starts_no_cluster(tmp_path, fake_dask):
    study, db = small_study(), tmp_path / "results.sqlite"
    all_ids = [s.run_id for s in sweep.plan_runs(study)]
    assert len(all_ids) == 8
    first = sweep.run_study(study, db, progress=False)
    assert len(fake_dask) == 1 and fake_dask[0].closed
    assert sorted(i for part in fake_dask[0].submitted for i in part) == sorted(all_ids)
    assert len(CountingEngine.runs) == 8
    assert (first.total, first.stored_before, first.computed) == (8, 0, 8)

    CountingEngine.runs.clear()
    again = sweep.run_study(study, db, progress=False)
    assert len(fake_dask) == 1                      # no second client: no cluster started
    assert CountingEngine.runs == []                # nothing computed
    assert (again.total, again.stored_before, again.computed, again.workers) == (8, 8, 0, 0)
    assert again.rows == first.rows


def test_a_rerun_submits_exactly_the_runs_the_store_lacks(tmp_path, fake_dask):
    study, db = small_study(), tmp_path / "results.sqlite"
    first = sweep.run_study(study, db, progress=False)
    removed = sorted(r["run_id"] for r in first.rows)[2:5]
    with ResultsStore(db) as store:
        assert store.delete(removed) == 3
    CountingEngine.runs.clear()
    again = sweep.run_study(study, db, progress=False)
    assert len(fake_dask) == 2
    assert sorted(i for part in fake_dask[1].submitted for i in part) == removed
    assert len(CountingEngine.runs) == 3
    assert (again.stored_before, again.computed) == (5, 3)
    strip = lambda rows: [{k: v for k, v in r.items() if k not in ("wall_s",)}  # noqa: E731
                          for r in rows]
    assert strip(again.rows) == strip(first.rows)   # the same metrics, recomputed


def test_a_store_of_the_older_schema_gets_the_new_metric_column_and_names_its_runs(tmp_path):
    import sqlite3
    path = tmp_path / "old.sqlite"
    old = [c for c in COLUMNS if c != "tail_switches"]
    db = sqlite3.connect(path)
    db.execute(f"CREATE TABLE runs ({', '.join(old)}, stored_at REAL NOT NULL)")
    values = {**row("old"), "params": "{}", "settles": 1}
    db.execute(f"INSERT INTO runs VALUES ({', '.join('?' * (len(old) + 1))})",
               [values[c] for c in old] + [0.0])
    failed = {**values, "run_id": "failed", "seed": 2, "status": "failed", "rmse": None,
              "settles": None, "switches": None, "peak": None, "convergence_time": None}
    db.execute(f"INSERT INTO runs VALUES ({', '.join('?' * (len(old) + 1))})",
               [failed[c] for c in old] + [0.0])
    db.commit()
    db.close()
    with ResultsStore(path) as store:
        (stored, stored_failed) = store.rows("s")
        assert stored["tail_switches"] is None and stored["rmse"] == 1e-6
        # the ok run lacks the metric: named to be computed again; the failed run has none
        assert store.incomplete("s") == {"old"}
        store.insert([row("new", seed=3)])
        assert store.incomplete("s") == {"old"}
        assert store.rows("s", {"new"})[0]["tail_switches"] == 1
    with ResultsStore(path) as store:                     # opened again: nothing to add
        assert store.count("s") == 3
