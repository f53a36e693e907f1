"""The SSP file with the FMI 3.0 components (``cosim export --fmi 3``).

SSP 1.0 does not restrict the FMI version of its components. What is compared
is the FMI 2.0 native export (tests/test_systems.py runs it in fmpy's SSP
runner, OMSimulator, ecos): the same SSD and SSV files byte for byte, valid
against the SSP 1.0 schemas as fmpy reads them, the packed FMUs the FMI 3.0
ones. The cosim master has no SSP reader: the component-level importer of
tests/test_systems.py reads the file and cosim.host.fmi3 runs what it binds,
equal to the FMI 2.0 run. Where a tool refuses the file (fmpy's SSP runner,
libcosim for the OSP files), the refusal is measured here, as docs/importing.md
states it.
"""

import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd, read_ssv, validate_tree

from cosim.export.systems import (OSP_FMI3_REFUSED, SSP_NAME, export_systems, jacobi_delay,
                                  write_osp)
from cosim.host.fmi import ExtractedFmu
from cosim.host.fmi3 import run_cosim3
from cosim.host.fmus import run_cosim
from cosim.host.schedule import Schedule
from helpers import CONTROLLER, PLANT, RATE
from test_cli import assert_one_line_error, env, with_built_fmus  # noqa: F401
from test_systems import COMPONENT_FMUS, _lxml, component_level_read
from warm_python import run_warm

pytestmark = pytest.mark.native


@pytest.fixture(scope="module")
def fmi3_system(fmi3_fmus, tmp_path_factory):
    return export_systems(tmp_path_factory.mktemp("fmi3_system"), fmi3_fmus)


@pytest.fixture(scope="module")
def fmi2_system(native_fmus, tmp_path_factory):
    return export_systems(tmp_path_factory.mktemp("fmi2_native_system"), native_fmus)


def test_the_fmi3_ssp_is_valid_and_its_components_are_the_fmi3_fmus(fmi3_system, fmi3_fmus,
                                                                     tmp_path):
    ssp, osp = fmi3_system
    assert osp is None                                   # libcosim loads no FMI 3.0 FMU
    ssd = read_ssd(str(ssp), validate=True)              # against the SSP 1.0 schema
    sources = {c.name: c.source for c in ssd.system.elements}
    assert sources == {c: f"resources/{m}.fmu" for c, m in COMPONENT_FMUS.items()}
    with zipfile.ZipFile(ssp) as z:
        names = z.namelist()
        for name in names:
            if name.endswith(".ssd"):
                validate_tree(_lxml(z.read(name)), "SystemStructureDescription.xsd")
        z.extractall(tmp_path)
    ssvs = [n for n in names if n.endswith(".ssv")]
    assert len(ssvs) == 3 * 28
    for name in ssvs:
        read_ssv(str(ssp), name, validate=True)
    for component, model in COMPONENT_FMUS.items():
        packed = tmp_path / sources[component]
        assert packed.read_bytes() == Path(fmi3_fmus[model]).read_bytes(), component
        assert read_model_description(str(packed)).fmiVersion == "3.0"
    # Every parameter bound on a component is a variable of its FMI 3.0 FMU, or an element
    # NAME[i] of one of its arrays (SSP 1.0 has no word for an element: the FMI 2.0 name).
    values, _, wires = component_level_read(ssp)
    for component, bound in values.items():
        md = read_model_description(str(tmp_path / sources[component]))
        names = {v.name for v in md.modelVariables}
        for v in md.modelVariables:
            if v.dimensions:
                names |= {f"{v.name}[{i}]" for i in range(1, int(v.dimensions[0].start) + 1)}
        assert set(bound) <= names, (component, set(bound) - names)
    assert (("controller", "u"), ("plant", "u")) in wires


def test_the_fmi3_ssp_differs_from_the_fmi2_one_only_in_the_fmus_it_packs(fmi3_system,
                                                                          fmi2_system):
    with zipfile.ZipFile(fmi3_system[0]) as a, zipfile.ZipFile(fmi2_system[0]) as b:
        assert sorted(a.namelist()) == sorted(b.namelist())
        differ = sorted(n for n in a.namelist() if a.read(n) != b.read(n))
    assert differ == sorted(f"resources/{m}.fmu" for m in COMPONENT_FMUS.values())


@pytest.mark.slow
def test_the_system_read_from_the_fmi3_ssp_runs_in_the_cosim_master_like_fmi2(fmi3_system,
                                                                              native_fmus,
                                                                              tmp_path):
    # The cosim master has no SSP reader: an independent one (tests/test_systems.py) reads
    # the component-level values and the FMUs; cosim.host.fmi3 runs them with the delay a
    # single-rate Jacobi master adds (the SSP's controller.extra_delay is that delay, and
    # fmpy's runner on the FMI 2.0 file equals this run shifted by one step).
    ssp, _ = fmi3_system
    values, sources, _ = component_level_read(ssp)
    with zipfile.ZipFile(ssp) as z:
        z.extractall(tmp_path)
    controller = {k: v for k, v in values["controller"].items() if k != "T_step"}
    schedule = Schedule(master_delay=jacobi_delay("single-rate", controller["T_y"],
                                                  controller["T_u"]))
    fmi3 = run_cosim3(schedule, tmp_path / sources["plant"], tmp_path / sources["controller"],
                      values["plant"], controller)
    plant2, controller2 = ExtractedFmu(native_fmus[PLANT]), ExtractedFmu(native_fmus[CONTROLLER])
    try:
        fmi2 = run_cosim(schedule, plant2, controller2, values["plant"], controller)
    finally:
        plant2.cleanup()
        controller2.cleanup()
    assert np.nanmax(np.abs(fmi3["u"])) > 0              # the controller commands air
    for name in ("z", "p_a", "u"):                       # u: NaN after the last sample
        assert np.array_equal(fmi3[name], fmi2[name], equal_nan=True), name


@pytest.mark.slow
def test_fmpys_ssp_runner_refuses_the_fmi3_components(fmi3_system):
    # fmpy 0.3.32's runner (fmpy/ssp/simulation.py, instantiate_fmu) takes every FMU that
    # is not FMI 1.0 for FMI 2.0 and loads it with FMU2Slave, from binaries/linux64/ (FMI
    # 3.0: binaries/x86_64-linux/); its get_value/set_value know FMI 2.0's types only.
    ssp, _ = fmi3_system
    ps = read_ssv(str(ssp), "resources/impulse_proposed.ssv")
    with pytest.raises(Exception, match=r"Cannot find shared library .*binaries/linux64/"
                                        rf"{PLANT}\.so"):
        simulate_ssp(str(ssp), stop_time=0.1, step_size=0.005, parameter_set=ps)


@pytest.mark.slow
def test_libcosim_refuses_fmi3_fmus_as_the_export_says(fmi3_fmus, tmp_path):
    # Why --fmi 3 writes no osp/: the OSP files of the FMI 3.0 FMUs, written anyway, are
    # refused by libcosim at loading, with the message the export quotes.
    write_osp(tmp_path / "osp", fmi3_fmus[PLANT], fmi3_fmus[CONTROLLER], fmi3_fmus[RATE])
    proc = run_warm(f"""
        from cosim.export.libcosim import run_libcosim
        try:
            run_libcosim({str(tmp_path / "osp")!r}, 0.1)
            print("RAN")
        except AssertionError as e:
            print("REFUSED", e)
    """, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "REFUSED" in proc.stdout and "Unsupported FMI version" in proc.stdout
    assert OSP_FMI3_REFUSED.split('"')[1] in proc.stdout


@pytest.mark.slow
def test_cosim_export_fmi3_writes_the_ssp_into_its_own_folder(native_fmus, fmi3_fmus, env,
                                                              tmp_path):
    built = tmp_path / "build" / "fmus"
    shutil.copytree(Path(native_fmus[PLANT]).parent, built / "native")
    shutil.copytree(Path(fmi3_fmus[PLANT]).parent, built / "fmi3")
    work = tmp_path / "work"
    work.mkdir()
    proc = subprocess.run(with_built_fmus(built, ["export", "--fmi", "3"]), capture_output=True,
                          text=True, env=env, cwd=work, timeout=300)
    assert proc.returncode == 0, proc.stderr
    folder = work / "build" / "system" / "fmi3"
    assert sorted(p.name for p in folder.iterdir()) == [SSP_NAME]
    assert "no osp/" in proc.stdout and "libcosim" in proc.stdout
    with zipfile.ZipFile(folder / SSP_NAME) as z:
        assert z.read(f"resources/{CONTROLLER}.fmu") == Path(fmi3_fmus[CONTROLLER]).read_bytes()
    proc = subprocess.run(with_built_fmus(built, ["export", "--fmi", "3", "--fmus", "python"]),
                          capture_output=True, text=True, env=env, cwd=work, timeout=300)
    assert proc.returncode == 2
    assert_one_line_error(proc, "--fmi 3 --fmus python", "native FMI 3.0")
