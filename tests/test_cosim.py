"""The fmpy master, the scenarios, their claims, the CLI."""

import json
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from cosim.cli import UsageError, parse_settings
from cosim.host.fmi import FmuCallError
from cosim.host.fmus import FmuPair, run_cosim
from cosim.host.inprocess import run_inprocess
from cosim.host.schedule import Schedule
from cosim.paper.runner import run_scenario
from cosim.paper.scenarios import SCENARIOS
from helpers import CONTROLLER, NONLINEAR, PLANT, run_python


@pytest.fixture(scope="module")
def pair(fmus):
    with FmuPair(fmus[PLANT], fmus[CONTROLLER]) as p:
        yield p


@pytest.fixture(scope="module")
def results(pair, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    return {name: run_scenario(SCENARIOS[name], out, "fmu", pair, figures=False)
            for name in ("pulse", "single-rate", "impulse", "experiment")}


def test_fmpy_master_equals_the_inprocess_loop_for_the_impulse_scenario(pair):
    for case in SCENARIOS["impulse"].cases:
        fmi = run_cosim(case.schedule, pair.plant, pair.controller, case.plant, case.controller)
        ref = run_inprocess(case.schedule, case.plant, case.controller)
        for name in ref:
            scale = max(np.abs(ref[name][:-1]).max(), 1e-300)
            assert np.all(np.abs(fmi[name][:-1] - ref[name][:-1]) <= 1e-9 * scale), (case.key, name)


@pytest.fixture(scope="module")
def nonlinear_pair(fmus):
    with FmuPair(fmus[NONLINEAR], fmus[CONTROLLER]) as p:
        yield p


@pytest.mark.parametrize("noise", [{}, {"sensor_noise": True, "seed": 3}])
def test_fmpy_master_with_the_nonlinear_plant_equals_the_inprocess_loop(nonlinear_pair, noise):
    # The tolerance of the linear plant's test: the master steps the plant to t_k + h and
    # the in-process loop to t_0 + (k + 1) h, which differ by round-off; the adaptive
    # integrator's steps then differ in the last bits (measured: 2e-13 of each signal).
    case = next(c for c in SCENARIOS["impulse"].cases if c.key == "proposed")
    plant = {**case.plant, **noise}
    fmi = run_cosim(case.schedule, nonlinear_pair.plant, nonlinear_pair.controller, plant,
                    case.controller)
    ref = run_inprocess(case.schedule, plant, case.controller, plant_model="nonlinear")
    assert set(fmi) == set(ref)
    for name in ref:
        scale = max(np.abs(ref[name][:-1]).max(), 1e-300)
        assert np.all(np.abs(fmi[name][:-1] - ref[name][:-1]) <= 1e-9 * scale), name
    assert np.array_equal(fmi["u"][:-1], ref["u"][:-1])      # the same decisions
    # It is the physical plant: the linear one gives a trajectory 2.5 % of the peak apart.
    linear = run_inprocess(case.schedule, plant, case.controller)
    scale = np.abs(ref["z"]).max()
    assert np.abs(linear["z"] - ref["z"]).max() > 1e-3 * scale
    assert (ref["z_meas"] != ref["z"]).any() == bool(noise)


@pytest.mark.parametrize("case_key, plant_steps, controller_steps, controller_h", [
    ("proposed", 1000, 250, 0.020), ("conventional", 1000, 250, 0.020)])
def test_each_fmu_is_stepped_at_its_own_rate(pair, case_key, plant_steps, controller_steps,
                                              controller_h):
    case = next(c for c in SCENARIOS["impulse"].cases if c.key == case_key)
    instances = []
    run_cosim(case.schedule, pair.plant, pair.controller, case.plant, case.controller,
              instances=instances)
    plant, controller = instances
    assert dict(plant.step_sizes) == {0.005: plant_steps}
    assert dict(controller.step_sizes) == {controller_h: controller_steps}


def test_single_rate_5ms_steps_the_controller_every_5ms(pair):
    case = SCENARIOS["single-rate"].cases[0]
    instances = []
    run_cosim(case.schedule, pair.plant, pair.controller, case.plant, case.controller,
              instances=instances)
    assert dict(instances[1].step_sizes) == {0.005: 1000}


def test_loop_delay_is_exactly_the_plants_L(pair):
    case = next(c for c in SCENARIOS["impulse"].cases if c.key == "proposed")
    r = run_cosim(case.schedule, pair.plant, pair.controller, case.plant, case.controller)
    k = np.arange(len(r["time"]) - 1)
    command = np.choose(k % 4, [r[f"U[{j}]"][:-1] for j in range(1, 5)])
    assert np.array_equal(r["u"][:-1], command)        # controller-first: no extra delay
    # The plant's input at tick k acts from tick k + L / T_plant = k + 4, not later.
    assert np.array_equal(r["u_act"][4:-1], r["u"][:-5])
    first = np.nonzero(command)[0][0]
    assert r["u_act"][first + 3] == 0 and r["u_act"][first + 4] == command[first]


@pytest.mark.slow
def test_fig6_fig7_ratio_and_integrator(results):
    m = results["pulse"].metrics
    assert m["pulse_20ms"]["final"] / m["pulse_5ms"]["final"] == pytest.approx(4.0, rel=1e-6)
    assert 3.8 < m["pulse_20ms"]["peak"] / m["pulse_5ms"]["peak"] < 4.0
    assert m["pulse_5ms"]["final"] == pytest.approx(m["pulse_5ms"]["analytic_steady_state"],
                                                    rel=1e-6)


@pytest.mark.slow
def test_fig8_fig9_damping_is_worse_at_20ms(results):
    m = results["single-rate"].metrics
    d5, d20 = m["conventional_5ms_discrete"], m["conventional_20ms_discrete"]
    assert d20["convergence_time"] > d5["convergence_time"]
    assert d20["rmse"] > 1.5 * d5["rmse"]


@pytest.mark.slow
def test_fig13_proposed_beats_conventional(results):
    m = results["impulse"].metrics
    p, c = m["proposed"], m["conventional"]
    assert p["rmse"] < c["rmse"] and p["convergence_time"] < c["convergence_time"]


@pytest.mark.slow
def test_experiment_what_the_model_supports(results):
    m = results["experiment"].metrics
    p, c = m["proposed"], m["conventional"]
    assert len(p["rmse"]) == len(c["rmse"]) == 10
    assert p["rmse_mean"] < c["rmse_mean"]                # Table 1's ordering
    assert p["none"] < c["none"]                          # more conventional runs never settle
    # Different seeds really give different runs.
    assert len({round(x, 12) for x in p["rmse"]}) > 5


@pytest.mark.slow
def test_outputs_on_disk(results):
    r = results["impulse"]
    folder = r.folder
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["proposed"]["rmse"] == pytest.approx(r.metrics["proposed"]["rmse"])
    csv = folder / "proposed.csv"
    header = csv.read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "U[1]" in header and "u_act" in header
    data = np.genfromtxt(csv, delimiter=",", skip_header=1)
    assert np.array_equal(data[:, header.index("z")], r.of_case("proposed")[0].data["z"])
    assert not list(folder.parent.glob(".*.partial"))


def test_failed_run_leaves_nothing_that_looks_complete(pair, tmp_path):
    bad = {"controller": {"b_u": 0.0}}                    # not stabilizable: init fails
    with pytest.raises(FmuCallError) as err:
        run_scenario(SCENARIOS["impulse"], tmp_path, "fmu", pair, overrides=bad, figures=False)
    text = str(err.value)
    assert "controller" in text and "fmi2ExitInitializationMode" in text and "t = 0 s" in text
    assert "stabilizable" in text
    assert list(tmp_path.iterdir()) == []


def test_parse_settings():
    s = parse_settings(["plant.L=0.03", "kalman=true", "impulse=0.5", "controller.method=3"])
    assert s == {"plant": {"L": 0.03, "impulse": 0.5}, "controller": {"kalman": True, "method": 3}}
    for bad, words in [(["L=0.03"], "both FMUs"), (["foo=1"], "no parameter 'foo'"),
                       (["plant.kalman=1"], "the plant has no parameter 'kalman'"),
                       (["kalman=maybe"], "true or false"), (["impulse"], "NAME=VALUE")]:
        with pytest.raises(UsageError, match=words):
            parse_settings(bad)


def cli(*args, cwd=None):
    return run_python(f"""
        import sys
        from cosim.cli import main
        sys.exit(main({list(args)!r}))
    """)


@pytest.mark.slow
def test_cli_errors_are_one_line(fmus):
    paths = ("--plant-fmu", str(fmus[PLANT]),
             "--controller-fmu", str(fmus[CONTROLLER]))
    for args, words in [(("run", "nope"), "unknown scenario 'nope'"),
                        (("run", "impulse", "--set", "foo=1", *paths), "no parameter 'foo'"),
                        (("run", "impulse", "--set", "L=1", *paths), "both FMUs"),
                        (("run", "impulse", "--set", "kalman=2", "--engine", "inprocess"),
                         "true or false"),
                        (("run", "impulse", "--plant-fmu", "/no/such.fmu"), "no plant FMU at")]:
        proc = cli(*args)
        assert proc.returncode != 0
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and words in lines[0], proc.stderr
        assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_cli_list_and_help():
    proc = cli("list")
    assert proc.returncode == 0
    assert all(name in proc.stdout for name in SCENARIOS)
    proc = cli("run", "--help")
    assert proc.returncode == 0 and "--set NAME=VALUE" in proc.stdout and "examples" in proc.stdout


@pytest.mark.slow
def test_cli_runs_a_scenario_with_swapped_fmus(fmus, tmp_path):
    plant = shutil.copy(fmus[PLANT], tmp_path / "MyPlant.fmu")
    proc = cli("run", "impulse", "--out", str(tmp_path / "out"), "--plant-fmu", str(plant),
               "--controller-fmu", str(fmus[CONTROLLER]), "--set", "impulse=0.5")
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "out"
    assert (out / "impulse" / "fig13_impulse.png").stat().st_size > 10_000
    report = (out / "report.md").read_text()
    assert "| Fig. 13 |" in report and "holds" in report
    # --set reached the plant: the run is the one with a 0.5 N s impulse.
    data = np.genfromtxt(out / "impulse" / "proposed.csv", delimiter=",", names=True)
    case = SCENARIOS["impulse"].cases[0]
    ref = run_inprocess(case.schedule, {**case.plant, "seed": 1, "impulse": 0.5}, case.controller)
    assert np.allclose(data["z"], ref["z"], rtol=0, atol=1e-9 * np.abs(ref["z"]).max())
    assert ref["z"].min() > -0.0025                       # smaller than the 0.757 N s ball


@pytest.mark.parametrize("master_delay", [0.0, 0.005, 0.025])
def test_the_documented_delay_probe(pair, master_delay):
    # docs/importing.md: start displaced; the first nonzero u_act is at L + the master's delay.
    r = run_cosim(Schedule(stop_time=0.1, master_delay=master_delay), pair.plant, pair.controller,
                  {"z0": 1e-3, "impulse": 0.0}, {"extra_delay": master_delay})
    assert r["U[1]"][0] != 0                              # the first decision already acts
    first = r["time"][np.nonzero(r["u_act"])[0][0]]
    assert first == pytest.approx(0.020 + master_delay, abs=1e-12)


@pytest.mark.parametrize("threadpoolctl", [True, False])
def test_the_fmus_pin_blas_to_one_thread(fmus, threadpoolctl):
    # The plant FMU's own copy of fmu_support pins the process's BLAS when it initializes,
    # through threadpoolctl or, on a host without it, through OpenBLAS's own function.
    proc = run_python(f"""
        import ctypes, sys
        if not {threadpoolctl}:
            sys.modules["threadpoolctl"] = None          # a host without threadpoolctl
        import numpy, scipy.linalg
        from fmu_support.threads import _SETTERS, _openblas_files, _symbol, blas_threads
        for path in _openblas_files():
            setter = _symbol(path, _SETTERS)
            setter.argtypes = [ctypes.c_int]
            setter(2)
        before = blas_threads()
        from cosim.host.fmi import ExtractedFmu, FmuInstance
        fmu = ExtractedFmu({str(fmus[PLANT])!r})
        inst = FmuInstance(fmu, "plant")
        inst.instantiate()
        import json
        print(json.dumps([list(before.values()), list(blas_threads().values())]))
        inst.free()
        fmu.cleanup()
    """)
    assert proc.returncode == 0, proc.stderr
    before, after = json.loads(proc.stdout)
    assert len(before) >= 1 and set(before) == {2}       # numpy's (and scipy's) OpenBLAS
    assert len(after) == len(before) and set(after) == {1}


def test_extraction_folders_are_removed_even_without_cleanup(fmus, tmp_path):
    tmp = tmp_path / "tmpdir"
    tmp.mkdir()
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(f"""
        from cosim.host.fmi import ExtractedFmu
        import os
        fmu = ExtractedFmu({str(fmus[PLANT])!r})
        print(len(os.listdir({str(tmp)!r})))
    """)], capture_output=True, text=True, env={**os.environ, "TMPDIR": str(tmp)}, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "1"                    # it was extracted there
    assert list(tmp.iterdir()) == []                     # and removed at exit


@pytest.mark.slow
def test_ctrl_c_during_a_cosimulation_is_a_keyboard_interrupt_and_the_fmus_survive(fmus):
    # SIGINT at several moments of repeated runs (instantiation, loop, freeing): always a
    # KeyboardInterrupt from the master, never an FMU failure, and the next run is unchanged.
    proc = run_python(f"""
        import os, signal, threading
        import numpy as np
        from cosim.host.fmi import FmuCallError
        from cosim.host.fmus import run_cosim
        from cosim.host.fmus import FmuPair
        from cosim.paper.scenarios import SCENARIOS
        case = SCENARIOS["impulse"].cases[0]
        with FmuPair({str(fmus[PLANT])!r},
                     {str(fmus[CONTROLLER])!r}) as pair:
            run = lambda: run_cosim(case.schedule, pair.plant, pair.controller, case.plant,
                                    case.controller)
            reference = run()
            for delay in (0.001, 0.013, 0.05, 0.11, 0.23, 0.31):
                try:
                    threading.Timer(delay, os.kill, (os.getpid(), signal.SIGINT)).start()
                    for _ in range(100):
                        run()
                    print("not interrupted")
                except KeyboardInterrupt:
                    print("interrupted")
                except FmuCallError as exc:
                    print("FmuCallError", exc)
            again = run()
            print("same" if all(np.array_equal(again[k], reference[k], equal_nan=True)
                                for k in reference) else "different")
    """, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == ["interrupted"] * 6 + ["same"], proc.stdout
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr
