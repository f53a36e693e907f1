"""``cosim run SCENARIO --fmi 3``: the paper's scenarios through the FMI 3.0 FMUs, by command line.

The reference is the same command with ``--fmus native`` (the FMI 2.0 build of
the same model.c): the CSVs must be the same bytes, the folder its own
(``out/fmi3/``), the provenance must say FMI 3.0. ``--fmi 3`` with the
pythonfmu build, or with the in-process cores, is refused in one line before
any run; an FMI 2.0 FMU given to ``--fmi 3`` (and the other way round) too.
"""

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from helpers import CONTROLLER, PLANT
from test_cli import assert_one_line_error, cosim, env, with_built_fmus  # noqa: F401

pytestmark = pytest.mark.native


@pytest.fixture()
def built3(native_fmus, fmi3_fmus, tmp_path):
    """A build/fmus/ folder with the native FMI 2.0 and the FMI 3.0 FMUs, as build_fmus.py
    writes them (native/ and fmi3/)."""
    folder = tmp_path / "build" / "fmus"
    shutil.copytree(Path(native_fmus[PLANT]).parent, folder / "native")
    shutil.copytree(Path(fmi3_fmus[PLANT]).parent, folder / "fmi3")
    return folder


def run(built, args, env, cwd):
    return subprocess.run(with_built_fmus(built, args), capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=300)


def test_run_impulse_fmi3_equals_the_fmi2_native_run_byte_for_byte(built3, env, tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    for args in (["--fmi", "3"], ["--fmus", "native"]):
        proc = run(built3, ["run", "impulse", "--no-figures", *args], env, work)
        assert proc.returncode == 0, proc.stderr
    fmi3, fmi2 = work / "out" / "fmi3" / "impulse", work / "out" / "native" / "impulse"
    csvs = sorted(p.name for p in fmi2.glob("*.csv"))
    assert csvs == sorted(p.name for p in fmi3.glob("*.csv")) and len(csvs) == 3
    for name in csvs:
        assert (fmi3 / name).read_bytes() == (fmi2 / name).read_bytes(), name
    assert (fmi3 / "proposed.csv").stat().st_size > 10000       # a whole run, not a header
    p3 = json.loads((fmi3 / "metrics.json").read_text())["provenance"]
    p2 = json.loads((fmi2 / "metrics.json").read_text())["provenance"]
    assert p3["fmi_version"] == "3.0" and p2["fmi_version"] == "2.0"
    assert p3["build"] == "native" and p3["engine"] == "fmu"
    for role in ("plant", "controller"):
        assert p3["fmus"][role]["fmi_version"] == "3.0"
        model = p3["fmus"][role]["model_name"]
        assert p3["fmus"][role]["path"] == str(built3 / "fmi3" / f"{model}.fmu")
        assert p3["fmus"][role]["guid"] != p2["fmus"][role]["guid"]
    assert p3["cases"] == p2["cases"]               # every parameter, typed alike
    assert "FMI 3.0, native C build" in (work / "out" / "fmi3" / "report.md").read_text()
    assert not (work / "out" / "impulse").exists()  # the default results untouched


@pytest.mark.parametrize("args, words", [
    (["--fmus", "python"], ["--fmi 3 --fmus python", "no pythonfmu FMI 3.0 build",
                            "docs/pythonfmu3.md"]),
    (["--engine", "inprocess"], ["--fmi 3", "--engine inprocess"]),
])
def test_fmi3_with_the_pythonfmu_build_or_the_cores_is_refused_in_one_line(env, tmp_path, args,
                                                                           words):
    proc = cosim(["run", "impulse", "--fmi", "3", *args], env, tmp_path)
    assert proc.returncode == 2
    assert_one_line_error(proc, *words)
    assert not (tmp_path / "out").exists()


def test_an_fmu_of_the_other_fmi_version_is_one_line(native_fmus, fmi3_fmus, env, tmp_path):
    for fmi, fmus, words in ((["--fmi", "3"], native_fmus, ["FMI 2.0 FMU, not FMI 3.0"]),
                             ([], fmi3_fmus, ["FMI 3.0 FMU, not FMI 2.0", "--fmi 3"])):
        proc = cosim(["run", "impulse", *fmi, "--plant-fmu", str(fmus[PLANT]),
                      "--controller-fmu", str(fmus[CONTROLLER])], env, tmp_path)
        assert proc.returncode == 1
        assert_one_line_error(proc, str(fmus[PLANT]), *words)
    assert not (tmp_path / "out").exists()


def test_set_of_array_elements_through_fmi3_equals_the_fmi2_run_and_acts(built3, env, tmp_path):
    # q[1], q[2]: elements of the FMI 3 array q, scalars of FMI 2; the master writes the array
    work = tmp_path / "work"
    work.mkdir()
    sets = ["--set", "q[1]=2e9", "--set", "q[2]=3e7"]
    for args in (["--fmi", "3"], ["--fmus", "native"]):
        proc = run(built3, ["run", "impulse", "--no-figures", *sets, *args], env, work)
        assert proc.returncode == 0, proc.stderr
    (fmi3,) = [p.parent for p in (work / "out").glob("fmi3*/impulse/proposed.csv")]
    (fmi2,) = [p.parent for p in (work / "out").glob("native*/impulse/proposed.csv")]
    for name in ("proposed.csv", "exact.csv", "conventional.csv"):
        assert (fmi3 / name).read_bytes() == (fmi2 / name).read_bytes(), name
    cases = json.loads((fmi3 / "metrics.json").read_text())["provenance"]["cases"]
    assert json.dumps(cases).count('"q[1]": 2000000000.0') >= 3
    default = run(built3, ["run", "impulse", "--no-figures", "--fmi", "3"], env, work)
    assert default.returncode == 0, default.stderr
    assert ((work / "out" / "fmi3" / "impulse" / "proposed.csv").read_bytes()
            != (fmi3 / "proposed.csv").read_bytes())            # the set weights acted
