"""The report's provenance, and that it never mixes runs of different settings silently."""

import hashlib
import json
import platform
import shutil
import xml.etree.ElementTree as ET
import zipfile
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from controller_fmu.interpretations import INTERPRETATIONS
from controller_fmu.parameters import DEFAULT_PARAMETERS as CONTROLLER_DEFAULTS
from cosim.report import (README_END, README_START, ReportError, claims_table,
                          interpretations_table, update_readme, write_report)
from cosim.runner import FmuPair, provenance, run_scenario
from cosim.scenarios import SCENARIOS

README = f"# Title\n\nbefore\n\n{README_START}\n| old table |\n{README_END}\n\nafter\n"


def guid_in_zip(path):
    """The GUID as written in the FMU's modelDescription.xml (read without fmpy)."""
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml")).get("guid")


@pytest.fixture(scope="module")
def complete(tmp_path_factory):
    """Every scenario on the in-process cores, default settings, in one folder."""
    out = tmp_path_factory.mktemp("complete")
    for scenario in SCENARIOS.values():
        run_scenario(scenario, out, "inprocess", figures=False)
    return out


def test_metrics_json_records_what_produced_it(fmus, tmp_path):
    overrides = {"plant": {"impulse": 0.5}, "controller": {"dV_threshold": -1e5}}
    with FmuPair(fmus["PneumaticIsolationTable"], fmus["MultirateMPCController"]) as pair:
        run_scenario(SCENARIOS["impulse"], tmp_path, "fmu", pair, seed=7, overrides=overrides,
                     figures=False, command="cosim run impulse --seed 7")
    p = json.loads((tmp_path / "impulse" / "metrics.json").read_text())["provenance"]
    assert p["scenario"] == "impulse" and p["engine"] == "fmu" and p["seed"] == 7
    assert p["run_seeds"] == [8]                          # run k uses seed + k, one run
    assert p["build"] == "python"
    assert p["overrides"] == overrides and p["not_applicable"] == []
    assert p["command"] == "cosim run impulse --seed 7"
    for role, model in (("plant", "PneumaticIsolationTable"),
                        ("controller", "MultirateMPCController")):
        path = Path(fmus[model])
        assert p["fmus"][role]["guid"] == guid_in_zip(path)
        assert p["fmus"][role]["model_name"] == model
        assert p["fmus"][role]["build"] == "python"          # needsExecutionTool="true"
        assert p["fmus"][role]["path"] == str(path.resolve())
        assert p["fmus"][role]["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert p["versions"]["python"] == platform.python_version()
    assert p["versions"]["numpy"] == np.__version__
    for name in ("scipy", "control", "fmpy", "pythonfmu"):
        assert p["versions"][name] == metadata.version(name)
    assert len(p["git"]["commit"]) == 40
    # Every parameter of every case: the scenario's own, the override, the FMU's defaults.
    case = next(c for c in SCENARIOS["impulse"].cases if c.key == "conventional")
    recorded = p["cases"]["conventional"]
    assert recorded["plant"]["impulse"] == 0.5
    assert recorded["controller"]["dV_threshold"] == -1e5
    assert recorded["controller"]["method"] == case.controller["method"] == 1
    assert recorded["controller"]["q[1]"] == pytest.approx(case.controller["q[1]"])
    assert set(recorded["controller"]) >= set(CONTROLLER_DEFAULTS)
    report = write_report(tmp_path).read_text()
    section = report.split("## Fig. 13: `impulse`", 1)[1]
    for text in ("Provenance:", "base seed 7", "plant.impulse=0.5",
                 "controller.dV_threshold=-100000.0", guid_in_zip(fmus["MultirateMPCController"]),
                 str(Path(fmus["PneumaticIsolationTable"]).resolve()),
                 f"numpy {np.__version__}", "`cosim run impulse --seed 7`", "pythonfmu build"):
        assert text in section, text


def test_every_run_seed_of_a_repeated_scenario_is_recorded():
    p = provenance(SCENARIOS["experiment"], "inprocess", None, 100, {})
    assert p["run_seeds"] == list(range(101, 111))
    assert p["fmus"] == "inprocess"
    p = provenance(SCENARIOS["pulse"], "inprocess", None, 0, {"controller": {"kalman": True}})
    assert p["not_applicable"] == ["controller.kalman"]
    assert all(case["controller"] is None for case in p["cases"].values())


def test_readme_refreshes_only_from_a_complete_consistent_set(complete, tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(README)
    update_readme(readme, complete)
    text = readme.read_text()
    assert text.startswith("# Title\n\nbefore\n\n") and text.endswith("\n\nafter\n")
    table = text.split(README_START + "\n", 1)[1].split("\n" + README_END, 1)[0]
    assert table == claims_table(complete)
    rows = [line for line in table.splitlines()[2:]]
    n_claims = sum(len(json.loads((complete / n / "metrics.json").read_text())["claims"])
                   for n in SCENARIOS)
    assert len(rows) == n_claims + 1                      # + the impulse/single-rate cross claim
    assert "settings of the run" not in table

    # One scenario only: refused, README untouched.
    single = tmp_path / "single"
    shutil.copytree(complete / "impulse", single / "impulse")
    readme.write_text(README)
    with pytest.raises(ReportError, match="lacks the scenario"):
        update_readme(readme, single)
    assert readme.read_text() == README

    # The same set with one scenario re-run at another seed: refused, README untouched.
    mixed = tmp_path / "mixed"
    shutil.copytree(complete, mixed)
    run_scenario(SCENARIOS["kalman"], mixed, "inprocess", seed=100, figures=False)
    with pytest.raises(ReportError, match="different settings"):
        update_readme(readme, mixed)
    assert readme.read_text() == README


def test_a_report_of_mixed_settings_says_so(complete, tmp_path):
    out = tmp_path / "out"
    for name in ("pulse", "single-rate"):
        shutil.copytree(complete / name, out / name)
    run_scenario(SCENARIOS["impulse"], out, "inprocess", seed=100, figures=False)
    report = write_report(out).read_text()
    head = report.split("## Claims", 1)[0]
    assert "Warning: this folder mixes runs of different settings" in head
    assert "`impulse`: engine inprocess, base seed 100" in head
    assert "`pulse`: engine inprocess, base seed 0" in head
    table = report.split("## Claims", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in table.splitlines() if line.startswith("| ")][1:]
    assert rows and all(line.rstrip(" |").endswith(("seed 0, inprocess", "seed 100, inprocess"))
                        for line in rows)
    impulse_rows = [r for r in rows if "impulse: seed 100" in r]
    assert len(impulse_rows) == len(json.loads((out / "impulse" / "metrics.json").read_text())
                                    ["claims"]) + 1
    # The claim that combines impulse and single-rate is not evaluated across settings.
    cross = next(r for r in rows if r.startswith("| Sec. 5.2 |"))
    assert "not evaluated" in cross and "(reported)" in cross

    # The same folder with consistent settings: no warning, no settings column.
    run_scenario(SCENARIOS["impulse"], out, "inprocess", seed=0, figures=False)
    report = write_report(out).read_text()
    assert "Warning" not in report and "settings of the run" not in report
    cross = next(r for r in report.splitlines() if r.startswith("| Sec. 5.2 |"))
    assert "not evaluated" not in cross


def test_interpretations_section_names_the_values_the_runs_used(tmp_path):
    default, changed = tmp_path / "default", tmp_path / "changed"
    run_scenario(SCENARIOS["impulse"], default, "inprocess", figures=False)
    run_scenario(SCENARIOS["impulse"], changed, "inprocess", figures=False,
                 overrides={"controller": {"step4_range": 2}})
    for folder, step4 in ((default, CONTROLLER_DEFAULTS["step4_range"]), (changed, 2)):
        report = write_report(folder).read_text()
        section = report.split("## Interpretations the paper leaves open", 1)[1].split("\n## ")[0]
        rows = {line.split(" | ")[0].strip("| `"): line.split(" | ")
                for line in section.splitlines() if line.startswith("| `")}
        assert set(rows) == set(INTERPRETATIONS)
        for name, (question, meanings) in INTERPRETATIONS.items():
            value = step4 if name == "step4_range" else CONTROLLER_DEFAULTS[name]
            cells = rows[name]
            assert cells[1] == question
            assert cells[2] == str(value)
            assert cells[3] == meanings[value].replace("|", "\\|")
    # Scenarios that used different values: each value with the cases that used it.
    metrics = {name: json.loads((folder / "impulse" / "metrics.json").read_text())
               for name, folder in (("a", default), ("b", changed))}
    table = interpretations_table(metrics)
    step4_rows = [line for line in table.splitlines() if line.startswith("| `step4_range`")]
    assert len(step4_rows) == 2
    assert "2 (b/proposed, b/conventional, b/exact)" in table


def test_robustness_cells_are_named_by_what_they_vary_from_the_base():
    from cosim.report import _cell_labels
    summary = {"subgrids": [
        {"parameters": ["controller.dV_threshold"], "cells": [0, 1],
         "fixed": {"plant.L": 0.02, "controller.kalman": True}},
        {"parameters": ["plant.L"], "cells": [1, 2],
         "fixed": {"controller.dV_threshold": -1.5e5, "controller.kalman": True}}]}
    label = _cell_labels(summary)
    base = {"controller.dV_threshold": -1.5e5, "plant.L": 0.02, "controller.kalman": True}
    assert label({"cell": 1, "params": base}) == "the base settings"
    assert label({"cell": 0, "params": {**base, "controller.dV_threshold": -1e6}}) == \
        "controller.dV_threshold = -1e+06"
    assert label({"cell": 2, "params": {**base, "plant.L": 0.03}}) == "plant.L = 0.03"
    # Without sub-grids every parameter is named.
    assert _cell_labels({})({"cell": 0, "params": {"plant.L": 0.03}}) == "plant.L = 0.03"
