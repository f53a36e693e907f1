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
from cosim.host.fmus import FmuPair
from cosim.paper.runner import provenance, run_scenario
from cosim.paper.scenarios import SCENARIOS
from cosim.report import (README_END, README_START, ReportError, claims_table, update_readme,
                          write_report)
from cosim.report.interpretations import interpretations_table
from helpers import CONTROLLER, PLANT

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
    with FmuPair(fmus[PLANT], fmus[CONTROLLER]) as pair:
        run_scenario(SCENARIOS["impulse"], tmp_path, "fmu", pair, seed=7, overrides=overrides,
                     figures=False, command="cosim run impulse --seed 7")
    p = json.loads((tmp_path / "impulse" / "metrics.json").read_text())["provenance"]
    assert p["scenario"] == "impulse" and p["engine"] == "fmu" and p["seed"] == 7
    assert p["run_seeds"] == [8]                          # run k uses seed + k, one run
    assert p["build"] == "python"
    assert p["overrides"] == overrides and p["not_applicable"] == []
    assert p["command"] == "cosim run impulse --seed 7"
    for role, model in (("plant", PLANT),
                        ("controller", CONTROLLER)):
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
                 "controller.dV_threshold=-100000.0", guid_in_zip(fmus[CONTROLLER]),
                 str(Path(fmus[PLANT]).resolve()),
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
    from cosim.report.text import cell_labels as _cell_labels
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


# --- the nonlinear plant's section ----------------------------------------------------------

def _claim(ref, text, measured, holds):
    return {"ref": ref, "claim": text, "paper": "-", "measured": measured, "holds": holds}


def _provenance(plant_model, seed=0):
    return {"engine": "inprocess", "seed": seed, "overrides": {}, "fmus": "inprocess",
            "plant_model": plant_model, "run_seeds": [seed + 1], "versions": {}, "git": None}


def _write_metrics(folder, plant_model, impulse_claims, seed=0):
    """Synthetic ``metrics.json`` of the impulse (closed loop) and pulse (open loop) scenarios."""
    pulse = {"claims": [_claim("Sec. 6.3", "open-loop pulse claim", "3.2e-05 m", True)],
             "provenance": _provenance(plant_model, seed)}
    for key in ("pulse_5ms", "pulse_20ms"):
        pulse[key] = {"peak": 7e-5, "final": 3.2e-5, "analytic_steady_state": 3.2e-5}
    for name, m in (("impulse", {"claims": impulse_claims,
                                 "provenance": _provenance(plant_model, seed)}),
                    ("pulse", pulse)):
        (folder / name).mkdir(parents=True, exist_ok=True)
        (folder / name / "metrics.json").write_text(json.dumps(m))


SURVIVES = "the proposed method converges faster"
FLIPS = "proposed method better than conventional: smaller RMSE"


def _two_plants(out, nonlinear_model="nonlinear", nonlinear_seed=0):
    _write_metrics(out, "linear", [_claim("Fig. 13", FLIPS, "1.4e-05 vs 4.3e-05 m", True),
                                   _claim("Fig. 13", SURVIVES, "0.36 vs 0.54 s", True)])
    _write_metrics(out / "nonlinear", nonlinear_model,
                   [_claim("Fig. 13", FLIPS, "6.1e-05 vs 5.2e-05 m", False),
                    _claim("Fig. 13", SURVIVES, "0.35 vs 0.73 s", True)], seed=nonlinear_seed)


def _section(report):
    return report.split("## Nonlinear plant", 1)[1].split("\n## ", 1)[0]


def test_nonlinear_section_sets_both_plants_side_by_side(tmp_path):
    out = tmp_path / "out"
    _two_plants(out)
    section = _section(write_report(out).read_text())
    lost = section.split("**Where the paper's conclusions do not survive the nonlinear "
                         "plant:**", 1)[1].split("###", 1)[0]
    assert f"Fig. 13 (impulse): {FLIPS}: linear plant 1.4e-05 vs 4.3e-05 m (holds), nonlinear " \
           f"plant 6.1e-05 vs 5.2e-05 m (does not hold)." in lost
    assert SURVIVES not in lost
    rows = {line.split(" | ")[2]: line.split(" | ") for line in section.splitlines()
            if line.startswith("| impulse |")}
    assert set(rows) == {FLIPS, SURVIVES}                 # the open-loop pulse is not a row
    assert rows[FLIPS][3:] == ["1.4e-05 vs 4.3e-05 m", "holds", "6.1e-05 vs 5.2e-05 m",
                               "does not hold", "**does not survive** |"]
    assert rows[SURVIVES][-1] == "same verdict |"
    assert "open-loop pulse claim" not in section
    # The missing pieces: a line each saying how to make them.
    assert f"python scripts/compare_plants.py --out {out / 'nonlinear' / 'large_signals'}" \
        in section
    assert "No study of both plants yet: `cosim sweep studies/nonlinear.toml`" in section
    assert "was run with other settings" not in section
    # The nonlinear folder's own report has no section about a sub-folder of its own.
    assert "## Nonlinear plant" not in write_report(out / "nonlinear").read_text()


def test_nonlinear_section_only_with_nonlinear_results(tmp_path):
    out = tmp_path / "out"
    _write_metrics(out, "linear", [_claim("Fig. 13", FLIPS, "1.4e-05 vs 4.3e-05 m", True)])
    assert "## Nonlinear plant" not in write_report(out).read_text()
    # A nonlinear folder with the large-signal comparison only: still no scenario results.
    (out / "nonlinear" / "large_signals").mkdir(parents=True)
    (out / "nonlinear" / "large_signals" / "departure.json").write_text("{}")
    assert "## Nonlinear plant" not in write_report(out).read_text()


def test_nonlinear_section_says_when_every_claim_survives_and_flags_settings(tmp_path):
    out = tmp_path / "out"
    _write_metrics(out, "linear", [_claim("Fig. 13", SURVIVES, "0.36 vs 0.54 s", True)])
    _write_metrics(out / "nonlinear", "linear",
                   [_claim("Fig. 13", SURVIVES, "0.35 vs 0.73 s", True)], seed=5)
    section = _section(write_report(out).read_text())
    assert "Every closed-loop claim that holds on the linear plant also holds on the " \
           "nonlinear plant." in section
    assert "do not survive" not in section
    assert "`nonlinear/impulse` was not run on the nonlinear plant (its provenance records " \
           "linear)" in section
    assert "`impulse` was run with other settings on the two plants" in section
    assert "base seed 5" in section


DEPARTURE = {"format": 1,
             "settings": {"T_plant": 0.005, "stop_time": 3.0, "P0": 138454.0, "tau_v": 0.002},
             "cases": {
                 "pulse_5ms": {"label": "G+ for 5 ms", "peak_linear": 6.878e-5,
                               "peak_nonlinear": 6.857e-5, "departure": 0.042,
                               "final_linear": 3.163e-5, "final_nonlinear": 3.1633e-5,
                               "final_relative_difference": 8.8e-5,
                               "pressure_peak_linear": 0.0071, "pressure_peak_nonlinear": 0.0057,
                               "air": {"linear": 1.35e-6, "nonlinear": 1.35e-6},
                               "against_lagged": {"L": 0.022, "departure": 0.0048}},
                 "ball_impulse": {"label": "ball impulse", "peak_linear": 2.79e-3,
                                  "peak_nonlinear": 2.789e-3, "departure": 6.9e-4,
                                  "final_linear": -7.9e-7, "final_nonlinear": -7.9e-7,
                                  "final_relative_difference": None,
                                  "pressure_peak_linear": 0.0097,
                                  "pressure_peak_nonlinear": 0.0098}}}


def _paired(mean, low, high, n=20):
    return {"n": n, "mean": mean, "ci_low": low, "ci_high": high, "sd": 1.0,
            "interval": "paired student t", "note": ""}


def _study_cell(index, plant, noise, rmse):
    share = {"n": 20, "mean": 1.0, "ci_low": 0.84, "ci_high": 1.0, "count": 20}
    return {"cell": index, "params": {"plant": plant, "plant.sensor_noise": noise},
            "failed": 0,
            "methods": {m: {"metrics": {"settles": share}} for m in ("proposed", "conventional")},
            "difference": {"rmse": _paired(*rmse),
                           "settles": {"n": 20, "mean": 0.0, "ci_low": -0.16, "ci_high": 0.16,
                                       "sd": 0.0}}}


def test_nonlinear_section_renders_large_signals_and_the_plant_study(tmp_path):
    out = tmp_path / "out"
    _two_plants(out)
    folder = out / "nonlinear" / "large_signals"
    folder.mkdir(parents=True)
    (folder / "departure.json").write_text(json.dumps(DEPARTURE))
    (folder / "large_signals.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    cells = [_study_cell(0, "linear", False, (-30e-6, -35e-6, -25e-6)),
             _study_cell(1, "linear", True, (-20e-6, -25e-6, -15e-6)),
             _study_cell(2, "nonlinear", False, (-2e-6, -5e-6, 1e-6)),
             _study_cell(3, "nonlinear", True, (9e-6, 5e-6, 13e-6))]
    summary = {"format": 1, "cells": cells, "runs": {"total": 320, "ok": 320, "failed": 0},
               "subgrids": [{"parameters": ["plant", "plant.sensor_noise"], "fixed": {},
                             "cells": [0, 1, 2, 3], "product": True, "figure": None}],
               "study": {"name": "nonlinear", "scenario": "experiment",
                         "parameters": ["plant", "plant.sensor_noise"],
                         "seeds": {"count": 20, "first": 1, "last": 20}, "engine": "fmu",
                         "confidence": 0.95}}
    (out / "studies" / "nonlinear").mkdir(parents=True)
    (out / "studies" / "nonlinear" / "summary.json").write_text(json.dumps(summary))
    section = _section(write_report(out).read_text())

    table = {line.split(" | ")[0].lstrip("| "): line.split(" | ") for line in
             section.split("### Large signals", 1)[1].splitlines() if line.startswith("| G+")
             or line.startswith("| ball")}
    assert table["G+ for 5 ms"][1:5] == ["0.06878 / 0.06857", "4.2 %", "0.48 %",
                                        "0.03163 / 0.03163"]
    assert table["G+ for 5 ms"][5] == "+0.0088 %"
    assert table["ball impulse"][3] == "(no valve)"
    assert table["ball impulse"][5] == "both back at rest"
    assert "P0 = 138454 Pa" in section and "tau_v = 2 ms" in section
    assert "![large signals](nonlinear/large_signals/large_signals.png)" in section

    sentences = [line for line in section.split("### Study `nonlinear`", 1)[1].splitlines()
                 if line.startswith("- ")]
    assert sentences == [
        "- Linear plant, sensor noise off: the proposed method beats the conventional one "
        "(Tab. 1 holds); RMSE proposed - conventional -30 [-35, -25] um (95% interval, 20 "
        "paired seeds); Tab. 2 (settle share): no difference.",
        "- Linear plant, sensor noise on: the proposed method beats the conventional one "
        "(Tab. 1 holds); RMSE proposed - conventional -20 [-25, -15] um (95% interval, 20 "
        "paired seeds); Tab. 2 (settle share): no difference.",
        "- Nonlinear plant, sensor noise off: the proposed method does not beat the "
        "conventional one beyond chance (the interval holds 0); RMSE proposed - conventional "
        "-2 [-5, 1] um (95% interval, 20 paired seeds); Tab. 2 (settle share): no difference.",
        "- Nonlinear plant, sensor noise on: the proposed method **loses to the conventional "
        "one (Tab. 1 flips)**; RMSE proposed - conventional +9 [5, 13] um (95% interval, 20 "
        "paired seeds); Tab. 2 (settle share): no difference."]
    lost = section.split("do not survive the nonlinear plant:**", 1)[1].split("###", 1)[0]
    assert "Tab. 1 (smaller RMSE) in the study `nonlinear` (experiment), sensor noise on: holds " \
           "on the linear plant, **flips** on the nonlinear plant." in lost
    assert "Tab. 1 (smaller RMSE) in the study `nonlinear` (experiment), sensor noise off: " \
           "holds on the linear plant, not resolved on the nonlinear plant." in lost


def test_plant_study_sentences_name_only_the_parameters_a_plant_has():
    # A tau_v axis: every cell carries plant.tau_v, which the linear plant does not have.
    from cosim.report.nonlinear import _study_sentences
    cells = [_study_cell(0, "linear", True, (-20e-6, -25e-6, -15e-6)),
             _study_cell(1, "nonlinear", True, (-9e-6, -13e-6, -5e-6)),
             _study_cell(2, "nonlinear", True, (9e-6, 5e-6, 13e-6))]
    for cell, tau in zip(cells, (0.002, 0.002, 0.0)):
        cell["params"]["plant.tau_v"] = tau
    lines, lost = _study_sentences({"cells": cells, "study": {"confidence": 0.95}})
    assert lines[0].startswith("- Linear plant, sensor noise on: the proposed method beats")
    assert "(plant.tau_v = 0.002): the proposed method still beats" in lines[1]
    assert "(plant.tau_v = 0): the proposed method **loses" in lines[2]
    # Each nonlinear cell is judged against the linear cell of the same shared settings.
    assert lost == ["Tab. 1 (smaller RMSE) in the study `nonlinear`, sensor noise on, "
                    "plant.tau_v = 0: holds on the linear plant, **flips** on the nonlinear "
                    "plant."]


def test_a_robustness_study_shows_its_nonlinear_cells_and_their_linear_counterparts():
    # Cells carry every varied parameter; only departures from the base are named, and a
    # linear cell of another sub-grid (b_u mismatch) is no counterpart of a nonlinear cell.
    from cosim.report.nonlinear import _study_sentences
    cells = [_study_cell(0, "linear", True, (-80e-6, -100e-6, -60e-6)),
             _study_cell(1, "linear", True, (9e-6, 5e-6, 13e-6)),
             _study_cell(2, "nonlinear", True, (10e-6, 8e-6, 12e-6)),
             _study_cell(3, "nonlinear", True, (-26e-6, -48e-6, -4e-6))]
    for cell, b_u, tau in zip(cells, (2.7e9, 3.2e9, 2.7e9, 2.7e9), (0.002, 0.002, 0.002, 0.0)):
        cell["params"].update({"plant.b_u": b_u, "plant.tau_v": tau,
                               "controller.dV_threshold": -1.5e5})
    fixed = {"plant.b_u": 2.7e9, "plant.tau_v": 0.002, "controller.dV_threshold": -1.5e5}
    summary = {"cells": cells, "study": {"confidence": 0.95, "scenario": "experiment"},
               "subgrids": [{"parameters": ["plant.b_u"], "fixed": fixed},
                            {"parameters": ["plant", "plant.tau_v"], "fixed": fixed}]}
    lines, lost = _study_sentences(summary, "robustness_reduced")
    assert len(lines) == 3                              # cell 1 (b_u mismatch) left out
    assert lines[0].startswith("- Linear plant, sensor noise on: the proposed method beats")
    assert lines[1].startswith("- Nonlinear plant, sensor noise on: the proposed method "
                               "**loses")
    assert lines[2].startswith("- Nonlinear plant, sensor noise on (plant.tau_v = 0): the "
                               "proposed method still beats")
    assert lost == ["Tab. 1 (smaller RMSE) in the study `robustness_reduced` (experiment), "
                    "sensor noise on: holds on the linear plant, **flips** on the nonlinear "
                    "plant."]


def test_nonlinear_section_survives_unreadable_pieces(tmp_path):
    out = tmp_path / "out"
    _two_plants(out)
    folder = out / "nonlinear" / "large_signals"
    folder.mkdir(parents=True)
    (folder / "departure.json").write_text("{not json")
    (out / "studies" / "nonlinear").mkdir(parents=True)
    (out / "studies" / "nonlinear" / "summary.json").write_text(json.dumps({"cells": []}))
    section = _section(write_report(out).read_text())
    assert "`nonlinear/large_signals/departure.json` cannot be read (JSONDecodeError" in section
    assert "`studies/nonlinear/summary.json` cannot be read (KeyError" in section
    assert "**does not survive**" in section                # the claims are still compared


# -- the README's figure --------------------------------------------------------------------

def png_chunks(path):
    """The chunk types of a PNG file, in order."""
    data, i, kinds = Path(path).read_bytes(), 8, []
    while i < len(data):
        n = int.from_bytes(data[i:i + 4], "big")
        kinds.append(data[i + 4:i + 8].decode("ascii"))
        i += 12 + n
    return kinds


def pixels_differing(a, b, level=0.1):
    """The share of pixels of two PNGs of one size whose channels differ by more than ``level``."""
    import matplotlib.image as mpimg
    x, y = mpimg.imread(a), mpimg.imread(b)
    assert x.shape == y.shape, (x.shape, y.shape)
    return float((np.abs(x - y).max(axis=2) > level).mean())


#: At most this share of the README figure's pixels may differ from a fresh redraw (a few
#: anti-aliased pixels of another matplotlib); moving one law's z by 0.1 um moves 0.1 %.
FIGURE_TOLERANCE = 1e-4


@pytest.fixture(scope="module")
def impulse_out(tmp_path_factory):
    """A fresh impulse scenario with its figures, default settings, on the in-process cores."""
    out = tmp_path_factory.mktemp("impulse")
    run_scenario(SCENARIOS["impulse"], out, "inprocess")
    return out


def test_the_readme_figure_is_the_scenarios_fig13_drawn_from_its_csv(impulse_out, tmp_path):
    from cosim.paper.figures import impulse_response, save_figure
    from cosim.report.readme import README_LAWS, figure_runs, update_figure
    # Every law, read back from the CSVs: the scenario's own Fig. 13, to the byte.
    runs = figure_runs(impulse_out, [c.key for c in SCENARIOS["impulse"].cases])
    drawn = save_figure(impulse_response(runs), tmp_path, "all.png")
    assert drawn.read_bytes() == (impulse_out / "impulse" / "fig13_impulse.png").read_bytes()
    # The README's: the proposed and the conventional law, beside the README, the same bytes
    # on every drawing, no metadata (time, software) in the file.
    assert README_LAWS == ("proposed", "conventional")
    first = update_figure(tmp_path / "README.md", impulse_out)
    assert first == tmp_path / "docs" / "figures" / "fig13_impulse.png"
    again = update_figure(tmp_path / "README.md", impulse_out).read_bytes()
    assert again == first.read_bytes() != drawn.read_bytes()
    assert set(png_chunks(first)) <= {"IHDR", "pHYs", "IDAT", "IEND"}, png_chunks(first)
    # Without the scenario's CSVs: refused, with the missing file named.
    shutil.copytree(impulse_out, tmp_path / "partial")
    (tmp_path / "partial" / "impulse" / "conventional.csv").unlink()
    with pytest.raises(ReportError, match="conventional.csv"):
        update_figure(tmp_path / "README.md", tmp_path / "partial")


def test_the_tracked_readme_figure_is_current(impulse_out, tmp_path):
    """docs/figures/fig13_impulse.png against a redraw from a fresh impulse run.

    Compared as pixels, not bytes: the same image can be encoded differently by
    another matplotlib or zlib. Refresh it with ``cosim run all --readme README.md``.
    """
    from cosim.layout import README_FIGURE
    from cosim.paper.runner import read_csv, write_csv
    from cosim.report.readme import update_figure
    tracked = Path(__file__).resolve().parents[1] / README_FIGURE
    fresh = update_figure(tmp_path / "fresh" / "README.md", impulse_out)
    assert pixels_differing(tracked, fresh) <= FIGURE_TOLERANCE
    # The comparison sees a small change: the proposed law's z 0.1 um higher.
    moved = tmp_path / "moved"
    shutil.copytree(impulse_out, moved)
    data = read_csv(moved / "impulse" / "proposed.csv")
    write_csv(moved / "impulse" / "proposed.csv", {**data, "z": data["z"] + 1e-7})
    changed = update_figure(tmp_path / "changed" / "README.md", moved)
    assert pixels_differing(tracked, changed) > 5 * FIGURE_TOLERANCE


def test_the_report_is_its_sections_in_the_order_given(complete):
    from cosim.report import claims, scenarios, title
    from cosim.report.document import SECTIONS, render
    # Each section present once, in SECTIONS' order, one empty line apart; the absent ones
    # (no study, lottery, nonlinear or settling results here) leave nothing.
    texts = [s(complete, None) for s in SECTIONS]
    assert [t is None for t in texts] == [False, False, False, True, True, True, True, True,
                                          False]
    report = render(complete)
    assert report == "\n".join(f"{t}\n" for t in texts if t is not None)
    assert write_report(complete).read_text() == report
    assert [line for line in report.splitlines() if line.startswith("## ")][:2] == [
        "## Claims", "## Interpretations the paper leaves open"]
    # Another order is another report: the order is the list's.
    turned = render(complete, (scenarios.section, claims.section, title.section))
    headings = [line for line in turned.splitlines() if line.startswith(("# ", "## "))]
    assert headings[-2:] == ["## Claims", "# Reproduction report"]
    first = next(iter(SCENARIOS.values()))
    assert headings[0] == f"## {first.paper}: `{first.name}`"
    assert len(headings) == len(SCENARIOS) + 2
