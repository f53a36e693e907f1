"""SSP and OSP system descriptions, run by fmpy's SSP runner and by libcosim."""

import zipfile
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd, read_ssv

from cosim.fmi import ExtractedFmu
from cosim.master import run_cosim
from cosim.metrics import convergence_time, rmse
from cosim.scenarios import SCENARIOS
from cosim.schedule import Schedule
from cosim.systems import closed_loop_cases, export_systems, jacobi_delay, system_parameters
from helpers import run_python

IMPULSE = {c.key: c for c in SCENARIOS["impulse"].cases}
OSP_NS = {"o": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}


@pytest.fixture(scope="module")
def systems(fmus, tmp_path_factory):
    return export_systems(tmp_path_factory.mktemp("system"), fmus)


@pytest.fixture(scope="module")
def pair(fmus):
    plant = ExtractedFmu(fmus["PneumaticIsolationTable"])
    controller = ExtractedFmu(fmus["MultirateMPCController"])
    yield plant, controller
    plant.cleanup()
    controller.cleanup()


def emulated(pair, case, master_delay, controller_params):
    """Our controller-first master, delaying the commands like another master would."""
    plant_params = {**case.plant, "seed": 1}
    params = {k: v for k, v in controller_params.items() if k != "T_step"}
    return run_cosim(Schedule(master_delay=master_delay), pair[0], pair[1], plant_params, params)


def test_ssp_is_valid_and_has_a_parameter_set_per_case(systems):
    ssp, _ = systems
    read_ssd(str(ssp), validate=True)                    # against the SSP 1.0 schema
    with zipfile.ZipFile(ssp) as z:
        names = set(z.namelist())
    cases = closed_loop_cases()
    assert len(cases) == 4 + 3 + 1 + 20
    for scenario, case, run, _ in cases:
        suffix = f"_run{run:02d}" if scenario.runs > 1 else ""
        entry = f"resources/{scenario.name}_{case.key}{suffix}.ssv"
        assert entry in names
        params = {p.name: p.value for p in read_ssv(str(ssp), entry, validate=True).parameters}
        T_u = case.controller["T_u"]
        assert float(params["controller.T_step"]) == T_u
        assert float(params["controller.extra_delay"]) == T_u
    assert {"resources/PneumaticIsolationTable.fmu", "resources/MultirateMPCController.fmu"} <= names


def test_fmpys_ssp_runner_adds_exactly_one_step_of_delay(systems, pair):
    ssp, _ = systems
    ps = read_ssv(str(ssp), "resources/impulse_proposed.ssv")
    res = simulate_ssp(str(ssp), stop_time=5.0, step_size=0.005, parameter_set=ps)
    z = res["plant.z"][:1000]                            # after each step: z at t + 5 ms
    case = IMPULSE["proposed"]
    _, controller = system_parameters(case, 1, "single-rate")
    right = emulated(pair, case, jacobi_delay("single-rate", 0.02, 0.005), controller)
    assert controller["extra_delay"] == 0.005
    scale = np.abs(right["z"]).max()
    assert np.abs(z - right["z"][1:1001]).max() <= 1e-9 * scale
    # The measurement discriminates: without the delay the trajectories differ clearly.
    wrong = emulated(pair, case, 0.0, controller)
    assert np.abs(z - wrong["z"][1:1001]).max() > 1e-3 * scale


def test_osp_files_carry_the_step_sizes_and_the_delay(systems):
    _, osp = systems
    root = ElementTree.parse(osp / "OspSystemStructure.xml").getroot()
    steps = {s.get("name"): float(s.get("stepSize")) for s in root.iter(f"{{{OSP_NS['o']}}}Simulator")}
    assert steps == {"plant": 0.005, "controller": 0.02, "rate_transition": 0.005}
    conv = ElementTree.parse(osp / "impulse" / "conventional" / "OspSystemStructure.xml").getroot()
    steps = {s.get("name"): float(s.get("stepSize")) for s in conv.iter(f"{{{OSP_NS['o']}}}Simulator")}
    assert steps == {"plant": 0.005, "controller": 0.02, "rate_transition": 0.02}
    values = {iv.get("variable"): iv[0].get("value") for iv in
              root.find("o:Simulators/o:Simulator[@name='controller']/o:InitialValues", OSP_NS)}
    assert float(values["extra_delay"]) == pytest.approx(0.025)
    assert (osp / "impulse" / "conventional" / "OspSystemStructure.xml").is_file()


@pytest.fixture(scope="module")
def libcosim_runs(systems, tmp_path_factory):
    # libcosim aborts its process on an FMU error (an uncaught C++ exception), so it runs
    # in a child process: a failure there fails these tests, not the whole session.
    _, osp = systems
    out = tmp_path_factory.mktemp("libcosim")
    proc = run_python(f"""
        import numpy as np
        from cosim.libcosim import run_libcosim
        for key in ("proposed", "conventional"):
            r = run_libcosim({str(osp / "impulse")!r} + "/" + key, 5.0)
            np.savez({str(out)!r} + "/" + key + ".npz", **r)
    """, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return {key: dict(np.load(out / f"{key}.npz")) for key in ("proposed", "conventional")}


@pytest.mark.parametrize("key", ["proposed", "conventional"])
def test_libcosim_equals_fmpy_master_with_the_same_total_delay(libcosim_runs, pair, key):
    case = IMPULSE[key]
    _, controller = system_parameters(case, 1, "osp")
    delay = jacobi_delay("osp", case.controller["T_y"], case.controller["T_u"])
    assert delay == pytest.approx({"proposed": 0.025, "conventional": 0.040}[key])
    assert controller["extra_delay"] == delay
    ref = emulated(pair, case, delay, controller)
    got = libcosim_runs[key]
    for name in ("z", "p_a", "u_act"):
        scale = max(np.abs(ref[name]).max(), 1e-300)
        assert np.abs(got[name] - ref[name][1:]).max() <= 1e-9 * scale, name


def test_proposed_still_beats_conventional_under_libcosim(libcosim_runs):
    p, c = libcosim_runs["proposed"], libcosim_runs["conventional"]
    assert rmse(p["time"], p["z"]) < rmse(c["time"], c["z"])
    assert convergence_time(p["time"], p["z"], 1.0) < convergence_time(c["time"], c["z"], 1.0)
