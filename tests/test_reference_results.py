"""Every build of every FMU against its reference result, not only against its twin.

The references (``<Model>_ref.csv`` and the input files ``<Model>_in.csv`` beside each
FMU's readme, :mod:`fmu_build.references`) were written from the plain-Python cores by
``scripts/reference_results.py`` and are committed; nothing here writes them. A change
that moves both builds alike passes every comparison of the builds with each other; it
fails here, as the last test shows with one coefficient changed in both builds.

The tolerance: every output within :data:`~fmu_build.references.BAND` = 1e-6 of its
range of the reference at every communication point (fmpy's band rule, ``dy = 1e-6``,
no widening in time: the runs share their communication points). The builds differ from
the cores by round-off (largest measured: 6.8e-14 of the range, the nonlinear plant's
``p_a``); ``b_u`` 0.1 % off moves the plant's outputs by 2e-4 to 1e-3 of their range.
fmpy's own ``validate_result`` (``dy = 0.1``, 20 of 1000 samples wide) is checked
too: it counts a point at a step of a held signal (``u_act``, ``u``) outside its band
even when the values are equal, one point in a thousand at most here; it does not see
the 0.1 % change, which is why the band here is 1e-6.
"""

import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import pytest
from fmpy.util import read_csv, validate_result

from fmu_build.catalogue import CATALOGUE, REPO
from fmu_build.references import (REFERENCES, deviations, fmpy_command, reference_files,
                                  references_of)
from helpers import PLANT

#: (reference, build) of every reference run and every build of its FMU.
RUNS = [pytest.param(ref, build, id=f"{build}-{ref.stem}",
                     marks=[pytest.mark.native] if build == "native" else [])
        for ref in REFERENCES for build in CATALOGUE[ref.model].builds]
SHIPPED = [pytest.param(model, build, id=f"{build}-{model}",
                        marks=[pytest.mark.native] if build == "native" else [])
           for model in CATALOGUE for build in CATALOGUE[model].builds]
#: Share of points fmpy's default band may count outside (one point per run at most).
FMPY_OUTLIERS = 0.001


def simulate(fmu, reference, start_values=None):
    """The reference run of ``fmu`` through fmpy.simulate_fmu, with the reference's input file."""
    kwargs = {}
    if reference.inputs:
        kwargs["input"] = read_csv(REPO / reference.input_file)
    return fmpy.simulate_fmu(str(fmu), stop_time=reference.stop_time,
                             output_interval=reference.output_interval,
                             start_values={**dict(reference.start_values), **(start_values or {})},
                             **kwargs)


def test_every_fmu_has_a_reference_of_the_impulse_scenario_tracked_in_git():
    tracked = set(subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True,
                                 check=True).stdout.split())
    for model, spec in CATALOGUE.items():
        refs = references_of(model)
        assert refs and refs[0].result_file == f"{spec.readme.rsplit('/', 1)[0]}/{model}_ref.csv"
        assert refs[0].scenario == "impulse"
        if spec.role == "plant":
            assert {r.scenario for r in refs} == {"impulse", "pulse"}
        for path, _ in reference_files(model):
            assert path.relative_to(REPO).as_posix() in tracked


@pytest.mark.parametrize("reference, build", RUNS)
def test_each_build_matches_its_reference(build_fmus, reference, build):
    fmu = build_fmus(build)[reference.model]
    md = fmpy.read_model_description(str(fmu))
    # The readme's fmpy command gives only what differs from the default experiment.
    assert reference.output_interval == float(md.defaultExperiment.stepSize)
    if "--stop-time" not in fmpy_command(reference):
        assert reference.stop_time == float(md.defaultExperiment.stopTime)
    want = read_csv(REPO / reference.result_file)
    # The reference has every output of the FMU, the input file every input.
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert list(want.dtype.names) == ["time"] + outputs
    if reference.inputs:
        inputs = [v.name for v in md.modelVariables if v.causality == "input"]
        assert list(read_csv(REPO / reference.input_file).dtype.names) == ["time", *inputs]
    result = simulate(fmu, reference)
    worst = deviations(result, want)
    assert max(worst.values()) <= 1.0, {k: v for k, v in worst.items() if v > 1.0}
    assert validate_result(result, want) <= FMPY_OUTLIERS


@pytest.mark.parametrize("model, build", SHIPPED)
def test_the_shipped_references_are_the_tracked_files_byte_for_byte(build_fmus, model, build):
    with zipfile.ZipFile(build_fmus(build)[model]) as z:
        shipped = {n.split("/", 1)[1]: z.read(n) for n in z.namelist()
                   if n.startswith("documentation/") and n.endswith(".csv")}
    files = reference_files(model)
    assert set(shipped) == {name for _, name in files}
    for path, name in files:
        assert shipped[name] == path.read_bytes(), name


@pytest.mark.parametrize("model", list(CATALOGUE))
def test_the_readme_says_how_to_reproduce_each_reference(model):
    readme = (REPO / CATALOGUE[model].readme).read_text(encoding="utf-8")
    for reference in references_of(model):
        assert fmpy_command(reference) in readme


@pytest.mark.slow
@pytest.mark.native
@pytest.mark.parametrize("model", list(CATALOGUE))
def test_the_readmes_fmpy_command_reproduces_the_reference(native_fmus, model, tmp_path):
    # As a user would: the FMU's own documentation/ folder, the fmpy command line.
    reference = references_of(model)[0]
    fmu = native_fmus[model]
    with zipfile.ZipFile(fmu) as z:
        for name in z.namelist():
            if name.startswith("documentation/"):
                (tmp_path / name.split("/", 1)[1]).write_bytes(z.read(name))
    shutil.copy(fmu, tmp_path / f"{model}.fmu")
    args = fmpy_command(reference).split()
    args[0] = str(Path(sys.executable).with_name("fmpy"))
    proc = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    # fmpy writes a Boolean as True/False
    text = (tmp_path / f"{reference.stem}_out.csv").read_text()
    (tmp_path / "out.csv").write_text(text.replace("True", "1").replace("False", "0"))
    worst = deviations(read_csv(tmp_path / "out.csv"),
                       read_csv(tmp_path / f"{reference.stem}_ref.csv"))
    assert max(worst.values()) <= 1.0


# -- a change that moves both twins ------------------------------------------------------

#: The coefficient changed, and by how much: the valve's gain b_u, 0.1 % up.
CHANGED, FACTOR = "b_u", 1.001

_BUILD_BOTH = """
import json, sys
import fmu_build
from fmu_build.catalogue import CATALOGUE
from fmu_build.native_build import build_native_fmu
from fmu_build.python_build import build_fmu
spec = CATALOGUE[sys.argv[1]]
out = {"python": str(build_fmu(spec, sys.argv[2], validate=False)),
       "native": str(build_native_fmu(spec, sys.argv[2] + "/native", platforms=("linux64",),
                                      validate=False))}
print(json.dumps({"builds": out, "fmu_build": fmu_build.__file__}))
"""


def _copy_with_changed_coefficient(dest):
    """The packages and the build of the plant, with ``CHANGED`` multiplied by ``FACTOR``."""
    for package in {*CATALOGUE[PLANT].packages, "fmu_build"}:
        shutil.copytree(REPO / package, dest / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    model = dest / "table_model" / "model.py"
    from table_model.model import DEFAULT_COEFFICIENTS
    changed = getattr(DEFAULT_COEFFICIENTS, CHANGED) * FACTOR
    # The default in PlantCoefficients, which both builds take their start value from.
    text, n = re.subn(rf"^(    {CHANGED}: float = )\S+$", lambda m: m.group(1) + repr(changed),
                      model.read_text(encoding="utf-8"), flags=re.M)
    assert n == 1
    model.write_text(text, encoding="utf-8")


@pytest.mark.slow
@pytest.mark.native
def test_a_coefficient_changed_in_both_builds_fails_the_reference(tmp_path):
    from table_model.model import DEFAULT_COEFFICIENTS
    repo = tmp_path / "repo"
    repo.mkdir()
    _copy_with_changed_coefficient(repo)
    proc = subprocess.run([sys.executable, "-c", _BUILD_BOTH, PLANT, str(tmp_path / "fmus")],
                          cwd=repo, env={**os.environ, "PYTHONPATH": str(repo)},
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    built = json.loads(proc.stdout.strip().splitlines()[-1])
    assert Path(built["fmu_build"]).is_relative_to(repo)          # built from the copy
    reference = references_of(PLANT)[0]
    want = read_csv(REPO / reference.result_file)
    runs = {}
    for build, fmu in built["builds"].items():
        md = fmpy.read_model_description(fmu)
        start = next(v.start for v in md.modelVariables if v.name == CHANGED)
        assert float(start) == getattr(DEFAULT_COEFFICIENTS, CHANGED) * FACTOR
        runs[build] = simulate(fmu, reference)
    # The twins still agree with each other: a comparison of the builds passes ...
    twin = deviations(runs["native"], runs["python"])
    assert max(twin.values()) <= 1.0
    # ... the reference does not: the changed flow gain moves the pressures and the table.
    for build, result in runs.items():
        worst = deviations(result, want)
        assert max(worst[n] for n in ("z", "p_a", "p_b")) > 100.0, (build, worst)
        # (fmpy's default band, 10 % of the range, lets it through: why the band is 1e-6)
        assert validate_result(result, want) <= FMPY_OUTLIERS
        # The same coefficient back at its value (a start value): the reference passes again.
        back = simulate(built["builds"][build], reference,
                        {CHANGED: getattr(DEFAULT_COEFFICIENTS, CHANGED)})
        assert max(deviations(back, want).values()) <= 1.0
