"""scripts/compare_outputs.py: provenance is masked, any result difference is found."""

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "compare_outputs.py"

REPORT = """# Report
| Tab. 1 | average RMSE | 4.81e-05 | {rmse} | holds |
- plant FMU: `build/fmus/P.fmu`, GUID `{guid}`, SHA-256 `{sha}...`
- git commit: `{commit}`
"""


def _write(folder, rmse="5.08e-05", guid="{b44cbc6e-0b41-5d2d-894b-4128b55b2428}",
           sha="5a394f3d3549e90b", commit="ea0fff04993d", csv="time,z\n0,0\n0.005,1e-6\n"):
    (folder / "impulse").mkdir(parents=True)
    (folder / "report.md").write_text(REPORT.format(rmse=rmse, guid=guid, sha=sha,
                                                    commit=commit))
    metrics = {"proposed": {"rmse": float(rmse)},
               "provenance": {"git": {"commit": commit, "dirty": False},
                              "fmus": {"plant": {"guid": guid, "sha256": sha * 4}}}}
    (folder / "impulse" / "metrics.json").write_text(json.dumps(metrics))
    (folder / "impulse" / "proposed.csv").write_text(csv)
    return folder


def _compare(a, b):
    return subprocess.run([sys.executable, str(SCRIPT), str(a), str(b)], capture_output=True,
                          text=True)


def test_other_commits_guids_and_digests_are_the_same_results(tmp_path):
    a = _write(tmp_path / "a")
    b = _write(tmp_path / "b", guid="{00000000-1111-2222-3333-444444444444}",
               sha="0123456789abcdef", commit="1234567890ab")
    proc = _compare(a, b)
    assert proc.returncode == 0, proc.stdout
    assert "3 files compared" in proc.stdout and "0 differ" in proc.stdout


def test_a_changed_result_in_a_report_metrics_or_csv_is_found(tmp_path):
    a = _write(tmp_path / "a")
    for name, changed in (("rmse", {"rmse": "5.09e-05"}),
                          ("csv", {"csv": "time,z\n0,0\n0.005,2e-6\n"})):
        b = _write(tmp_path / name, **changed)
        proc = _compare(a, b)
        assert proc.returncode == 1, proc.stdout
        differing = {line.split()[1] for line in proc.stdout.splitlines()
                     if line.startswith("differs:")}
        expected = ({"report.md", "impulse/metrics.json"} if name == "rmse"
                    else {"impulse/proposed.csv"})
        assert differing == expected, proc.stdout


def test_a_missing_file_is_a_difference(tmp_path):
    a = _write(tmp_path / "a")
    b = _write(tmp_path / "b")
    (b / "impulse" / "proposed.csv").unlink()
    proc = _compare(a, b)
    assert proc.returncode == 1 and "only in" in proc.stdout


def test_a_study_s_run_ids_are_provenance_its_metrics_are_not(tmp_path):
    # The ids of the real per-run table's writer, from two "builds" of the FMUs.
    from cosim.studies.runs import COLUMNS, write_runs
    a, b = _write(tmp_path / "a"), _write(tmp_path / "b")

    def runs(folder, run_id, rmse):
        row = {c: None for c in COLUMNS}
        row.update(run_id=run_id, cell=0, method="proposed", seed=1, status="ok", rmse=rmse)
        (folder / "studies" / "s").mkdir(parents=True)
        write_runs(folder / "studies" / "s", [row])

    runs(a, "3f2a", 5e-5)
    runs(b, "9c1e", 5e-5)
    proc = _compare(a, b)
    assert proc.returncode == 0 and "4 files compared" in proc.stdout, proc.stdout
    c = _write(tmp_path / "c")
    runs(c, "3f2a", 6e-5)
    proc = _compare(a, c)
    assert proc.returncode == 1 and "differs: studies/s/runs.csv" in proc.stdout, proc.stdout


def test_the_command_line_is_provenance(tmp_path):
    # main.sh's commands may change (e.g. an --out the CLI now infers) with the same results.
    a = _write(tmp_path / "a")
    b = _write(tmp_path / "b")
    for folder, command in ((a, "cosim run all --out out --readme README.md"),
                            (b, "cosim run all --readme README.md")):
        report = folder / "report.md"
        report.write_text(report.read_text() + f"- command: `{command}`\n")
        metrics = json.loads((folder / "impulse" / "metrics.json").read_text())
        metrics["provenance"]["command"] = command
        (folder / "impulse" / "metrics.json").write_text(json.dumps(metrics))
    proc = _compare(a, b)
    assert proc.returncode == 0 and "0 differ" in proc.stdout, proc.stdout
