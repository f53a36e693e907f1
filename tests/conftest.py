"""Shared fixtures: the real FMUs, built once per test run into a temporary folder.

The tiers (markers declared in pyproject.toml): ``native`` is added here to every
test that uses the native FMUs (the ``native_fmus`` or ``fmi3_fmus`` fixture, directly
or through another fixture) and to every test of a ``test_native_*.py`` or
``test_fmi3*.py`` file (they compile C code of their own); the other marks are written at the tests. ``./scripts/test.sh``
runs every test, ``./scripts/test.sh --fast`` deselects the marked ones.

Under pytest-xdist (``-n 2``) the builds are made once per run, not once per
worker: the first worker that needs a build makes it in the run's shared
temporary folder, under a file lock, and the others take the finished files
(:func:`built_once`).

One Dask cluster serves the studies that do not test the command's own
LocalCluster (``dask_cluster``: a ``dask scheduler`` and 2 ``dask worker``
processes in a folder of their own); its tests are marked
``xdist_group("dask_cluster")`` so that they share one worker and so the one
cluster, which is stopped after the last of them (idle, it would cost a sixth of
a core for the rest of the run). The TLS tests start a cluster of their own
(tests/test_sweep_tls.py).
"""

import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fmu_build.python_build import build_all
from helpers import (C_HOST, CONTROLLER, PLANT, compile_c_host, compile_sanitized_archive,
                     free_port, stop_processes)


def shared_folder(tmp_path_factory):
    """The temporary folder every xdist worker of this run sees (the base one without xdist)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def built_once(tmp_path_factory, name, build):
    """``build(folder)`` -> ``{key: path}``, made once per test run and shared by its workers.

    The result is kept as ``NAME/built.json`` in :func:`shared_folder`; a build
    that raised leaves no ``built.json``, so the next worker tries again (and fails
    with its own error).
    """
    root = shared_folder(tmp_path_factory)
    folder = root / name
    index = folder / "built.json"
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if index.is_file():
            return {key: Path(path) for key, path in json.loads(index.read_text()).items()}
        folder.mkdir(exist_ok=True)
        result = build(folder)
        index.write_text(json.dumps({key: str(path) for key, path in result.items()}))
        return result


@pytest.fixture(scope="session")
def fmus(tmp_path_factory):
    """``{model name: path}`` of freshly built FMUs (not the ones in build/)."""
    return built_once(tmp_path_factory, "fmus", build_all)


#: The test being set up or run (pytest_runtest_setup): a session fixture's own request
#: names the first test that used it, not the one asking now (build_fmus's getter).
_RUNNING = {}


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    _RUNNING["item"] = item


@pytest.fixture(scope="session")
def native_fmus(tmp_path_factory):
    """``{model name: path}`` of freshly built native (C) FMUs, those with C sources."""
    # Built for the first test that asks for them; one that asks by name
    # (request.getfixturevalue, build_fmus("native")) is not marked by
    # pytest_collection_modifyitems below, and the fast tier would build them: refused.
    item = _RUNNING.get("item")
    if item is not None and item.get_closest_marker("native") is None:
        pytest.fail(f"{item.nodeid} uses the native FMUs but is not marked native "
                    f"(pytest.mark.native, or helpers.by_build for parametrized builds)")
    from fmu_build.native_build import build_native_all
    return built_once(tmp_path_factory, "native_fmus", build_native_all)


@pytest.fixture(scope="session")
def fmi3_fmus(tmp_path_factory):
    """``{model name: path}`` of freshly built FMI 3.0 FMUs of the native models
    (fmu_build/fmi3_build.py; win64 binaries too when mingw-w64 is installed)."""
    item = _RUNNING.get("item")
    if item is not None and item.get_closest_marker("native") is None:
        pytest.fail(f"{item.nodeid} uses the FMI 3.0 FMUs but is not marked native")
    from fmu_build.fmi3_build import build_fmi3_all
    return built_once(tmp_path_factory, "fmi3_fmus", build_fmi3_all)


@pytest.fixture(scope="session")
def sanitized_fmi3(tmp_path_factory, fmi3_fmus):
    """``sanitized_fmi3(model) -> Path``: the FMI 3.0 FMU's own sources under ASan and UBSan
    as a static library (:func:`helpers.compile_sanitized_archive`), compiled once per test
    run and shared by the C hosts that link it and the fuzzer's sanitized FMU."""
    def get(model):
        return built_once(tmp_path_factory, f"sanitized_fmi3_{model}", lambda folder: {
            "archive": compile_sanitized_archive(fmi3_fmus[model], folder)})["archive"]
    return get


#: Where Debian's wine64 package puts wine (not on PATH); else wine64 or wine on PATH.
WINE_CANDIDATES = ("/usr/lib/wine/wine64", "wine64", "wine")


def _win64_tool(candidates, what):
    for name in candidates:
        path = shutil.which(name)
        if path:
            return path
    pytest.fail(f"{what} is needed for the win64 tests (Debian: apt-get install "
                f"gcc-mingw-w64-x86-64 wine64; .ci/run installs them)")


@pytest.fixture(scope="session")
def mingw():
    """``(gcc, objdump)`` of mingw-w64."""
    from fmu_build.native_build import WIN64_COMPILER, win64_compiler
    gcc = win64_compiler() or _win64_tool([WIN64_COMPILER], WIN64_COMPILER)
    return gcc, _win64_tool([gcc.replace("-gcc", "-objdump")], "x86_64-w64-mingw32-objdump")


@pytest.fixture(scope="session")
def wine(tmp_path_factory):
    """``wine(args, **env) -> CompletedProcess``: a Windows program run under wine.

    A private WINEPREFIX per test process (each xdist worker), created once (10 to 30 s)
    and shared by every module that runs win64 programs, WINEDEBUG=-all, and its
    wineserver kept running until the end (``wineserver -p``; else every program would
    wait 4 s for wine to start again), then stopped (``wineserver -k``).
    """
    exe = _win64_tool(WINE_CANDIDATES, "wine")
    server = (shutil.which("wineserver", path=str(Path(exe).resolve().parent))
              or _win64_tool(["wineserver"], "wineserver"))
    prefix = tmp_path_factory.mktemp("wineprefix")
    env = dict(os.environ, WINEPREFIX=str(prefix), WINEDEBUG="-all")
    started = time.perf_counter()
    # The server first, then the prefix's contents; no pipes: the server and the services
    # wineboot starts stay alive (and would hold a pipe open) until the end.
    quiet = dict(stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    subprocess.run([server, "-p"], env=env, timeout=60, check=True, **quiet)
    subprocess.run([exe, "wineboot", "--init"], env=env, timeout=300, check=True, **quiet)
    print(f"wine prefix created in {time.perf_counter() - started:.1f} s")

    def run(args, **extra):
        return subprocess.run([exe, *map(str, args)], env={**env, **extra},
                              capture_output=True, text=True, timeout=120)
    try:
        yield run
    finally:
        subprocess.run([server, "-k"], env=env, timeout=60, **quiet)


@pytest.fixture(scope="session")
def c_hosts(tmp_path_factory):
    """``c_hosts(platform="linux64", extra_flags=(), source=helpers.C_HOST)``: the path of
    a C host (tests/c_host/host.c or ``source``, :func:`helpers.compile_c_host`) compiled
    once per test run for that platform and those flags."""
    def get(platform="linux64", extra_flags=(), source=C_HOST):
        key = hashlib.sha256(repr((platform, tuple(extra_flags), str(source))).encode()
                             ).hexdigest()[:12]
        exe = Path(source).stem + (".exe" if platform == "win64" else "")
        return built_once(tmp_path_factory, f"c_host_{platform}_{key}", lambda folder: {
            "exe": compile_c_host(folder / exe, platform, extra_flags, source)})["exe"]
    return get


def _start_dask_cluster(home):
    """``dask scheduler`` and 2 ``dask worker`` processes in ``home``: ``(info, processes)``."""
    bin_dir = Path(sys.executable).parent
    (home / "tmp").mkdir(exist_ok=True)
    env = {**os.environ, "TMPDIR": str(home / "tmp")}
    address = f"tcp://127.0.0.1:{free_port()}"
    # Loopback only, the HTTP pages too: `dask` serves them on every interface by default,
    # with --no-dashboard as well; a worker without --host listens on every interface.
    procs = [subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1",
                               "--port", address.rsplit(":", 1)[1], "--no-dashboard",
                               "--dashboard-address", "127.0.0.1:0"],
                              cwd=home, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        from distributed import Client
        client = Client(address, timeout=60)
        for _ in range(2):
            procs.append(subprocess.Popen(
                [str(bin_dir / "dask"), "worker", address, "--nthreads", "1", "--no-dashboard",
                 "--host", "127.0.0.1", "--dashboard-address", "127.0.0.1:0"],
                cwd=home, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        client.wait_for_workers(2, timeout=120)
        client.close()
    except BaseException:
        stop_processes(procs)
        raise
    return {"address": address, "home": home, "workers": procs[1:]}, procs


class _DaskClusters:
    """The test run's Dask cluster, started when a test first needs it and stopped after
    the last test that needs it in a row (:func:`pytest_runtest_teardown`): an idle
    scheduler and two workers cost about a sixth of a core, which the rest of the
    session's tests would pay for. A later test that needs it again starts a new one."""

    def __init__(self, tmp_path_factory):
        self._factory, self._running = tmp_path_factory, None

    def get(self):
        if self._running is None:
            self._running = _start_dask_cluster(self._factory.mktemp("cluster_home"))
        return self._running[0]

    def stop(self):
        if self._running is not None:
            stop_processes(self._running[1])
            self._running = None


_CLUSTERS = pytest.StashKey()


@pytest.fixture(scope="session")
def _dask_clusters(tmp_path_factory, pytestconfig):
    clusters = pytestconfig.stash[_CLUSTERS] = _DaskClusters(tmp_path_factory)
    try:
        yield clusters
    finally:
        clusters.stop()


@pytest.fixture
def dask_cluster(_dask_clusters):
    """``dask scheduler`` and 2 ``dask worker`` processes (the nanny's restart a killed one),
    started in their own folder with their own TMPDIR: ``{"address", "home", "workers"}``.

    Mark a test that uses it ``xdist_group("dask_cluster")``: its tests then run one after
    the other on one worker, and share one cluster (stopped after the last of them).
    """
    return _dask_clusters.get()


def _needs_cluster(item):
    return item is not None and "dask_cluster" in getattr(item, "fixturenames", ())


@pytest.hookimpl(trylast=True)
def pytest_runtest_teardown(item, nextitem):
    if not _needs_cluster(item) or _CLUSTERS not in item.config.stash:
        return
    if hasattr(item.config, "workerinput"):
        # an xdist worker: the group's tests come one after the other (loadgroup)
        later = _needs_cluster(nextitem)
    else:
        # one process: any test still to come that needs it (the items run in this order)
        items = item.session.items
        later = any(_needs_cluster(i) for i in items[items.index(item) + 1:])
    if not later:
        item.config.stash[_CLUSTERS].stop()


@pytest.fixture(scope="session")
def plant_fmu_path(fmus):
    return fmus[PLANT]


from hypothesis import settings  # noqa: E402

# Reproducible property tests: the same examples on every run and machine.
settings.register_profile("project", derandomize=True, database=None, deadline=None,
                          max_examples=150)
settings.load_profile("project")


@pytest.fixture(scope="session")
def controller_fmu_path(fmus):
    return fmus[CONTROLLER]


@pytest.fixture
def build_fmus(request):
    """``build_fmus(build)``: ``{model name: path}`` of the ``"python"`` or ``"native"`` build.

    The native FMUs are built only when a test asks for them (mark such a test's
    native case ``native``: see :func:`helpers.by_build`; ``native_fmus`` fails a test
    that is not). The builds themselves are session fixtures, made once.
    """
    def get(build):
        return request.getfixturevalue({"python": "fmus", "native": "native_fmus"}[build])
    return get


def pytest_collection_modifyitems(config, items):
    for item in items:
        if ("native_fmus" in getattr(item, "fixturenames", ())
                or "fmi3_fmus" in getattr(item, "fixturenames", ())
                or item.path.name.startswith(("test_native_", "test_fmi3"))):
            item.add_marker(pytest.mark.native)

