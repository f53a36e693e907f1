"""Run a study on dask.distributed: chunks of runs on worker processes, rows into the store.

- The cluster: by default a LocalCluster that the command starts itself, one
  worker process per core with one thread each, its scheduler, nannies and
  workers listening on 127.0.0.1 only; or an existing scheduler
  (``--scheduler ADDRESS``), reached within a short connect timeout. A
  ``tls://`` scheduler is reached with mutual TLS (:func:`tls_security`: the
  client's certificate, and the CA that signed the cluster's): a Dask
  scheduler runs whatever code a client sends, so only the holders of a
  certificate of its CA may be its clients.
- The FMUs go to the workers as bytes (scattered once to every worker, with
  their GUID and SHA-256); a worker extracts them into its own temp folder
  once per process and keeps them, so workers never read the client's files
  or depend on its working directory. Loaded FMU libraries are reused from
  run to run (:class:`cosim.host.fmi.ExtractedFmu` keeps them), so a run costs one
  ``fmi2Instantiate`` per FMU, not a library load.
- A task is a chunk of runs and a pure function of its arguments: its rows
  depend on nothing else (a retried task gives the same metrics). Dask
  retries a task whose worker died; the store ignores a run it already has,
  so every run is stored exactly once.
- The client commits each chunk's rows as they arrive, in one transaction:
  Ctrl-C keeps every finished run and leaves the store consistent, and a
  rerun computes only the runs the store lacks.
- A run an FMU (or the in-process core) refuses is a row with status
  ``failed`` and the refusal's text; the sweep goes on.
- The engine ``c`` (the default of the shipped studies) runs the same native
  FMUs through the master's loop in C (:mod:`cosim.host.native_loop`); its
  library goes to the workers as bytes too (:class:`LibraryBlob`), and a worker
  keeps one engine per FMU pair. A run of it is the run of the engine ``fmu``
  with the same FMUs, bit for bit: the same ``run_id`` (see :func:`plan_runs`).
- The plant model: each run's is its cell's (:meth:`cosim.studies.study.Study.plant_model`).
  The FMUs shipped are the controller and one plant FMU per plant model the
  study uses, ``blobs = ({model: FmuBlob}, controller FmuBlob)`` (a single
  plant FmuBlob stands for the study-level plant model); a run uses the FMU
  of its plant model.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from cosim.errors import SweepError
from cosim.host.engines import FMU_ENGINES, make_engine
from cosim.host.fmi import ExtractedFmu, FmuCallError, interrupts_deferred
from cosim.host.fmus import FmuPair
from cosim.host.native_loop import LoopLibrary
from cosim.paper.metrics import TAIL_START, convergence_time, peak, rmse, switches, switches_after
from fmu_build.catalogue import build_of_description, plant_model_of

from .metrics import METRICS
from .store import ResultsStore

__all__ = ["RunSpec", "FmuBlob", "LibraryBlob", "SweepError", "SweepResult", "plan_runs",
           "run_chunk", "run_metrics", "run_study", "connect", "tls_security", "fmu_blobs",
           "CONNECT_TIMEOUT", "MAX_CHUNK", "MAX_CHUNK_C", "RETRIES", "LOOPBACK"]

#: Seconds to wait for an existing scheduler before giving up.
CONNECT_TIMEOUT = 3.0
#: Largest number of runs per task: small enough that a lost worker or a Ctrl-C
#: loses little, large enough that the scheduler's cost per task (about a
#: millisecond) is noise next to the runs' (7 ms native, 60 ms pythonfmu each).
MAX_CHUNK = 25
#: The same for the engine c, whose runs cost about 1 ms (linear plant) to 4 ms.
MAX_CHUNK_C = 100
#: Times Dask retries a task that raised (a lost worker is rescheduled anyway).
RETRIES = 2
#: Seconds to wait for an existing cluster to have at least one worker.
WORKER_WAIT = 30.0
#: The only address the local cluster listens on (scheduler, nannies, workers, their
#: HTTP servers): whoever reaches a Dask scheduler or worker runs code as its user.
LOOPBACK = "127.0.0.1"


@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs, resolved on the client (see :func:`plan_runs`)."""

    run_id: str
    study: str
    cell: int
    params: dict
    method: str
    seed: int
    schedule: object
    plant: dict
    controller: dict
    impulse_time: float
    engine: str
    build: str | None
    plant_guid: str | None
    controller_guid: str | None
    plant_model: str = "linear"


@dataclass(frozen=True)
class FmuBlob:
    """An FMU file's bytes with its identity, as shipped to the workers."""

    name: str
    guid: str
    sha256: str
    build: str
    data: bytes = field(repr=False)

    @classmethod
    def read(cls, path):
        """The blob of the FMU file ``path`` (its GUID from modelDescription.xml)."""
        from fmpy import read_model_description

        path = Path(path)
        data = path.read_bytes()
        md = read_model_description(str(path))
        return cls(path.stem, md.guid, hashlib.sha256(data).hexdigest(),
                   build_of_description(md), data)


@dataclass(frozen=True)
class LibraryBlob:
    """The engine ``c``'s C loop library: its file's bytes, name and SHA-256, for the workers."""

    name: str
    sha256: str
    data: bytes = field(repr=False)

    @classmethod
    def read(cls, path):
        """The blob of the library file ``path`` (loaded once here: it must load)."""
        path = Path(path)
        LoopLibrary(path)                  # missing, not a library, another version: say so now
        data = path.read_bytes()
        return cls(path.name, hashlib.sha256(data).hexdigest(), data)


@dataclass
class SweepResult:
    """What a sweep did.

    Attributes
    ----------
    total : int
        Runs of the study.
    stored_before : int
        Of them, already in the store when the sweep started.
    computed : int
        Runs computed and stored by this sweep.
    failed : int
        Runs of the study stored as failed (all of them, not only this sweep's).
    rows : list of dict
        Every stored row of the study's current definition.
    seconds : float
        Wall time of the computation [s] (0 if nothing was missing).
    workers : int
        Worker processes used (0 if nothing was missing).
    """

    total: int
    stored_before: int
    computed: int
    failed: int
    rows: list
    seconds: float = 0.0
    workers: int = 0


def fmu_blobs(plant_path, controller_path):
    """Check plant and controller FMUs and read the files for shipping.

    Parameters
    ----------
    plant_path : path-like or dict
        The plant FMU, or ``{plant model: path}``: one plant FMU per plant
        model of the study (``"linear"``, ``"nonlinear"``).
    controller_path : path-like

    Returns
    -------
    plants : FmuBlob or dict
        The plant's blob, or ``{plant model: FmuBlob}`` for a dict.
    controller : FmuBlob

    Raises
    ------
    FileNotFoundError, cosim.host.fmi.FmuFileError, ValueError
        As :class:`cosim.host.fmus.FmuPair` (missing file, not an FMU, wrong
        role), or a built plant FMU of another plant model than its key.
    """
    if not isinstance(plant_path, dict):
        FmuPair(plant_path, controller_path).close()      # the checks, before any run
        return FmuBlob.read(plant_path), FmuBlob.read(controller_path)
    plants = {}
    for model, path in plant_path.items():
        _check_plant(model, path, controller_path)
        plants[model] = FmuBlob.read(path)
    return plants, FmuBlob.read(controller_path)


def _check_plant(model, path, controller_path):
    """FmuPair's checks, and that a built plant FMU is the one of ``model``."""
    pair = FmuPair(path, controller_path)
    try:
        name = pair.plant.model_description.modelName
    finally:
        pair.close()
    built = plant_model_of(name)
    # Another FMU with the plant's interface may stand for a model; a built plant of the
    # other model would refuse the parameters or, worse, run the wrong physics.
    if built is not None and built != model:
        raise ValueError(f"{path} is the {built} plant (model {name}), not the {model} one")


def _plants(study, blobs):
    """``{plant model: FmuBlob}`` for every plant model ``study`` uses, from ``blobs``."""
    plants = blobs[0]
    if isinstance(plants, FmuBlob):
        plants = {study.plant: plants}
    missing = [m for m in study.plant_models if m not in plants]
    if missing:
        raise ValueError(f"study {study.name!r} runs the {missing[0]} plant, but no FMU of it "
                         f"is given (FMUs of: {', '.join(plants) or 'none'})")
    return plants


def plan_runs(study, blobs=None):
    """Every run of a study, in order (cell, method, seed).

    Parameters
    ----------
    study : cosim.studies.study.Study
    blobs : (plants, FmuBlob) or (plants, FmuBlob, LibraryBlob), optional
        The plant FMUs and the controller FMU (and, for the engine ``c``, its
        library); needed for the engines ``fmu`` and ``c``. ``plants`` is
        ``{plant model: FmuBlob}`` with every plant model the study uses, or
        one FmuBlob for the study-level plant model.

    Returns
    -------
    list of RunSpec
        ``run_id`` is a hash of the study name, the method, the seed, the
        engine, the build, both FMUs' GUIDs and SHA-256, the schedule, every
        parameter of the run and, for a plant model other than the linear
        one, the plant model: the same run gets the same id in every sweep
        (an edited study finds its stored runs again; a plant axis added to a
        study keeps the ids of its linear runs), and rebuilt FMUs make new
        runs. ``build`` is the build of the run's plant FMU. The engine ``c``
        counts as ``fmu`` here: it makes the same FMI calls on the same FMU
        binaries, so its rows are those runs, bit for bit, and a study stored
        by either engine is found again by the other (the library is not in
        the id; the row's ``engine`` says which one ran it).
    """
    fmu = study.engine in FMU_ENGINES
    if fmu and blobs is None:
        raise ValueError(f"a study with engine {study.engine!r} needs the FMUs (blobs)")
    plants, controller_blob = (_plants(study, blobs), blobs[1]) if fmu else ({}, None)
    specs = []
    for cell_index, cell in enumerate(study.cells):
        model = study.plant_model(cell_index)
        plant_blob = plants.get(model)
        build = plant_blob.build if fmu else None
        for method in study.methods:
            schedule = study.case(method).schedule
            for seed in study.seeds:
                plant, controller = study.run_parameters(cell_index, method, seed)
                identity = {"study": study.name, "method": method, "seed": seed,
                            "engine": "fmu" if study.engine == "c" else study.engine,
                            "build": build,
                            "fmus": [(b.guid, b.sha256) for b in (plant_blob, controller_blob)
                                     if b is not None],
                            "schedule": [schedule.T_plant, schedule.T_y, schedule.stop_time,
                                         schedule.start_time, schedule.master_delay],
                            "plant": plant, "controller": controller}
                if model != "linear":
                    # Only here: the linear runs keep the ids they had before plant models.
                    identity["plant_model"] = model
                run_id = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()
                                        ).hexdigest()[:32]
                specs.append(RunSpec(
                    run_id, study.name, cell_index, dict(cell), method, int(seed), schedule,
                    plant, controller, float(plant.get("impulse_time", 1.0)), study.engine,
                    build, plant_blob.guid if fmu else None,
                    controller_blob.guid if fmu else None, model))
    return specs


# -- on the worker -----------------------------------------------------------------------------

_CACHE = {}                     # (guid, sha256) -> ExtractedFmu, per worker process
_CACHE_LOCK = threading.Lock()
_LIBRARIES = {}                 # sha256 -> LoopLibrary, per worker process
_ENGINES = {}                   # (plant, controller, library) keys -> CEngine, per process


def _extracted(blob):
    """The worker's extraction of ``blob``: made at the first task, then reused.

    The bytes are written to a file of the worker's temp folder only for the
    extraction, and removed right after it; the extracted files go when the
    process ends (:class:`cosim.host.fmi.ExtractedFmu`).
    """
    key = (blob.guid, blob.sha256)
    with _CACHE_LOCK:
        fmu = _CACHE.get(key)
        if fmu is None:
            folder = Path(tempfile.mkdtemp(prefix="cosim-sweep-"))
            try:
                path = folder / f"{blob.name}.fmu"
                path.write_bytes(blob.data)
                fmu = _CACHE[key] = ExtractedFmu(path)
            finally:
                shutil.rmtree(folder, ignore_errors=True)
        return fmu


def _library(blob):
    """The worker's loaded C loop library of ``blob``: loaded at the first task, then reused."""
    with _CACHE_LOCK:
        lib = _LIBRARIES.get(blob.sha256)
        if lib is None:
            lib = _LIBRARIES[blob.sha256] = LoopLibrary.from_bytes(blob.data, blob.name)
        return lib


def _c_engine(plant, controller, library):
    """The worker's engine ``c`` of an FMU pair (its FMUs' functions looked up once)."""
    key = (id(plant), id(controller), id(library))
    with _CACHE_LOCK:
        engine = _ENGINES.get(key)
        if engine is None:
            engine = _ENGINES[key] = make_engine("c", plant, controller, library=library)
        return engine


def _worker_name():
    try:
        from distributed import get_worker
        return get_worker().address
    except (ImportError, ValueError):
        return f"local:{os.getpid()}"


def run_metrics(data, impulse_time):
    """The study metrics of one closed-loop run.

    Parameters
    ----------
    data : dict of ndarray
        A run's samples (``time``, ``z``, ``u``, ...), as the masters return them.
    impulse_time : float
        When the impulse hits [s]: the convergence time counts from there.

    Returns
    -------
    dict
        ``rmse`` [m] (z over 2-4 s), ``convergence_time`` [s] (None: never
        settles inside the band), ``settles`` (bool), ``switches`` (valve
        switchings), ``tail_switches`` (valve switchings after
        :data:`~cosim.paper.metrics.TAIL_START` = 3 s: a settled valve's is 0),
        ``peak`` [m] (largest ``|z|``).
    """
    settle = convergence_time(data["time"], data["z"], impulse_time)
    settles = not math.isnan(settle)
    return {"rmse": rmse(data["time"], data["z"]),
            "convergence_time": settle if settles else None, "settles": settles,
            "switches": switches(data),
            "tail_switches": switches_after(data["time"], data["u"], TAIL_START),
            "peak": peak(data["z"])}


def _failed_metrics():
    return dict.fromkeys(METRICS)


def _run_one(spec, plant_fmu, controller_fmu, worker, library=None):
    start = time.perf_counter()
    try:
        if spec.engine == "c":
            engine = _c_engine(plant_fmu, controller_fmu, library)
        else:
            engine = make_engine(spec.engine, plant_fmu, controller_fmu, spec.plant_model)
        data = engine.run(spec.schedule, spec.plant, spec.controller)
        metrics, status, message = run_metrics(data, spec.impulse_time), "ok", ""
    except FmuCallError as exc:         # the FMU refused: its own message
        metrics, status, message = _failed_metrics(), "failed", str(exc)
    except ValueError as exc:           # the in-process core refused (same checks), or the
        # C loop could not take the run (cosim.host.native_loop.LoopInputError)
        metrics, status, message = _failed_metrics(), "failed", " ".join(str(exc).split())
    return {"run_id": spec.run_id, "study": spec.study, "cell": spec.cell,
            "params": spec.params, "method": spec.method, "seed": spec.seed,
            "engine": spec.engine, "build": spec.build, "plant_guid": spec.plant_guid,
            "controller_guid": spec.controller_guid, "status": status, "message": message,
            **metrics, "wall_s": time.perf_counter() - start, "worker": worker}


def run_chunk(specs, plant_blob=None, controller_blob=None, library_blob=None):
    """Run a chunk of runs and return their rows (the task of a sweep).

    A pure function of its arguments: the metrics of the rows depend on the
    specs and the FMUs only (``wall_s`` and ``worker`` say who ran it, and
    how long it took).

    Parameters
    ----------
    specs : list of RunSpec
    plant_blob : FmuBlob or dict, optional
        The plant FMU of every run, or ``{plant model: FmuBlob}`` (each run
        takes its ``plant_model``'s), for runs with engine ``"fmu"``.
    controller_blob : FmuBlob, optional
        The controller FMU, for runs with engine ``"fmu"`` or ``"c"``.
    library_blob : LibraryBlob, optional
        The C loop library, for runs with engine ``"c"``.

    Returns
    -------
    list of dict
        One row per spec (see :mod:`cosim.studies.store`).

    Raises
    ------
    ValueError
        A run whose plant model has no FMU here, or whose plant GUID is not
        that FMU's (the specs were planned with other FMUs).
    """
    needs_fmus = any(s.engine in FMU_ENGINES for s in specs)
    controller = _extracted(controller_blob) if needs_fmus else None
    library = None
    if any(s.engine == "c" for s in specs):
        if library_blob is None:
            raise ValueError("runs of the engine c need its C loop library; none was shipped")
        library = _library(library_blob)
    worker = _worker_name()
    rows = []
    for spec in specs:
        plant = _plant_fmu(spec, plant_blob) if spec.engine in FMU_ENGINES else None
        rows.append(_run_one(spec, plant, controller, worker, library))
    return rows


def _plant_fmu(spec, plant_blob):
    """The worker's extraction of the plant FMU of ``spec``'s plant model."""
    blob = plant_blob.get(spec.plant_model) if isinstance(plant_blob, dict) else plant_blob
    if blob is None:
        raise ValueError(f"run {spec.run_id}: no FMU of the {spec.plant_model} plant was "
                         f"shipped")
    if blob.guid != spec.plant_guid:
        raise ValueError(f"run {spec.run_id}: planned with plant FMU {spec.plant_guid}, "
                         f"shipped {blob.guid}")
    return _extracted(blob)


def dask_setup(worker):
    """Preload hook of the local cluster's workers: ignore Ctrl-C (the client handles it)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


# -- on the client -----------------------------------------------------------------------------

def _quiet_dask():
    import dask

    # The cluster's own log lines (a restarted worker, a closing comm) are not the
    # user's business: the sweep reports what matters in one line.
    dask.config.set({"distributed.logging.distributed": "error",
                     "distributed.admin.tick.limit": "1h"})
    for name in ("distributed", "distributed.nanny", "distributed.scheduler",
                 "distributed.worker", "distributed.core", "distributed.comm"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


class _Encrypted(Exception):
    """A key file that asks for a passphrase (raised by its password callback)."""


def _no_passphrase():
    # Without a callback, OpenSSL would prompt on the terminal (and a batch job would hang).
    raise _Encrypted


def tls_security(ca_file, cert, key):
    """The client's side of mutual TLS with a ``tls://`` scheduler, its files checked.

    Parameters
    ----------
    ca_file : path-like
        PEM file of the CA that signed the scheduler's and the workers'
        certificates: the client trusts no other.
    cert : path-like
        PEM file of the client's certificate, signed by the CA the scheduler
        trusts (its ``--tls-ca-file``).
    key : path-like
        PEM file of the private key of ``cert``, unencrypted (Dask cannot ask
        for a passphrase).

    Returns
    -------
    distributed.security.Security
        ``tls_ca_file``, ``tls_client_cert``, ``tls_client_key`` and
        ``require_encryption=True``: the client connects by TLS only.

    Raises
    ------
    SweepError
        A file missing or unreadable, not PEM, an encrypted key or one that is
        not the certificate's; one line naming the file.
    """
    import ssl

    from distributed.security import Security
    files = {"CA file": ca_file, "certificate": cert, "key": key}
    texts = {}
    for what, path in files.items():
        try:
            texts[what] = Path(path).read_bytes()
        except OSError as exc:
            raise SweepError(f"cannot read the TLS {what} {path}: "
                             f"{exc.strerror or type(exc).__name__}") from None
    # ssl's own messages ("PEM lib") do not say which file is wrong: these checks do.
    for what, marker in (("CA file", b"-----BEGIN CERTIFICATE-----"),
                         ("certificate", b"-----BEGIN CERTIFICATE-----"),
                         ("key", b"PRIVATE KEY-----")):
        if marker not in texts[what]:
            raise SweepError(f"the TLS {what} {files[what]} is not a PEM "
                             f"{'private key' if what == 'key' else 'certificate'} "
                             f"(no {marker.decode().strip('-')} line)")
    context = ssl.create_default_context(ssl.Purpose.SERVER_AUTH)
    try:
        context.load_verify_locations(cafile=str(ca_file))
    except ssl.SSLError as exc:
        raise SweepError(f"the TLS CA file {ca_file} does not load: {exc.reason or exc}") \
            from None
    try:
        context.load_cert_chain(str(cert), str(key), password=_no_passphrase)
    except _Encrypted:
        raise SweepError(f"the TLS key {key} is encrypted (a passphrase): Dask cannot ask "
                         f"for one; give the key unencrypted, readable by you only") from None
    except ssl.SSLError as exc:
        why = ("it is not the key of the certificate" if exc.reason == "KEY_VALUES_MISMATCH"
               else exc.reason or str(exc))
        raise SweepError(f"the TLS key {key} and certificate {cert} do not load: {why}") \
            from None
    return Security(tls_ca_file=str(ca_file), tls_client_cert=str(cert),
                    tls_client_key=str(key), require_encryption=True)


def _is_tls(address):
    return address.lower().startswith("tls://")


def _refused(exc, scheduler, security, timeout):
    """The one line of a failed connection to ``scheduler``, naming a TLS refusal."""
    import ssl

    from distributed.comm.core import CommClosedError
    text = " ".join(str(exc).split())
    cause = exc                 # Dask raises its own error from ssl's: look down the chain
    for _ in range(10):
        if cause is None or isinstance(cause, ssl.SSLCertVerificationError):
            break
        cause = cause.__cause__ or cause.__context__
    if isinstance(cause, ssl.SSLCertVerificationError):
        return (f"the Dask scheduler at {scheduler} presents a certificate not signed by the "
                f"CA in {security.tls_ca_file}: refused ({cause.verify_message or cause.reason})")
    if isinstance(exc, CommClosedError):
        if _is_tls(scheduler):
            # TLS 1.3: the server checks the client's certificate after the handshake
            # and closes the connection; the client sees an EOF, not a reason.
            return (f"the Dask scheduler at {scheduler} closed the TLS connection: it "
                    f"refuses the certificate {security.tls_client_cert} (not signed by "
                    f"the CA it trusts) ({text})")
        return (f"the Dask scheduler at {scheduler} closed the connection ({text}); a "
                f"tls:// scheduler closes every tcp:// one: if it is one, give its tls:// "
                f"address and a client certificate")
    return f"cannot reach the Dask scheduler at {scheduler} within {timeout:g} s ({text})"


def connect(scheduler=None, workers=None, timeout=CONNECT_TIMEOUT, security=None):
    """A Dask client: of an existing scheduler, or of a LocalCluster started here.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tls://host:8786``, or
        ``tcp://host:8786`` on a trusted network); None starts a LocalCluster
        of ``workers`` processes with one thread each, listening on
        :data:`LOOPBACK` only (its HTTP servers too; no dashboard).
    workers : int, optional
        Worker processes of the local cluster (default: one per core).
    timeout : float
        Seconds to reach an existing scheduler [s].
    security : distributed.security.Security, optional
        The client's TLS settings (:func:`tls_security`); needed for a
        ``tls://`` scheduler, and only for one.

    Returns
    -------
    client : distributed.Client
    cluster : distributed.LocalCluster or None
        The cluster started here (close it after the client), None for an
        existing one.

    Raises
    ------
    SweepError
        A ``tls://`` scheduler without ``security`` (or ``security`` for
        another one); the scheduler cannot be reached in ``timeout`` s, refuses
        the client's certificate or presents one the client's CA did not sign;
        or it has no worker.
    """
    from distributed import Client, LocalCluster
    _quiet_dask()
    if scheduler is not None:
        import dask
        if _is_tls(scheduler) != (security is not None):
            raise SweepError(f"the Dask scheduler at {scheduler} needs a client certificate "
                             f"(a CA file, a certificate and its key)" if security is None
                             else f"TLS settings are for a tls:// scheduler, not {scheduler}")
        with dask.config.set({"distributed.comm.timeouts.connect": f"{timeout}s"}):
            try:
                client = Client(scheduler, timeout=timeout, security=security)
            except (OSError, TimeoutError, ValueError) as exc:
                raise SweepError(_refused(exc, scheduler, security, timeout)) from None
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT)
        except (TimeoutError, OSError):
            client.close()
            tls = (" --tls-ca-file CA.pem --tls-cert CERT.pem --tls-key KEY.pem"
                   if security is not None else "")
            raise SweepError(f"the Dask scheduler at {scheduler} has no worker after "
                             f"{WORKER_WAIT:g} s; start one with: dask worker "
                             f"{scheduler}{tls}") from None
        return client, None
    if security is not None:
        raise SweepError("TLS settings are for an existing tls:// scheduler; the local "
                         "cluster listens on 127.0.0.1 only")
    n = workers or os.cpu_count() or 1
    # A Ctrl-C on the terminal reaches the whole process group: the client stops the
    # sweep; the workers must not die with a traceback each. A process started with
    # SIGINT ignored keeps ignoring it; a worker the nanny restarts later ignores it
    # through dask_setup (this module is its preload).
    ignore = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if ignore else None
    try:
        # Loopback only: a Dask scheduler runs whatever code a client sends, and a worker
        # whatever its scheduler or a peer sends, for anyone who reaches their ports.
        # host binds the scheduler, the nannies and the workers, and the HTTP servers
        # that follow their hosts (the workers'; the scheduler's, on a free port, not
        # 8787: it serves health and metrics pages even without a dashboard).
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               host=LOOPBACK, dashboard_address=None,
                               scheduler_kwargs={"dashboard": False,
                                                 "dashboard_address": f"{LOOPBACK}:0"},
                               worker_dashboard_address=None,
                               silence_logs=logging.CRITICAL, preload=[__name__])
    finally:
        if ignore:
            signal.signal(signal.SIGINT, previous)
    try:
        client = Client(cluster)
    except BaseException:
        cluster.close()
        raise
    return client, cluster


def _chunks(specs, size):
    return [specs[i:i + size] for i in range(0, len(specs), size)]


def _one_line(exc):
    return f"{type(exc).__name__}: " + " ".join(str(exc).split())


def run_study(study, store_path, blobs=None, scheduler=None, workers=None, chunk=None,
              progress=None, provenance=None, security=None):
    """Run every run of ``study`` that the store lacks, and return all of its rows.

    Parameters
    ----------
    study : cosim.studies.study.Study
    store_path : path-like
        The SQLite file (created if missing).
    blobs : (plants, FmuBlob) or (plants, FmuBlob, LibraryBlob), optional
        The plant FMUs and the controller FMU (engines ``"fmu"`` and ``"c"``),
        from :func:`fmu_blobs`, and for the engine ``"c"`` its library
        (:class:`LibraryBlob`); ``plants`` as in :func:`plan_runs`.
    scheduler : str, optional
        An existing scheduler's address; None starts a LocalCluster.
    workers : int, optional
        Worker processes of the LocalCluster (default one per core).
    chunk : int, optional
        Runs per task (default: up to :data:`MAX_CHUNK`, :data:`MAX_CHUNK_C`
        for the engine c, at least four tasks per worker).
    progress : bool, optional
        Show a tqdm bar (runs, runs/s, ETA); default: when stderr is a terminal.
    provenance : dict, optional
        Recorded with the study in the store (the command line, FMUs, versions).
    security : distributed.security.Security, optional
        The client's TLS settings for a ``tls://`` scheduler (:func:`tls_security`).

    Returns
    -------
    SweepResult

    Raises
    ------
    SweepError
        No scheduler (or one that refuses the client: :func:`connect`), or tasks
        that failed after their retries (their runs are missing; a rerun tries
        them again). The stored rows are kept.
    KeyboardInterrupt
        Ctrl-C: the chunks finished so far are stored; the rest is cancelled.
    """
    from tqdm import tqdm
    specs = plan_runs(study, blobs)
    wanted = {s.run_id for s in specs}
    present, stale = set(), set()
    if Path(store_path).exists():
        with ResultsStore(store_path) as store:
            # A run stored before a metric existed lacks it: computed again, replaced.
            stale = store.incomplete(study.name) & wanted
            present = (store.run_ids(study.name) & wanted) - stale
    todo = [s for s in specs if s.run_id not in present]
    client = cluster = None
    # The cluster first: an unreachable scheduler leaves no store behind.
    if todo:
        client, cluster = connect(scheduler, workers, security=security)
    store = None
    try:
        store = ResultsStore(store_path)
        store.record_study(study.name, study.definition(), provenance or {})
        if stale:
            store.delete(stale)
        store.relabel({s.run_id: (s.cell, s.params) for s in specs if s.run_id in present})
        computed, seconds, n_workers = 0, 0.0, 0
        if todo:
            n_workers = max(1, len(client.scheduler_info(n_workers=-1)["workers"]))
            cap = MAX_CHUNK_C if study.engine == "c" else MAX_CHUNK
            size = chunk or max(1, min(cap, math.ceil(len(todo) / (4 * n_workers))))
            shipped = None
            if study.engine in FMU_ENGINES:
                shipped = (_plants(study, blobs), *blobs[1:])
                if study.engine == "c" and len(shipped) < 3:
                    raise ValueError("a study with engine 'c' needs the C loop library "
                                     "(blobs[2], a LibraryBlob)")
            computed, seconds = _execute(client, todo, size, shipped, store, tqdm, progress,
                                         study.name)
        rows = store.rows(study.name, wanted)
        failed = sum(r["status"] == "failed" for r in rows)
        return SweepResult(len(specs), len(present), computed, failed, rows, seconds, n_workers)
    finally:
        try:
            if client is not None:
                client.close(timeout=10)
            if cluster is not None:
                cluster.close(timeout=10)
        finally:
            if store is not None:
                store.close()


def _execute(client, todo, size, blobs, store, tqdm, progress, name):
    from distributed import as_completed
    shipped = (None, None)
    if todo[0].engine in FMU_ENGINES:
        # Only the plant FMUs of the runs to do; Dask resolves the futures inside the dict.
        models = {s.plant_model for s in todo}
        shipped = ({m: client.scatter(b, broadcast=True, hash=True)
                    for m, b in blobs[0].items() if m in models},
                   *(client.scatter(b, broadcast=True, hash=True) for b in blobs[1:]))
    futures = []
    for part in _chunks(todo, size):
        key = "cosim-runs-" + hashlib.sha256("".join(s.run_id for s in part).encode()
                                             ).hexdigest()[:24]
        futures.append(client.submit(run_chunk, part, *shipped, key=key, retries=RETRIES,
                                     pure=False))
    show = sys.stderr.isatty() if progress is None else progress
    bar = tqdm(total=len(todo), unit="run", desc=name, disable=not show, dynamic_ncols=True,
               smoothing=0.05, file=sys.stderr)
    computed, errors, start = 0, [], time.perf_counter()
    try:
        for future, result in as_completed(futures, with_results=True, raise_errors=False):
            if isinstance(result, BaseException):
                errors.append(result)
                continue
            with interrupts_deferred():      # a commit is never cut in half by Ctrl-C
                new = store.insert(result)
            computed += new
            bar.update(new)
    finally:
        bar.close()
        for future in futures:
            if not future.done():
                future.cancel()
    seconds = time.perf_counter() - start
    if errors:
        lost = len(todo) - computed
        raise SweepError(f"{len(errors)} of {len(futures)} tasks failed after {RETRIES} "
                         f"retries, {lost} runs are not stored (a rerun tries them again): "
                         f"{_one_line(errors[0])}")
    return computed, seconds
