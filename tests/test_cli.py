"""The command line as a user meets it: installed commands, Ctrl-C, one-line errors, clean-up.

Every test runs the real command (``.venv/bin/cosim`` or ``python -m cosim``)
in a subprocess, on FMUs built for the test session, with ``TMPDIR`` set to a
fresh folder so that the FMUs' extraction folders can be counted.
"""

import hashlib
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cosim.cli import variant_folder
from cosim.paper.scenarios import SCENARIOS
from helpers import CONTROLLER, NONLINEAR, PLANT

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent          # the virtualenv the tests run in
TRACEBACK = "Traceback"


@pytest.fixture()
def env(tmp_path):
    """Environment of a user who has not activated the virtualenv, with a private TMPDIR."""
    tmp = tmp_path / "tmpdir"
    tmp.mkdir()
    base = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    base["PATH"] = os.pathsep.join(p for p in os.environ.get("PATH", "").split(os.pathsep)
                                   if Path(p).resolve() != BIN.resolve()) or "/usr/bin:/bin"
    base["TMPDIR"] = str(tmp)
    return base


def fmu_args(fmus):
    return ["--plant-fmu", str(fmus[PLANT]),
            "--controller-fmu", str(fmus[CONTROLLER])]


def cosim(args, env, cwd, timeout=300):
    return subprocess.run([str(BIN / "cosim"), *args], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=timeout)


def snapshot(folder):
    """``{relative path: sha256}`` of every file under ``folder``."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(Path(folder).rglob("*")) if p.is_file()}


def leftovers(folder):
    """Half-written results (``.NAME.partial``, ``.NAME.old``) anywhere under ``folder``."""
    return [str(p) for p in Path(folder).rglob(".*") if p.name.endswith((".partial", ".old"))]


def assert_one_line_error(proc, *words):
    assert proc.returncode not in (0, 130), (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("cosim: ") and TRACEBACK not in proc.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


# -- the installed commands --------------------------------------------------------------------

def _usage_commands():
    """The commands of docs/usage.md's "The commands" (its indented code lines)."""
    text = (REPO / "docs" / "usage.md").read_text(encoding="utf-8")
    section = text.split("\n## The commands\n", 1)[1].split("\n## ", 1)[0]
    return [line.strip().split("  #")[0].strip() for line in section.splitlines()
            if line.startswith("    ") and line.strip()]


def test_usage_says_how_to_reach_the_commands():
    commands = _usage_commands()
    assert "source .venv/bin/activate" in commands
    programs = {shlex.split(c)[0] for c in commands if c != "source .venv/bin/activate"}
    assert programs == {"cosim", "fmpy"}
    for program in programs:                 # installed by ./scripts/main.sh into .venv/bin
        assert (BIN / program).is_file() and os.access(BIN / program, os.X_OK), program


@pytest.mark.slow
def test_every_command_of_usage_works_as_written(fmus, native_fmus, env, tmp_path):
    # docs/usage.md's commands, run in a fresh folder with the virtualenv's bin first on PATH
    # (what `source .venv/bin/activate` does); build/fmus/ is this session's build.
    work = tmp_path / "clone"
    (work / "build").mkdir(parents=True)
    shutil.copytree(Path(fmus[PLANT]).parent, work / "build" / "fmus")
    shutil.copytree(Path(native_fmus[PLANT]).parent,
                    work / "build" / "fmus" / "native")
    (work / "other").mkdir()
    shutil.copy(fmus[PLANT], work / "other" / "Plant.fmu")
    shutil.copy(fmus[CONTROLLER], work / "other" / "Ctrl.fmu")
    active = {**env, "PATH": f"{BIN}{os.pathsep}{env['PATH']}"}
    built = ["--plant-fmu", "build/fmus/PneumaticIsolationTable.fmu",
             "--controller-fmu", "build/fmus/MultirateMPCController.fmu"]
    ran = 0
    for command in _usage_commands():
        if command.startswith("source "):
            continue
        args = shlex.split(command)
        if args[:2] == ["cosim", "run"]:
            # The default FMUs are the repository's build/fmus/: name this clone's copy.
            if "--engine" not in args and "--plant-fmu" not in args:
                args += ([a.replace("fmus/", "fmus/native/") for a in built]
                         if "native" in args else built)
            args.append("--no-figures")
        proc = subprocess.run(args, capture_output=True, text=True, env=active, cwd=work,
                              timeout=300)
        assert proc.returncode == 0, (command, proc.stderr)
        assert TRACEBACK not in proc.stderr, command
        ran += 1
    assert ran >= 8
    assert (work / "table.csv").stat().st_size > 1000          # fmpy simulate wrote it
    assert (work / "results" / "impulse" / "metrics.json").is_file()
    # Its own folder, not out/ (seed100_fmus-...: this clone's FMUs are not the repository's).
    seeded = list((work / "out").glob("seed100*/experiment/metrics.json"))
    assert len(seeded) == 1 and seeded[0].parts[-3].startswith("seed100_fmus-")
    assert json.loads(seeded[0].read_text())["provenance"]["run_seeds"] == list(range(101, 111))
    assert not (work / "out" / "experiment").exists()
    # --fmus native: its own folder too, and its provenance names the native build.
    native = list((work / "out").glob("native*/impulse/metrics.json"))
    assert len(native) == 1 and native[0].parts[-3].startswith("native_fmus-")
    assert json.loads(native[0].read_text())["provenance"]["build"] == "native"


@pytest.mark.slow
def test_console_scripts_run_without_activating_the_virtualenv(fmus, env, tmp_path):
    proc = cosim(["list"], env, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert all(name in proc.stdout for name in SCENARIOS)
    proc = subprocess.run([str(BIN / "fmpy"), "info", str(fmus[CONTROLLER])],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "MultirateMPCController" in proc.stdout
    # python -m cosim keeps working with the virtualenv's interpreter.
    proc = subprocess.run([sys.executable, "-m", "cosim", "list"], capture_output=True,
                          text=True, env=env, cwd=tmp_path, timeout=120)
    assert proc.returncode == 0 and "experiment" in proc.stdout, proc.stderr


# -- Ctrl-C -------------------------------------------------------------------------------------

def _interrupt_when(args, env, cwd, ready, timeout=120):
    """Start ``cosim ARGS``, send SIGINT once ``ready(pid)`` is true.

    Returns (proc, stderr, caught): ``caught`` says whether the process had a
    SIGINT handler (Python's or cosim's) when the signal was sent.
    """
    proc = subprocess.Popen([str(BIN / "cosim"), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=cwd)
    t0 = time.monotonic()
    while not ready(proc.pid) and proc.poll() is None and time.monotonic() - t0 < timeout:
        time.sleep(0.002)
    caught = _catches_sigint(proc.pid)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=timeout)
    return proc, err, caught


def _catches_sigint(pid):
    """Whether process ``pid`` has a handler of SIGINT installed (its SigCgt mask)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    mask = int(re.search(r"^SigCgt:\s*([0-9a-f]+)", status, re.M).group(1), 16)
    return bool(mask & (1 << (signal.SIGINT - 1)))


def _maps(pid, name):
    """Whether a shared object whose path contains ``name`` is mapped into process ``pid``."""
    try:
        return name in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


@pytest.mark.slow
def test_ctrl_c_at_any_moment_is_interrupted_130_and_keeps_the_old_results(fmus, env, tmp_path):
    # From cosim's first line on (cosim/__main__.py), a Ctrl-C is "cosim: interrupted" with
    # status 130 and the old results kept. Earlier, while the interpreter starts, it is
    # Python's: below.
    out = tmp_path / "out"
    args = ["run", "experiment", "--out", str(out), "--no-figures", *fmu_args(fmus)]
    first = cosim(args, env, tmp_path)
    assert first.returncode == 0, first.stderr
    before = snapshot(out)
    assert "experiment/metrics.json" in before and "report.md" in before
    tmp = Path(env["TMPDIR"])
    partial = out / ".experiment.partial"
    moments = {
        # numpy's C extension mapped: cosim.cli's imports are under way (a Ctrl-C there is
        # held until they are done: inside numpy's import it would become an ImportError)
        "while the packages load": lambda pid: _maps(pid, "_multiarray_umath"),
        "while the FMUs are extracted": lambda pid: any(tmp.iterdir()),
        "when the runs start": lambda pid: partial.is_dir(),
        "in the middle of the runs": lambda pid: len(list(partial.glob("*.csv"))) >= 5,
        "in the last runs": lambda pid: len(list(partial.glob("*.csv"))) >= 18,
    }
    for moment, ready in moments.items():
        proc, err, caught = _interrupt_when(args, env, tmp_path, ready)
        assert caught, moment
        assert proc.returncode == 130, (moment, proc.returncode, err)
        assert err == "cosim: interrupted\n", (moment, err)
        assert snapshot(out) == before, moment
        assert leftovers(tmp_path) == [], moment
        assert list(tmp.iterdir()) == [], (moment, list(tmp.iterdir()))


@pytest.mark.slow
def test_ctrl_c_before_python_has_a_handler_ends_the_process_by_sigint(fmus, env, tmp_path):
    # The first milliseconds of the process, before the interpreter installs any handler:
    # SIGINT's default action ends it (a shell reports 128 + 2 = 130, as for the exit
    # status above), silently, with nothing written. Sent as soon as the process exists;
    # tried again if the interpreter was already faster than that.
    out = tmp_path / "out"
    args = ["run", "experiment", "--out", str(out), "--no-figures", *fmu_args(fmus)]
    for _ in range(5):
        proc, err, caught = _interrupt_when(args, env, tmp_path, lambda pid: True)
        if caught is False:
            break
    assert caught is False
    assert proc.returncode == -signal.SIGINT and err == "", (proc.returncode, err)
    assert not out.exists() and leftovers(tmp_path) == []
    assert list(Path(env["TMPDIR"]).iterdir()) == []


# -- one-line errors ----------------------------------------------------------------------------

@pytest.mark.slow
def test_an_fmus_refusal_is_its_own_message_in_one_line(fmus, env, tmp_path):
    proc = cosim(["run", "impulse", "--out", str(tmp_path / "o"), *fmu_args(fmus),
                  "--set", "controller.T_u=-1"], env, tmp_path)
    line = assert_one_line_error(proc, "controller", "fmi2SetReal", "T_u = -1.0 s must be")
    # pythonfmu's wrapping of the exception is gone.
    for internal in ("Fatal py exception", "PyObject_CallMethod", "FmuUsageError", "set_real"):
        assert internal not in line
    assert not (tmp_path / "o" / "impulse").exists()
    assert list(Path(env["TMPDIR"]).iterdir()) == []


@pytest.mark.slow
def test_a_corrupt_fmu_is_one_line(fmus, env, tmp_path):
    good = Path(fmus[PLANT]).read_bytes()
    cases = {"garbage.fmu": b"this is not a zip archive\n",
             "truncated.fmu": good[: len(good) // 2]}
    for name, data in cases.items():
        bad = tmp_path / name
        bad.write_bytes(data)
        proc = cosim(["run", "impulse", "--out", str(tmp_path / "o"), "--plant-fmu", str(bad),
                      "--controller-fmu", str(fmus[CONTROLLER])], env, tmp_path)
        line = assert_one_line_error(proc, str(bad))
        assert "BadZipFile" not in line and "zipfile" not in line
        assert list(Path(env["TMPDIR"]).iterdir()) == [], name


@pytest.mark.slow
def test_swapped_fmus_are_named_in_one_line(fmus, env, tmp_path):
    proc = cosim(["run", "impulse", "--out", str(tmp_path / "o"),
                  "--plant-fmu", str(fmus[CONTROLLER]),
                  "--controller-fmu", str(fmus[PLANT])], env, tmp_path)
    assert_one_line_error(proc, "MultirateMPCController", "cannot be the plant FMU", "swapped")
    assert "KeyError" not in proc.stderr
    assert list(Path(env["TMPDIR"]).iterdir()) == []


@pytest.mark.slow
@pytest.mark.slow
@pytest.mark.parametrize("args, words", [
    (["run", "pulse", "--engine", "inprocess", "--set", "controller.kalman=true"],
     ["controller.kalman", "'pulse' is open loop", "ignored"]),
    (["run", "impulse", "--engine", "inprocess", "--plant-fmu", "x.fmu"],
     ["--plant-fmu", "--engine inprocess"]),
    (["run", "impulse", "--engine", "inprocess", "--controller-fmu", "x.fmu"],
     ["--controller-fmu", "--engine inprocess"]),
    (["run", "impulse", "--engine", "inprocess", "--readme", "README.md"],
     ["--readme", "run all", "single scenario"]),
    (["run", "all", "--engine", "inprocess", "--seed", "100", "--readme", "README.md"],
     ["--readme", "default settings", "'inprocess_seed100'"]),
])
def test_settings_that_would_be_ignored_are_refused(env, tmp_path, args, words):
    proc = cosim([*args, "--out", str(tmp_path / "o")], env, tmp_path)
    assert proc.returncode == 2
    assert_one_line_error(proc, *words)
    assert not (tmp_path / "o").exists()


def test_a_controller_setting_for_all_scenarios_notes_the_open_loop_one(env, tmp_path):
    # Not refused (the closed-loop scenarios use it); pulse's provenance says it did not apply.
    from cosim.cli import _check_applicable, parse_settings
    overrides = parse_settings(["controller.kalman=true"])
    _check_applicable(list(SCENARIOS), overrides)
    from cosim.paper.runner import not_applicable
    assert not_applicable(SCENARIOS["pulse"], overrides) == ["controller.kalman"]
    assert not_applicable(SCENARIOS["impulse"], overrides) == []


@pytest.mark.slow
def test_a_blocked_output_path_is_one_line_and_leaves_nothing(fmus, env, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "impulse").write_text("a file where the results go")
    proc = cosim(["run", "impulse", "--out", str(out), *fmu_args(fmus)], env, tmp_path)
    assert_one_line_error(proc, str(out / "impulse"), "is a file")
    assert sorted(p.name for p in out.iterdir()) == ["impulse"]
    assert (out / "impulse").read_text() == "a file where the results go"
    blocked = tmp_path / "blocked"
    blocked.write_text("x")
    proc = cosim(["run", "pulse", "--out", str(blocked), *fmu_args(fmus)], env, tmp_path)
    assert_one_line_error(proc, str(blocked), "is a file")
    assert leftovers(tmp_path) == []
    assert list(Path(env["TMPDIR"]).iterdir()) == []


@pytest.mark.slow
def test_a_successful_run_leaves_no_extraction_folder(fmus, env, tmp_path):
    proc = cosim(["run", "pulse", "--out", str(tmp_path / "o"), "--no-figures", *fmu_args(fmus)],
                 env, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""                        # no progress bar when stderr is not a terminal
    assert list(Path(env["TMPDIR"]).iterdir()) == []
    assert leftovers(tmp_path) == []


# -- what a command loads ---------------------------------------------------------------------

#: The packages a command loads only where it needs them: the statistics, the figures,
#: the cluster, the FMI library, the solvers (imported at module level, they made every
#: `cosim` start, Dask task and fresh-interpreter test pay seconds).
HEAVY = ("scipy", "matplotlib", "dask", "distributed", "fmpy")


def loaded(args, env=None, cwd=None):
    """The modules a fresh ``python -X importtime ARGS`` imported, and the process.

    Read from the interpreter's own record of every import (stderr), so a
    module imported and dropped again, or by a child process, counts as well.
    """
    proc = subprocess.run([sys.executable, "-X", "importtime", *args], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=300)
    names = {line.rsplit("|", 1)[1].strip() for line in proc.stderr.splitlines()
             if line.startswith("import time:") and line.count("|") == 2}
    return names, proc


def of(names, packages):
    return sorted(n for n in names if n.split(".")[0] in packages or n in packages)


@pytest.mark.slow
def test_importing_the_command_line_loads_no_heavy_package():
    code = ("import sys, cosim.cli; "
            "print(' '.join(sorted(m for m in sys.modules)))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    modules = set(proc.stdout.split())
    assert "cosim.cli" in modules and "cosim.paper.scenarios" in modules
    assert of(modules, HEAVY + ("scipy.stats", "cosim.report")) == []
    # The exception classes main() catches are the ones their modules raise.
    code = ("import cosim.cli as c, cosim.report, cosim.studies.study_file as d, "
            "cosim.studies.sweep as s, cosim.host.fmi as f; "
            "assert c.ReportError is cosim.report.ReportError; "
            "assert c.StudyError is d.StudyError and c.SweepError is s.SweepError; "
            "assert (c.FmuCallError, c.FmuFileError) == (f.FmuCallError, f.FmuFileError)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.slow
def test_the_check_sees_a_heavy_import():
    # The record read by `loaded` does list what a module pulls in, deep down.
    names, proc = loaded(["-c", "import cosim.studies.figures"])
    assert proc.returncode == 0, proc.stderr
    assert "matplotlib.pyplot" in names and "cosim.paper.figures" in names


@pytest.mark.slow
@pytest.mark.parametrize("args, status", [(["list"], 0), (["--help"], 0),
                                          (["run", "--bogus"], 2), (["run", "nope"], 2),
                                          ([], 2)])
def test_list_help_and_mistakes_load_no_heavy_package(env, tmp_path, args, status):
    names, proc = loaded(["-m", "cosim", *args], env=env, cwd=tmp_path)
    assert proc.returncode == status, proc.stderr
    assert "cosim.cli" in names
    assert of(names, HEAVY) == [], args
    if args == ["list"]:
        assert [line.split()[0] for line in proc.stdout.splitlines()] == list(SCENARIOS)
    if status == 2 and args:
        errors = [line for line in proc.stderr.splitlines() if not line.startswith("import time:")]
        assert errors[-1].startswith("cosim") and TRACEBACK not in proc.stderr


@pytest.mark.slow
def test_a_sweeps_task_modules_load_neither_the_figures_nor_the_statistics():
    # What a Dask worker imports to unpickle and run a chunk of runs.
    names, proc = loaded(["-c", "import cosim.studies.sweep; cosim.studies.sweep.run_chunk"])
    assert proc.returncode == 0, proc.stderr
    assert of(names, ("matplotlib", "scipy.stats", "cosim.report", "cosim.studies.summary",
                      "cosim.studies.stats", "cosim.studies.cell_stats", "dask",
                      "distributed")) == []
    # The report and the summary load the figures only when they draw one.
    names, proc = loaded(["-c", "import cosim.report, cosim.studies.summary"])
    assert proc.returncode == 0, proc.stderr
    assert of(names, ("matplotlib",)) == [] and "cosim.studies.cell_stats" in names


@pytest.mark.slow
def test_a_run_without_figures_loads_no_figure_code_and_no_fmi(env, tmp_path):
    names, proc = loaded(["-m", "cosim", "run", "pulse", "--engine", "inprocess",
                          "--no-figures", "--out", str(tmp_path / "o")], env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "o" / "pulse" / "metrics.json").is_file()
    assert (tmp_path / "o" / "report.md").is_file()
    assert not list((tmp_path / "o" / "pulse").glob("*.png"))
    assert of(names, ("matplotlib", "scipy.stats", "fmpy", "dask", "distributed",
                      "cosim.paper.figures", "cosim.studies.summary")) == []
    assert "cosim.host.inprocess" in names          # it did run the cores


# -- where non-default runs go ------------------------------------------------------------------

def test_variant_folder_names():
    assert variant_folder() is None
    assert variant_folder(seed=100) == "seed100"
    assert variant_folder(engine="inprocess", seed=3) == "inprocess_seed3"
    assert variant_folder(build="native") == "native"
    assert variant_folder(build="native", seed=100) == "native_seed100"
    assert variant_folder(build="python") is None
    # FMI 3.0 FMUs are the native build's only: fmi3 says both.
    assert variant_folder(build="native", fmi="3") == "fmi3"
    assert variant_folder(build="native", fmi="3", seed=4, plant="nonlinear") == \
        "nonlinear_fmi3_seed4"
    assert variant_folder(settings=["impulse=0.5", "controller.kalman=true"]) == \
        "set-controller.kalman=true+impulse=0.5"
    assert variant_folder(settings=["q[3]=1"]) == "set-q-3-=1"
    a = variant_folder(fmus=("{guid-a}", "{guid-b}"))
    assert re.fullmatch(r"fmus-[0-9a-f]{10}", a) and a != variant_folder(fmus=("{guid-a}",))
    long = variant_folder(settings=[f"controller.q[{j}]=1e-3" for j in range(1, 9)])
    assert re.fullmatch(r"set-[0-9a-f]{10}", long)


def with_built_fmus(folder, args):
    """``python -c`` code that runs ``cosim args`` with ``folder`` as the repository's
    build/fmus/ (so that the default FMUs of each build are this session's)."""
    return [sys.executable, "-c",
            "import sys, fmu_build.catalogue as r, pathlib; "
            f"r.DEFAULT_OUTPUT = pathlib.Path({str(folder)!r}); "
            f"from cosim.cli import main; sys.exit(main({list(args)!r}))"]


@pytest.fixture()
def built(fmus, native_fmus, tmp_path):
    """A build/fmus/ folder with both builds, as scripts/build_fmus.py writes it."""
    folder = tmp_path / "build" / "fmus"
    shutil.copytree(Path(fmus[PLANT]).parent, folder)
    shutil.copytree(Path(native_fmus[PLANT]).parent, folder / "native")
    return folder


@pytest.mark.slow
def test_fmus_native_runs_the_native_build_into_its_own_folder(built, env, tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    runs = {}
    for build, args, folder in (("python", [], "out"), ("native", ["--fmus", "native"],
                                                        "out/native"),
                                ("native", ["--fmus", "native", "--seed", "4"],
                                 "out/native_seed4")):
        proc = subprocess.run(with_built_fmus(built, ["run", "pulse", "--no-figures", *args]),
                              capture_output=True, text=True, env=env, cwd=work, timeout=300)
        assert proc.returncode == 0, proc.stderr
        assert f"-> {folder}/pulse" in proc.stdout
        p = json.loads((work / folder / "pulse" / "metrics.json").read_text())["provenance"]
        assert p["build"] == build and p["fmus"]["plant"]["build"] == build
        sub = "native/" if build == "native" else ""
        assert p["fmus"]["plant"]["path"] == str(built / f"{sub}PneumaticIsolationTable.fmu")
        assert "native C build" in (work / folder / "report.md").read_text() or build == "python"
        runs[folder] = p
    # Two builds, the same plant: the same seeds, different FMUs (GUIDs).
    assert runs["out"]["fmus"]["plant"]["guid"] != runs["out/native"]["fmus"]["plant"]["guid"]
    proc = subprocess.run(with_built_fmus(built, ["export", "--fmus", "native"]),
                          capture_output=True, text=True, env=env, cwd=work, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert (work / "build" / "system" / "native" / "PneumaticIsolationTableMPC.ssp").is_file()
    with open(built / "native" / "RateTransition.fmu", "rb") as f:
        assert (work / "build" / "system" / "native" / "osp" / "RateTransition.fmu"
                ).read_bytes() == f.read()


@pytest.mark.slow
def test_fmus_native_with_the_inprocess_engine_is_refused(env, tmp_path):
    proc = cosim(["run", "pulse", "--engine", "inprocess", "--fmus", "native"], env, tmp_path)
    assert proc.returncode == 2
    assert_one_line_error(proc, "--fmus native", "--engine inprocess")
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_a_non_default_run_never_touches_the_default_report(env, tmp_path):
    first = cosim(["run", "pulse", "--engine", "inprocess", "--no-figures"], env, tmp_path)
    assert first.returncode == 0, first.stderr
    default = tmp_path / "out" / "inprocess"
    assert "-> out/inprocess/pulse" in first.stdout
    before = snapshot(default)
    for extra, folder in ((["--seed", "100"], "inprocess_seed100"),
                          (["--set", "impulse=0.5"], "inprocess_set-impulse=0.5")):
        proc = cosim(["run", "pulse", "--engine", "inprocess", "--no-figures", *extra], env,
                     tmp_path)
        assert proc.returncode == 0, proc.stderr
        assert f"-> out/{folder}/pulse" in proc.stdout
        assert (tmp_path / "out" / folder / "report.md").is_file()
        assert snapshot(default) == before


# -- the nonlinear plant (--plant nonlinear) ------------------------------------------------------



def _metrics_of_cases(metrics):
    """The per-case metrics and the claims' verdicts of a metrics.json (no provenance)."""
    return {k: v for k, v in metrics.items() if k not in ("provenance", "engine")}


@pytest.mark.slow
def test_plant_nonlinear_runs_the_nonlinear_fmu_into_its_own_folder(built, env, tmp_path):
    from fmpy import read_model_description
    work = tmp_path / "work"
    work.mkdir()
    proc = subprocess.run(with_built_fmus(built, ["run", "impulse", "--plant", "nonlinear",
                                                  "--no-figures"]),
                          capture_output=True, text=True, env=env, cwd=work, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "-> out/nonlinear/impulse" in proc.stdout
    assert not (work / "out" / "impulse").exists()            # the default report untouched
    fmu_run = json.loads((work / "out" / "nonlinear" / "impulse" / "metrics.json").read_text())
    p = fmu_run["provenance"]
    md = read_model_description(str(built / f"{NONLINEAR}.fmu"))
    assert p["plant_model"] == "nonlinear" and p["engine"] == "fmu" and p["build"] == "python"
    assert p["fmus"]["plant"]["model_name"] == NONLINEAR
    assert p["fmus"]["plant"]["guid"] == md.guid
    assert p["fmus"]["plant"]["path"] == str(built / f"{NONLINEAR}.fmu")
    assert "P_s" in p["cases"]["proposed"]["plant"] and "b_u" not in p["cases"]["proposed"]["plant"]
    assert (work / "out" / "nonlinear" / "report.md").is_file()
    # The Python cores with the nonlinear plant: their own folder, the same metrics.
    proc = cosim(["run", "impulse", "--plant", "nonlinear", "--engine", "inprocess",
                  "--no-figures"], env, work)
    assert proc.returncode == 0, proc.stderr
    assert "-> out/nonlinear_inprocess/impulse" in proc.stdout
    inprocess = json.loads((work / "out" / "nonlinear_inprocess" / "impulse" / "metrics.json")
                           .read_text())
    assert inprocess["provenance"]["plant_model"] == "nonlinear"
    assert inprocess["provenance"]["fmus"] == "inprocess"
    got, want = _metrics_of_cases(inprocess), _metrics_of_cases(fmu_run)
    assert got.keys() == want.keys()
    for key in ("proposed", "conventional", "exact"):
        assert got[key] == pytest.approx(want[key], rel=1e-9, abs=1e-15), key
    assert [c["holds"] for c in got["claims"]] == [c["holds"] for c in want["claims"]]
    # ... and not the linear plant's metrics.
    linear = cosim(["run", "impulse", "--engine", "inprocess", "--no-figures"], env, work)
    assert linear.returncode == 0, linear.stderr
    lin = json.loads((work / "out" / "inprocess" / "impulse" / "metrics.json").read_text())
    assert lin["proposed"]["rmse"] != pytest.approx(got["proposed"]["rmse"], rel=1e-3)


@pytest.mark.slow
@pytest.mark.slow
@pytest.mark.parametrize("args, words", [
    (["run", "impulse", "--plant", "nonlinear", "--plant-fmu", "x.fmu"],
     ["--plant nonlinear", "--plant-fmu", "drop one or the other"]),
    (["run", "impulse", "--plant", "nonlinear", "--set", "plant.b_u=1"],
     ["the plant has no parameter 'b_u'", "V_a0", "P_s"]),
    (["run", "impulse", "--plant", "nonlinear", "--engine", "inprocess", "--set", "plant.b_u=1"],
     ["the plant has no parameter 'b_u'", "V_a0", "P_s"]),
])
def test_plant_nonlinear_mistakes_are_one_line_with_status_2(built, env, tmp_path, args, words):
    work = tmp_path / "work"
    work.mkdir()
    proc = subprocess.run(with_built_fmus(built, args), capture_output=True, text=True,
                          env=env, cwd=work, timeout=300)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert_one_line_error(proc, *words)
    assert list(work.iterdir()) == []                          # nothing written
    assert list(Path(env["TMPDIR"]).iterdir()) == []          # nothing left extracted


@pytest.mark.slow
def test_export_plant_nonlinear_writes_its_own_folder(built, env, tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    proc = subprocess.run(with_built_fmus(built, ["export", "--plant", "nonlinear"]),
                          capture_output=True, text=True, env=env, cwd=work, timeout=300)
    assert proc.returncode == 0, proc.stderr
    folder = work / "build" / "system" / "nonlinear"
    assert sorted(p.name for p in (work / "build" / "system").iterdir()) == ["nonlinear"]
    import zipfile
    with zipfile.ZipFile(folder / "PneumaticIsolationTableMPC.ssp") as z:
        packed = z.read(f"resources/{NONLINEAR}.fmu")
        assert "resources/PneumaticIsolationTable.fmu" not in z.namelist()
    nonlinear = (built / f"{NONLINEAR}.fmu").read_bytes()
    assert packed == nonlinear
    assert (folder / "osp" / f"{NONLINEAR}.fmu").read_bytes() == nonlinear
    assert f"{NONLINEAR}.fmu" in (folder / "osp" / "OspSystemStructure.xml").read_text()


@pytest.mark.slow
@pytest.mark.parametrize("settings, words", [
    (["controller.settle_wait=-1"], ["settle_wait = -1.0 s must be in (0, 10]"]),
    (["controller.settle=true", "controller.continuous_actuator=true"],
     ["settle = true has no meaning with continuous_actuator = true"]),
])
def test_a_bad_settling_setting_is_one_line_before_any_run(env, tmp_path, settings, words):
    args = ["run", "impulse", "--engine", "inprocess", "--out", str(tmp_path / "o")]
    for setting in settings:
        args += ["--set", setting]
    proc = cosim(args, env, tmp_path)
    assert proc.returncode != 0
    assert_one_line_error(proc, *words)
    assert not (tmp_path / "o" / "impulse").exists()


@pytest.mark.slow
def test_the_settling_mode_skips_the_continuous_actuator_cases_of_run_all(env, tmp_path):
    """--set settle=true on single-rate: its continuous-actuator cases run without the mode."""
    from cosim.paper.runner import run_scenario
    out = tmp_path / "o"
    proc = cosim(["run", "single-rate", "--engine", "inprocess", "--no-figures", "--set",
                  "settle=true", "--out", str(out)], env, tmp_path)
    assert proc.returncode == 0, proc.stderr
    note = [line for line in proc.stderr.splitlines() if line.startswith("cosim: note:")]
    assert len(note) == 1 and "single-rate/conventional_5ms_continuous" in note[0] \
        and "single-rate/conventional_20ms_continuous" in note[0] \
        and "settle = true has no meaning with continuous_actuator = true" in note[0]
    cases = json.loads((out / "single-rate" / "metrics.json").read_text())["provenance"]["cases"]
    for key, case in cases.items():
        continuous = key.endswith("_continuous")
        assert case["controller"]["settle"] is not continuous, key
        assert case["not_applicable"] == (["controller.settle"] if continuous else []), key
    # without the mode the continuous cases are the runs of no --set at all, to the bit;
    # the discrete cases are not (the mode acts there)
    plain = tmp_path / "plain"
    run_scenario(SCENARIOS["single-rate"], plain, "inprocess", figures=False)
    for key in cases:
        same = ((out / "single-rate" / f"{key}.csv").read_bytes()
                == (plain / "single-rate" / f"{key}.csv").read_bytes())
        assert same is key.endswith("_continuous"), key


def test_the_scenarios_method_codes_are_the_controllers():
    # cosim.paper.scenarios writes the codes as numbers (the controller's table brings scipy).
    from controller_fmu.variables import CONVENTIONAL, EXACT, GRADIENT
    from cosim.paper import scenarios
    assert scenarios.PROPOSED_SETTINGS["method"] == GRADIENT
    assert scenarios.EXACT_SETTINGS["method"] == EXACT
    assert scenarios.CONVENTIONAL_20_SETTINGS["method"] == CONVENTIONAL
    assert scenarios.CONVENTIONAL_5_SETTINGS["method"] == CONVENTIONAL
    assert {c.key: c.controller["method"] for c in SCENARIOS["impulse"].cases} == {
        "proposed": GRADIENT, "conventional": CONVENTIONAL, "exact": EXACT}
