"""The engine c (the master's loop in C over the native FMUs) against the two-FMU native route.

- Bit for bit: a sample of runs of every shipped study (studies/*.toml: both plants,
  every method, settling on and off, the fixed and the drawn impulse, sensor noise on
  and off, the Kalman filter on and off), and runs with the controller's extra_delay
  and the master's delay: every sample of every signal identical, NaN where NaN.
- The store: a study planned for the engine c has the run ids of the engine fmu with
  the same FMUs, so a study stored by one is found again by the other; the sweep's
  summary.json is the same for a small study run by both (through Dask).
- Bad input: a parameter the FMU refuses, at set time, at initialization and in the
  loop: the same FmuCallError text as the two-FMU route; a buffer too small and a run
  too long: LoopInputError naming it; a study with such runs records them as failed
  and finishes the rest.
- The C loop under AddressSanitizer + UBSan and valgrind (tests/c_host/loop_host.c:
  good runs, every bad input, refusals, no leak).
"""

import json
import os
import shutil
import subprocess
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cosim.host.engines import FmuEngine
from cosim.host.fmi import ExtractedFmu, FmuCallError
from cosim.host.native_loop import CEngine, LoopInputError, LoopLibrary
from cosim.host.schedule import Schedule
from cosim.paper.scenarios import SCENARIOS
from cosim.studies.study_file import load_study, study_from_dict
from cosim.studies.sweep import (FmuBlob, LibraryBlob, plan_runs, run_chunk,
                                 run_study)
from cosim.studies.summary import write_summary
from fmu_build.native_build import NATIVE_DIR, build_loop_library
from helpers import CONTROLLER, NONLINEAR, PLANT

REPO = Path(__file__).resolve().parents[1]
STUDIES = sorted((REPO / "studies").glob("*.toml"))
LOOP_DIR = REPO / "cosim" / "host" / "native"


@pytest.fixture(scope="module")
def loop_library(tmp_path_factory):
    return build_loop_library(tmp_path_factory.mktemp("loop"))


@pytest.fixture(scope="module")
def fmus(native_fmus, loop_library):
    """The native FMUs extracted once, the library loaded, both engines per plant model."""
    plants = {"linear": ExtractedFmu(native_fmus[PLANT]),
              "nonlinear": ExtractedFmu(native_fmus[NONLINEAR])}
    controller = ExtractedFmu(native_fmus[CONTROLLER])
    library = LoopLibrary(loop_library)
    try:
        yield {"c": {m: CEngine(p, controller, library) for m, p in plants.items()},
               "fmu": {m: FmuEngine(p, controller) for m, p in plants.items()},
               "library": library}
    finally:
        for fmu in (*plants.values(), controller):
            fmu.cleanup()


def blobs_of(native_fmus, loop_library):
    plants = {"linear": FmuBlob.read(native_fmus[PLANT]),
              "nonlinear": FmuBlob.read(native_fmus[NONLINEAR])}
    return plants, FmuBlob.read(native_fmus[CONTROLLER]), LibraryBlob.read(loop_library)


def assert_same_bits(a, b):
    assert list(a) == list(b)
    for name in a:
        assert a[name].dtype == b[name].dtype == np.float64, name
        assert np.array_equal(a[name], b[name], equal_nan=True), name


def both(fmus, model, schedule, plant, controller):
    """The run through the engine fmu and through the engine c."""
    return (fmus["fmu"][model].run(schedule, plant, controller),
            fmus["c"][model].run(schedule, plant, controller))


# -- bit for bit ---------------------------------------------------------------------------

def sample(study):
    """One run per cell and method of ``study``, its seed rotating over the study's."""
    n = len(study.seeds)
    out = []
    for cell in range(len(study.cells)):
        for m, method in enumerate(study.methods):
            seed = study.seeds[(7 * cell + 3 * m) % n]
            plant, controller = study.run_parameters(cell, method, seed)
            out.append((study.plant_model(cell), method, study.case(method).schedule, plant,
                        controller, study.disturbance_of(cell).random))
    return out


def test_the_sample_covers_every_kind_of_run():
    seen = set()
    for path in STUDIES:
        for model, method, _, plant, controller, drawn in sample(load_study(path)):
            noise = bool(plant.get("sensor_noise")) and plant.get("sigma_z", 1.0) != 0.0
            seen |= {("plant", model), ("method", method), ("drawn", drawn),
                     ("settle", bool(controller.get("settle"))), ("noise", noise),
                     ("kalman", bool(controller.get("kalman")))}
    want = {("plant", "linear"), ("plant", "nonlinear"), ("method", "proposed"),
            ("method", "conventional"), ("method", "exact")}
    want |= {(k, v) for k in ("drawn", "settle", "noise", "kalman") for v in (True, False)}
    assert want <= seen, want - seen


@pytest.mark.parametrize("path", STUDIES, ids=[p.stem for p in STUDIES])
def test_every_shipped_study_runs_the_same_bits_through_both_engines(path, fmus):
    runs = sample(load_study(path))
    assert runs
    for model, method, schedule, plant, controller, _ in runs:
        a, b = both(fmus, model, schedule, plant, controller)
        assert_same_bits(a, b)
        assert a["time"].shape == (schedule.n_ticks + 1,)


@pytest.mark.parametrize("model", ["linear", "nonlinear"])
@pytest.mark.parametrize("method", ["proposed", "conventional"])
def test_extra_delay_and_the_masters_delay_run_the_same_bits(fmus, model, method):
    case = {c.key: c for c in SCENARIOS["impulse"].cases}[method]
    plant = {**case.plant, "sensor_noise": True, "seed": 5}
    runs = []
    # the delay a law can fold in: a multiple of its T_u
    delays = (0.0, 0.005, 0.02) if method == "proposed" else (0.0, 0.02, 0.04)
    for delay in delays:
        schedule = replace(case.schedule, master_delay=delay)
        controller = {**case.controller, "extra_delay": delay}
        a, b = both(fmus, model, schedule, plant, controller)
        assert_same_bits(a, b)
        runs.append(b)
    # the delays did something: the plant's input is held back by them, the runs differ
    for delay, run in zip(delays, runs):
        assert not run["u"][:round(delay / 0.005)].any()
    assert not np.array_equal(runs[0]["z"], runs[1]["z"])
    assert not np.array_equal(runs[1]["z"], runs[2]["z"])


def test_a_controller_built_for_T_u_20_ms_and_a_plant_at_other_settings(fmus):
    # the single-rate law at 20 ms (d = 1), the exact MPC, another impulse time off the grid
    for case in SCENARIOS["single-rate"].cases + SCENARIOS["impulse"].cases:
        if case.controller is None:
            continue
        plant = {**case.plant, "impulse_time": 1.0123, "seed": 2}
        a, b = both(fmus, "linear", case.schedule, plant, case.controller)
        assert_same_bits(a, b)


def test_the_lottery_is_the_same_through_both_engines(fmus):
    from cosim.studies.lottery import run_lottery
    rows = [run_lottery(fmus[e]["linear"], "experiment", impulses=(0.5, 0.757),
                        delays=(0.015, 0.025)) for e in ("fmu", "c")]
    assert len(rows[0]) == 8 and rows[0] == rows[1]


def test_an_engine_of_cleaned_up_fmus_refuses_to_run(native_fmus, loop_library):
    plant, controller = ExtractedFmu(native_fmus[PLANT]), ExtractedFmu(native_fmus[CONTROLLER])
    engine = CEngine(plant, controller, LoopLibrary(loop_library))
    engine.run(Schedule(stop_time=0.1), {}, {})
    controller.cleanup()
    with pytest.raises(ValueError, match="MultirateMPCController.fmu was cleaned up"):
        engine.run(Schedule(stop_time=0.1), {}, {})
    plant.cleanup()


def test_the_engine_c_takes_closed_loops_only(fmus):
    case = SCENARIOS["pulse"].cases[0]
    with pytest.raises(ValueError, match="closed loops"):
        fmus["c"]["linear"].run(case.schedule, case.plant, None, open_loop_u=case.open_loop)


# -- the store: ids and statistics ------------------------------------------------------

def test_a_study_for_the_engine_c_has_the_run_ids_of_the_engine_fmu(native_fmus, loop_library):
    blobs = blobs_of(native_fmus, loop_library)
    for path in STUDIES:
        study = load_study(path)
        assert study.engine == "c" and study.build == "native", path.name
        c = plan_runs(study, blobs)
        fmu = plan_runs(replace(study, engine="fmu"), blobs[:2])
        assert [s.run_id for s in c] == [s.run_id for s in fmu], path.name
        assert {s.engine for s in c} == {"c"}


@pytest.mark.dask
@pytest.mark.xdist_group("dask_cluster")
def test_the_summary_and_the_store_are_the_same_through_both_engines(native_fmus, loop_library,
                                                                     dask_cluster, tmp_path):
    blobs = blobs_of(native_fmus, loop_library)
    study = study_from_dict({"name": "both", "scenario": "experiment",
                             "methods": ["proposed", "conventional"], "seeds": 3,
                             "grid": [{"plant": ["linear", "nonlinear"]},
                                      {"plant.L": [-0.01]}]})
    address = dask_cluster["address"]
    by = {}
    for engine in ("fmu", "c"):
        s = replace(study, engine=engine)
        result = run_study(s, tmp_path / engine / "results.sqlite",
                           blobs if engine == "c" else blobs[:2], scheduler=address,
                           progress=False)
        # 3 cells x 2 methods x 3 seeds; the cell plant.L = -0.01: every run refused,
        # the others finished
        assert (result.total, result.computed, result.failed) == (18, 18, 6)
        write_summary(s, result.rows, tmp_path / engine)
        by[engine] = result
    # the same rows (but the engine, the worker and the time)
    rows = {e: {r["run_id"]: r for r in by[e].rows} for e in by}
    assert set(rows["c"]) == set(rows["fmu"])
    for run_id, row in rows["c"].items():
        other = rows["fmu"][run_id]
        assert row["engine"] == "c" and other["engine"] == "fmu"
        same = {k: v for k, v in row.items() if k not in ("engine", "wall_s", "worker")}
        assert same == {k: other[k] for k in same}
        if row["status"] == "failed":
            assert "fmi2SetReal" in row["message"] and "L = -0.01 s" in row["message"]
    # the same summary.json, but the study's engine
    texts = {}
    for engine in by:
        data = json.loads((tmp_path / engine / "summary.json").read_text())
        assert data["study"]["engine"] == engine
        data["study"].pop("engine")
        texts[engine] = json.dumps(data, sort_keys=True)
    assert texts["c"] == texts["fmu"]
    assert ((tmp_path / "c" / "runs.csv").read_text()
            == (tmp_path / "fmu" / "runs.csv").read_text())
    # a study stored by the engine fmu is found again by the engine c: nothing to compute
    again = run_study(replace(study, engine="c"), tmp_path / "fmu" / "results.sqlite",
                      blobs, scheduler=address, progress=False)
    assert (again.stored_before, again.computed) == (18, 0)


# -- bad input -------------------------------------------------------------------------

REFUSED = [
    ({"L": -0.01}, {}, "fmi2SetReal", "L = -0.01 s"),
    ({"seed": -3}, {}, "fmi2SetInteger", "seed = -3"),
    ({}, {"method": 7}, "fmi2SetInteger", "method = 7"),
    ({}, {"T_u": 0.007}, "fmi2ExitInitializationMode", "T_u"),
    ({}, {"R": float("nan")}, "fmi2SetReal", "R = nan"),
]


@pytest.mark.parametrize("model", ["linear", "nonlinear"])
@pytest.mark.parametrize("plant, controller, call, words", REFUSED,
                         ids=[w for *_, w in REFUSED])
def test_a_refused_parameter_is_the_fmu_routes_error_word_for_word(fmus, model, plant,
                                                                   controller, call, words):
    schedule = Schedule()
    errors = []
    for engine in ("fmu", "c"):
        with pytest.raises(FmuCallError) as info:
            fmus[engine][model].run(schedule, plant, controller)
        errors.append(info.value)
    a, b = errors
    assert str(a) == str(b) and (a.instance, a.call, a.time, a.status) == (
        b.instance, b.call, b.time, b.status)
    assert b.call == call and words in str(b), str(b)


class Longer(Schedule):
    """A schedule whose loop runs past its stop time: the FMUs refuse the step there."""

    @property
    def n_ticks(self):
        return super().n_ticks + 8


def test_a_step_refused_in_the_loop_is_the_fmu_routes_error_word_for_word(fmus):
    errors = []
    for engine in ("fmu", "c"):
        with pytest.raises(FmuCallError) as info:
            fmus[engine]["linear"].run(Longer(stop_time=1.0), {}, {})
        errors.append(str(info.value))
    assert errors[0] == errors[1]
    assert errors[1].startswith("controller: fmi2DoStep at t = 1 s failed (Error)")
    assert "goes past stopTime = 1" in errors[1]
    # and the engine goes on: the FMUs were freed, the next run is a run
    a, b = both(fmus, "linear", Schedule(stop_time=1.0), {}, {})
    assert_same_bits(a, b)


def test_a_buffer_too_small_and_a_run_too_long_are_refused_naming_them(fmus):
    engine = fmus["c"]["linear"]
    schedule = Schedule(stop_time=1.0)          # 200 plant steps, 201 rows
    cols = len(engine.columns)
    with pytest.raises(LoopInputError, match=rf"holds {201 * cols - 1} values; the run needs "
                                             rf"{201 * cols}"):
        engine.run(schedule, {}, {}, out=np.empty(201 * cols - 1))
    with pytest.raises(LoopInputError, match="C-contiguous float64"):
        engine.run(schedule, {}, {}, out=np.empty(201 * cols, dtype=np.float32))
    longest = fmus["library"].max_ticks
    assert longest == 10 ** 6
    too_long = Schedule(stop_time=(longest + 4) * 0.005)
    with pytest.raises(LoopInputError, match=rf"the run has {longest + 4} plant steps; this "
                                             rf"engine takes 1 to {longest}"):
        engine.run(too_long, {}, {})
    # a buffer of exactly the run's size is written in place and the arrays are its columns
    out = np.full(201 * cols, np.nan)
    data = engine.run(schedule, {}, {}, out=out)
    assert np.shares_memory(data["z"], out) and not np.isnan(out[:-cols]).any()
    assert_same_bits(data, fmus["fmu"]["linear"].run(schedule, {}, {}))


def test_a_chunk_with_refused_runs_records_them_failed_and_runs_the_rest(native_fmus,
                                                                        loop_library):
    blobs = blobs_of(native_fmus, loop_library)
    study = study_from_dict({"name": "bad", "scenario": "impulse", "methods": ["proposed"],
                             "seeds": 2, "disturbance": "fixed",
                             "grid": [{"plant.L": [0.02, -0.01]}]})
    specs = plan_runs(study, blobs)
    # one more run: a schedule longer than the loop takes
    long_run = replace(specs[0], run_id="long", schedule=Schedule(stop_time=5000.02))
    rows = {r["run_id"]: r for r in run_chunk([*specs, long_run], blobs[0], *blobs[1:])}
    ok = [r for r in rows.values() if r["status"] == "ok"]
    failed = {r["run_id"]: r for r in rows.values() if r["status"] == "failed"}
    assert len(ok) == 2 and len(failed) == 3
    assert all(r["rmse"] is None and r["settles"] is None for r in failed.values())
    assert failed["long"]["message"].startswith("engine c: the run has 1000004 plant steps")
    # the refusal is the FMU's, as the engine fmu records it
    fmu_rows = {r["run_id"]: r for r in run_chunk(plan_runs(replace(study, engine="fmu"),
                                                             blobs[:2]), blobs[0], blobs[1])}
    for run_id, row in rows.items():
        if run_id != "long":
            assert row["message"] == fmu_rows[run_id]["message"]
            assert row["rmse"] == fmu_rows[run_id]["rmse"]


def test_the_cli_refuses_the_pythonfmu_build_for_the_engine_c(capsys, tmp_path):
    from cosim.cli import main
    for argv in (["sweep", "--scenario", "experiment", "--param", "plant.L=0.02", "--fmus",
                  "python", "--out", str(tmp_path / "x")],
                 ["lottery", "--fmus", "python", "--out", str(tmp_path / "x")]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--engine fmu --fmus python" in err[0], err
    assert not (tmp_path / "x").exists()


# -- the C loop under sanitizers and valgrind --------------------------------------------

def _unzip(path, folder):
    folder.mkdir()
    with zipfile.ZipFile(path) as z:
        z.extractall(folder)
    return folder


def _loop_host(exe, flags):
    cmd = ["cc", "-std=c99", "-g", "-Wall", "-Wextra", "-Werror", *flags,
           "-D_POSIX_C_SOURCE=200809L", "-I", str(NATIVE_DIR), "-I", str(LOOP_DIR), "-o",
           str(exe), str(REPO / "tests" / "c_host" / "loop_host.c"),
           str(LOOP_DIR / "cosim_loop.c"), "-ldl", "-lm"]
    subprocess.run(cmd, check=True)
    return exe


@pytest.fixture(scope="module")
def fmu_dirs(native_fmus, tmp_path_factory):
    folder = tmp_path_factory.mktemp("loop_host")
    return {m: _unzip(native_fmus[m], folder / m) for m in (PLANT, NONLINEAR, CONTROLLER)}


@pytest.mark.parametrize("model", [PLANT, NONLINEAR])
def test_the_c_loop_under_asan_and_ubsan_takes_every_input_without_a_fault(fmu_dirs, tmp_path,
                                                                          model):
    exe = _loop_host(tmp_path / "loop_host", ["-O1", "-fsanitize=address,undefined",
                                              "-fno-sanitize-recover=all"])
    env = {"PATH": os.environ.get("PATH", ""), "ASAN_OPTIONS": "detect_leaks=1"}
    proc = subprocess.run([str(exe), str(fmu_dirs[model]), str(fmu_dirs[CONTROLLER])],
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert proc.stdout.strip().endswith("OK")
    # the refusals carry the FMUs' own words
    assert "fmi2SetReal: L = -0.01 s must be finite and >= 0" in proc.stdout
    assert "goes past stopTime = 2.5 s" in proc.stdout


@pytest.mark.valgrind
def test_the_c_loop_under_valgrind_no_invalid_access_no_leak(fmu_dirs, tmp_path):
    if shutil.which("valgrind") is None:
        pytest.fail("valgrind is needed (apt-get install -y valgrind)")
    exe = _loop_host(tmp_path / "loop_host", ["-O2"])
    proc = subprocess.run(["valgrind", "-q", "--error-exitcode=9", "--leak-check=full",
                           "--errors-for-leak-kinds=definite,indirect", str(exe),
                           str(fmu_dirs[PLANT]), str(fmu_dirs[CONTROLLER])],
                          capture_output=True, text=True, timeout=600,
                          env={"PATH": os.environ.get("PATH", "/usr/bin:/bin")})
    # 9: valgrind found an invalid access or a leak; 2: a check of the host failed
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert proc.stdout.strip().endswith("OK")
