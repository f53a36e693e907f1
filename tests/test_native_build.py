"""The native build: the same interface as the pythonfmu build, validation, sources that
rebuild the binary, the parameter checks of both builds, build options."""

import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree.ElementTree import fromstring

import numpy as np
import pytest
from test_native_fmi import Native

from fmu_build.catalogue import CATALOGUE
from fmu_build.native_build import build_native_fmu
from helpers import NONLINEAR, PLANT, RATE, rebuild_with_fmpy

REPO = Path(__file__).resolve().parents[1]
NATIVE = [PLANT, NONLINEAR, RATE]
IGNORED = {"generationTool", "needsExecutionTool", "guid", "canNotUseMemoryManagementFunctions"}


def description(path):
    with zipfile.ZipFile(path) as z:
        return fromstring(z.read("modelDescription.xml"))


def flat(element):
    """Every element below ``element`` as (path, attributes), without the native-only parts."""
    out = []

    def walk(e, where):
        if e.tag == "SourceFiles":
            return
        out.append((where + "/" + e.tag, {k: v for k, v in e.attrib.items() if k not in IGNORED}))
        for child in e:
            walk(child, where + "/" + e.tag)
    walk(element, "")
    return out


@pytest.mark.parametrize("model", NATIVE)
def test_model_descriptions_of_both_builds_agree_variable_by_variable(fmus, native_fmus, model):
    py, nat = description(fmus[model]), description(native_fmus[model])
    assert flat(py) == flat(nat)
    py_vars = py.find("ModelVariables").findall("ScalarVariable")
    nat_vars = nat.find("ModelVariables").findall("ScalarVariable")
    assert len(py_vars) == len(nat_vars) > 0
    for a, b in zip(py_vars, nat_vars):
        assert a.attrib == b.attrib
        assert [(c.tag, c.attrib) for c in a] == [(c.tag, c.attrib) for c in b]
    cs = nat.find("CoSimulation")
    assert cs.get("needsExecutionTool") == "false"
    assert py.find("CoSimulation").get("needsExecutionTool") == "true"
    assert "native" in nat.get("generationTool")
    with zipfile.ZipFile(native_fmus[model]) as z:
        names = set(z.namelist())
    listed = [f.get("name") for f in cs.find("SourceFiles")]
    assert listed == ["fmi2Functions.c", "cosimulation.c", "fmu_util.c", "model.c"]
    assert {f"sources/{n}" for n in listed} <= names
    assert {"sources/fmi2Functions.h", "sources/fmu_model.h", "sources/config.h",
            f"binaries/linux64/{model}.so", "documentation/README.md"} <= names


@pytest.mark.parametrize("model", NATIVE)
def test_native_fmus_pass_fmpy_validation(native_fmus, model):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(native_fmus[model])) == []


@pytest.mark.parametrize("model", NATIVE)
def test_every_parameter_check_of_the_python_table_exists_in_c(native_fmus, tmp_path, model):
    # The oracle: Variable.coerce, the check the pythonfmu build applies to every set.
    import importlib
    module = importlib.import_module(CATALOGUE[model].module)
    inst = Native(native_fmus[model], tmp_path)
    try:
        inst.fmu.setupExperiment(startTime=0.0)
        checked = inst.sets_like_the_table(
            getattr(module, model).VARIABLES,
            [0.0, -1.0, 1e-4, 5e-4, 2e-3, -1e-4], [0, 1, -1, -5, 7, 2 ** 31 - 1])
        assert checked > 20
    finally:
        inst.free()


def _run(path, tmp, name):
    inst = Native(path, tmp, name=name, logging_on=False)
    try:
        inst.start({"sensor_noise": True, "seed": 2})
        rows = []
        for k in range(400):
            t = k * 0.005
            inst.fmu.setReal([inst.vr["u"]], [2.7e-4 if 0.1 - 1e-12 <= t < 0.105 - 1e-12 else 0.0])
            inst.fmu.doStep(t, 0.005)
            rows.append(inst.get("z", "dz", "p_a", "p_b", "z_meas", "u_act"))
        return np.array(rows)
    finally:
        inst.free()


def test_fmpy_rebuilds_the_binary_from_the_fmus_own_sources(native_fmus, tmp_path):
    path = native_fmus[PLANT]
    unzipped = tmp_path / "rebuilt"
    rebuild_with_fmpy(path, unzipped)
    rebuilt = tmp_path / "PneumaticIsolationTable.fmu"
    with zipfile.ZipFile(rebuilt, "w") as z:
        for f in unzipped.rglob("*"):
            if f.is_file():
                z.write(f, f.relative_to(unzipped).as_posix())
    a, b = _run(path, tmp_path, "orig"), _run(rebuilt, tmp_path, "rebuilt")
    scale = np.max(np.abs(a), axis=0)
    assert np.all(np.abs(a - b) <= 1e-12 * scale)
    assert np.array_equal(a[:, 4] - a[:, 0] != 0, b[:, 4] - b[:, 0] != 0)


def test_build_options_change_the_native_table(tmp_path):
    fmu = build_native_fmu(CATALOGUE[RATE], tmp_path, options={"N_INPUTS": 6})
    names = [v.get("name") for v in description(fmu).find("ModelVariables")]
    assert names[:6] == [f"U[{j}]" for j in range(1, 7)] and "U[7]" not in names
    inst = Native(fmu, tmp_path)
    try:
        inst.start()
        inst.fmu.setReal([inst.vr[f"U[{j}]"] for j in range(1, 7)],
                         [0.1 * j for j in range(1, 7)])
        got = []
        for k in range(4):                   # 4 steps of 5 ms per T_y = 20 ms, 6 inputs
            inst.fmu.doStep(k * 0.005, 0.005)
            got.append(inst.get("u")[0])
        # element floor(phase * 6 / 4) + 1 for phase 0..3: U[1], U[2], U[4], U[5]
        assert got == [0.1, 0.2, 0.4, 0.5]
    finally:
        inst.free()


def test_build_script_writes_native_fmus_beside_the_pythonfmu_ones(tmp_path):
    proc = subprocess.run([sys.executable, str(REPO / "scripts" / "build_fmus.py"), "--out",
                           str(tmp_path), RATE], capture_output=True, text=True,
                          cwd=str(REPO))
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "RateTransition.fmu").is_file()
    assert (tmp_path / "native" / "RateTransition.fmu").is_file()
