"""``cosim sweep`` on a cluster over TLS, and the local cluster's addresses: all on loopback.

The CA and the certificates are made by docs/studies.md's recipe, its commands run here
as written with ``HOST=127.0.0.1``; a second run of it makes another CA (the same names,
other keys). A ``dask scheduler`` and a ``dask worker`` with the member certificate, in
their own folder, on 127.0.0.1 only (checked from their listening sockets); every sweep
runs the real command in a subprocess. Nothing here listens on another address.
"""

import os
import socket
import ssl
import subprocess

import psutil
import pytest

from cosim.cli import main
from cosim.studies.sweep import LOOPBACK, SweepError, connect, tls_security
from helpers import CONTROLLER, PLANT, REPO, free_port, stop_processes
from test_sweep import BIN, assert_one_line_error, cosim, env, stored, study_file  # noqa: F401,E501

DOCS = REPO / "docs" / "studies.md"
SECTION = "### A cluster across machines, over TLS"


def recipe():
    """The certificate commands of docs/studies.md (its first code block under SECTION)."""
    text = DOCS.read_text(encoding="utf-8").split(SECTION, 1)[1].split("\n### ", 1)[0]
    lines, started = [], False
    for line in text.splitlines():
        if line.startswith("    "):
            started = True
            lines.append(line[4:])
        elif started and line.strip():
            break
    return lines


def make_certificates(folder):
    """Run the docs' recipe in ``folder`` for the scheduler at 127.0.0.1; its files' paths."""
    lines = recipe()
    hosts = [i for i, line in enumerate(lines) if line.startswith("HOST=")]
    assert len(hosts) == 1, lines
    lines[hosts[0]] = f"HOST={LOOPBACK}"
    folder.mkdir()
    proc = subprocess.run(["sh", "-e", "-c", "\n".join(lines)], cwd=folder, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    files = {name: folder / name for name in ("ca.pem", "ca.key", "node.pem", "node.key",
                                              "client.pem", "client.key")}
    for path in files.values():
        assert path.is_file(), path
    return files


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    """The cluster's CA and certificates, and another CA's, made by the docs' recipe."""
    home = tmp_path_factory.mktemp("pki")
    return {"ours": make_certificates(home / "ours"), "other": make_certificates(home / "other")}


def test_the_recipe_makes_what_the_docs_say(pki):
    ours = pki["ours"]
    # node: server and client, signed by the CA, naming the host; client: a client only
    for name, purpose in (("node", "sslserver"), ("node", "sslclient"), ("client", "sslclient")):
        proc = subprocess.run(["openssl", "verify", "-x509_strict", "-purpose", purpose,
                               "-CAfile", ours["ca.pem"], ours[f"{name}.pem"]],
                              capture_output=True, text=True, timeout=30)
        assert proc.returncode == 0 and ": OK" in proc.stdout, (name, purpose, proc.stderr)
    bad = subprocess.run(["openssl", "verify", "-purpose", "sslserver", "-CAfile",
                          ours["ca.pem"], ours["client.pem"]], capture_output=True, text=True,
                         timeout=30)
    assert bad.returncode != 0          # a client certificate cannot serve
    text = subprocess.run(["openssl", "x509", "-in", ours["node.pem"], "-noout", "-ext",
                           "subjectAltName"], capture_output=True, text=True, timeout=30).stdout
    assert f"IP Address:{LOOPBACK}" in text
    other = subprocess.run(["openssl", "verify", "-CAfile", pki["other"]["ca.pem"],
                            ours["client.pem"]], capture_output=True, text=True, timeout=30)
    assert other.returncode != 0        # the same names, another key: not its certificate
    for key in ("ca.key", "node.key", "client.key"):          # umask 077
        assert ours[key].stat().st_mode & 0o077 == 0, key


def listening(pids):
    """``{(ip, port)}`` of the listening sockets of the processes ``pids``."""
    return {(c.laddr.ip, c.laddr.port) for pid in pids
            for c in psutil.Process(pid).net_connections(kind="inet")
            if c.status == psutil.CONN_LISTEN}


def tree(proc):
    return [proc.pid] + [p.pid for p in psutil.Process(proc.pid).children(recursive=True)]


def port_of(address):
    return int(address.rsplit(":", 1)[1])


@pytest.fixture(scope="module")
def tls_cluster(pki, tmp_path_factory):
    """``dask scheduler`` and one ``dask worker`` over TLS (the docs' commands), loopback only.

    Yields the address, the scheduler and worker processes and an admin client (the
    client certificate) for looking into the scheduler and the worker.
    """
    from distributed import Client
    from distributed.security import Security
    ours = pki["ours"]
    home = tmp_path_factory.mktemp("tls_home")
    env = {**os.environ, "TMPDIR": str(home)}
    tls = ["--tls-ca-file", ours["ca.pem"], "--tls-cert", ours["node.pem"],
           "--tls-key", ours["node.key"]]
    port = free_port()
    address = f"tls://{LOOPBACK}:{port}"
    # As docs/studies.md starts them; the worker also with --host: here, loopback only.
    commands = [["scheduler", "--host", f"tls://{LOOPBACK}", "--port", str(port), *tls,
                 "--dashboard-address", f"{LOOPBACK}:0"],
                ["worker", address, "--nthreads", "1", *tls, "--no-dashboard",
                 "--dashboard-address", f"{LOOPBACK}:0", "--host", LOOPBACK]]
    procs, admin = [], None
    try:
        for command in commands:
            procs.append(subprocess.Popen([str(BIN / "dask"), *map(str, command)], cwd=home,
                                          env=env, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
            if admin is None:
                admin = Client(address, timeout=60, security=Security(
                    tls_ca_file=str(ours["ca.pem"]), tls_client_cert=str(ours["client.pem"]),
                    tls_client_key=str(ours["client.key"]), require_encryption=True))
        admin.wait_for_workers(1, timeout=120)
        yield {"address": address, "port": port, "procs": procs, "admin": admin}
    finally:
        if admin is not None:
            admin.close()
        stop_processes(procs)


def tls_args(files, cert="client"):
    return ["--tls-ca-file", files["ca.pem"], "--tls-cert", files[f"{cert}.pem"],
            "--tls-key", files[f"{cert}.key"]]


@pytest.mark.dask
def test_the_tls_cluster_listens_on_loopback_only(tls_cluster):
    info = tls_cluster["admin"].scheduler_info(n_workers=-1)
    assert info["address"] == tls_cluster["address"]
    (worker, details), = info["workers"].items()
    assert worker.startswith(f"tls://{LOOPBACK}:") and details["nanny"].startswith(
        f"tls://{LOOPBACK}:")
    sockets = listening([pid for proc in tls_cluster["procs"] for pid in tree(proc)])
    # every port of the cluster is in the set: the check below is not an empty one
    assert {port_of(a) for a in (info["address"], worker, details["nanny"])} <= {
        p for _, p in sockets}
    assert {ip for ip, _ in sockets} == {LOOPBACK}, sockets


@pytest.mark.dask
@pytest.mark.slow
def test_a_study_through_the_tls_cluster_equals_the_local_clusters(tls_cluster, pki, fmus,
                                                                    tmp_path, env):
    path = study_file(tmp_path, "tls", {"plant.b_u": [2.2e9, 3.2e9]}, seeds=2)
    fmu_args = ["--plant-fmu", fmus[PLANT], "--controller-fmu", fmus[CONTROLLER]]
    local = cosim(["sweep", path, "--workers", "1", *fmu_args, "--out", tmp_path / "local",
                   "--no-figures"],
                  env, tmp_path)
    assert local.returncode == 0, local.stderr
    remote = cosim(["sweep", path, "--scheduler", tls_cluster["address"], *fmu_args,
                    *tls_args(pki["ours"]), "--out", tmp_path / "tls", "--no-figures"], env,
                   tmp_path)
    assert remote.returncode == 0, remote.stderr
    assert "8 runs computed" in remote.stdout and "0 failed" in remote.stdout
    mine = stored(tmp_path / "tls" / "results.sqlite", "tls")
    theirs = stored(tmp_path / "local" / "results.sqlite", "tls")
    assert set(mine) == set(theirs) and len(mine) == 8
    (worker,) = tls_cluster["admin"].scheduler_info(n_workers=-1)["workers"]
    for key, row in mine.items():
        assert row["status"] == "ok" and row["worker"] == worker       # the TLS worker's
        assert theirs[key]["worker"].startswith(f"tcp://{LOOPBACK}:")  # the local one's
        same = {k: v for k, v in row.items() if k not in ("worker", "wall_s", "stored_at")}
        assert same == {k: theirs[key][k] for k in same}, key          # identical, not close
    for name in ("summary.json", "runs.csv"):
        assert (tmp_path / "tls" / name).read_bytes() == (tmp_path / "local" / name).read_bytes()


def settled(admin, timeout=60.0):
    """Wait until the scheduler and the worker hold no task (a closed client's released)."""
    import time
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        held = admin.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.tasks))
        held += sum(admin.run(lambda dask_worker: len(dask_worker.state.tasks)).values())
        if held == 0:
            return
        time.sleep(0.1)
    raise AssertionError(f"the cluster still holds {held} tasks after {timeout} s")


def counters(admin):
    """The scheduler's and the worker's transition counts and the task prefixes seen."""
    scheduler = admin.run_on_scheduler(
        lambda dask_scheduler: (dask_scheduler.transition_counter,
                                sorted(dask_scheduler.task_prefixes),
                                len(dask_scheduler.clients)))
    (worker,) = admin.run(lambda dask_worker: dask_worker.state.transition_counter).values()
    return scheduler, worker


def without_certificate(port, ca_file):
    """A TLS connection that trusts the CA but shows no certificate: what it receives."""
    context = ssl.create_default_context(cafile=str(ca_file))
    context.check_hostname = False          # as Dask: the CA decides, not the name
    with socket.create_connection((LOOPBACK, port), timeout=30) as raw:
        try:
            with context.wrap_socket(raw) as tls:
                tls.sendall(b"\x00" * 64)
                return tls.recv(1024)
        except (ssl.SSLError, ConnectionError) as exc:
            return exc


@pytest.mark.dask
@pytest.mark.slow
def test_a_client_without_a_certificate_of_the_ca_is_refused_and_nothing_runs(
        tls_cluster, pki, tmp_path, env):
    admin, address = tls_cluster["admin"], tls_cluster["address"]
    settled(admin)
    before = counters(admin)
    path = study_file(tmp_path, "refused", {"plant.z0": [0.0]}, seeds=2, engine="inprocess")
    ours, other = pki["ours"], pki["other"]
    attempts = {
        # our CA trusted, the other CA's certificate shown: the scheduler refuses it
        "another CA's certificate": (["--scheduler", address, "--tls-ca-file", ours["ca.pem"],
                                      "--tls-cert", other["client.pem"],
                                      "--tls-key", other["client.key"]],
                                     ["closed the TLS connection", "refuses the certificate",
                                      str(other["client.pem"])]),
        # everything of the other CA: the client refuses the scheduler, too
        "the other CA": (["--scheduler", address, *tls_args(other)],
                         ["presents a certificate not signed by the CA in",
                          str(other["ca.pem"])]),
        # no TLS at all
        "tcp://": (["--scheduler", f"tcp://{LOOPBACK}:{tls_cluster['port']}"],
                   ["closed the connection", "tls://"]),
    }
    for label, (args, words) in attempts.items():
        out = tmp_path / label.replace(" ", "_").replace(":", "").replace("/", "")
        proc = cosim(["sweep", path, *args, "--out", out], env, tmp_path, timeout=120)
        assert proc.returncode == 1, (label, proc.stderr)
        assert_one_line_error(proc, *words)
        assert not out.exists(), label              # no store: nothing was recorded
    # a TLS client showing no certificate at all: closed, nothing comes back
    answer = without_certificate(tls_cluster["port"], ours["ca.pem"])
    assert isinstance(answer, Exception) or answer == b"", answer
    assert counters(admin) == before        # no task reached the scheduler or the worker
    # the probe sees a task that does run
    assert admin.submit(sum, [1, 2], key="probe-sum").result() == 3
    ran = counters(admin)
    assert ran[0][0] > before[0][0] and ran[1] > before[1]
    assert any(p.startswith("probe") for p in ran[0][1]) and not any(
        p.startswith("probe") for p in before[0][1])


@pytest.mark.parametrize("flags, status, words", [
    (["--scheduler", "tls://127.0.0.1:1"], 2,
     ["a tls:// scheduler needs --tls-ca-file, --tls-cert and --tls-key",
      "missing: --tls-ca-file, --tls-cert, --tls-key"]),
    (["--scheduler", "tls://127.0.0.1:1", "--tls-ca-file", "{ca.pem}"], 2,
     ["missing: --tls-cert, --tls-key"]),
    (["--tls-cert", "{client.pem}"], 2, ["--tls-cert is for a tls:// scheduler",
                                         "the local cluster listens on 127.0.0.1 only"]),
    (["--scheduler", "tcp://127.0.0.1:1", "--tls-key", "{client.key}"], 2,
     ["--tls-key is for a tls:// scheduler, not --scheduler tcp://127.0.0.1:1",
      "write tls://127.0.0.1:1"]),
    (["--scheduler", "tls://127.0.0.1:1", "--tls-ca-file", "{missing.pem}", "--tls-cert",
      "{client.pem}", "--tls-key", "{client.key}"], 1,
     ["cannot read the TLS CA file", "missing.pem", "No such file"]),
    (["--scheduler", "tls://127.0.0.1:1", "--tls-ca-file", "{ca.pem}", "--tls-cert",
      "{.}", "--tls-key", "{client.key}"], 1, ["cannot read the TLS certificate", "directory"]),
    (["--scheduler", "tls://127.0.0.1:1", "--tls-ca-file", "{client.key}", "--tls-cert",
      "{client.pem}", "--tls-key", "{client.key}"], 1,
     ["the TLS CA file", "client.key is not a PEM certificate"]),
    (["--scheduler", "tls://127.0.0.1:1", "--tls-ca-file", "{ca.pem}", "--tls-cert",
      "{client.pem}", "--tls-key", "{client.pem}"], 1,
     ["the TLS key", "client.pem is not a PEM private key"]),
    (["--scheduler", "tls://127.0.0.1:1", "--tls-ca-file", "{ca.pem}", "--tls-cert",
      "{client.pem}", "--tls-key", "{node.key}"], 1,
     ["node.key and certificate", "it is not the key of the certificate"]),
    (["--scheduler", "tls://127.0.0.1:1", "--tls-ca-file", "{ca.pem}", "--tls-cert",
      "{client.pem}", "--tls-key", "{encrypted.key}"], 1,
     ["encrypted.key is encrypted", "Dask cannot ask for one"]),
])
def test_bad_tls_options_are_one_line_naming_the_flag_or_file(flags, status, words, pki,
                                                              tmp_path, capsys):
    ours = pki["ours"]
    folder = ours["ca.pem"].parent
    encrypted = folder / "encrypted.key"
    if not encrypted.exists():
        subprocess.run(["openssl", "pkey", "-in", ours["client.key"], "-aes256", "-passout",
                        "pass:secret", "-out", encrypted], check=True, timeout=30)
    args = [str(folder / f[1:-1]) if f.startswith("{") else f for f in flags]
    out = tmp_path / "out"
    # no cluster is started: the checks come first (the port 1 is never contacted)
    status_got = main(["sweep", "--scenario", "experiment", "--param", "plant.L=0.02",
                       "--engine", "inprocess", *args, "--out", str(out)])
    err = capsys.readouterr().err
    assert status_got == status, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cosim: "), err
    for word in words:
        assert word in lines[0], lines[0]
    assert not out.exists()


def test_the_client_security_requires_encryption_and_the_certificates(pki):
    ours = pki["ours"]
    security = tls_security(ours["ca.pem"], ours["client.pem"], ours["client.key"])
    assert security.require_encryption is True
    assert (security.tls_ca_file, security.tls_client_cert, security.tls_client_key) == tuple(
        str(ours[n]) for n in ("ca.pem", "client.pem", "client.key"))
    context = security.get_connection_args("client")["ssl_context"]
    assert context.verify_mode == ssl.CERT_REQUIRED
    # connect refuses a tls:// address without them, and them without one, before any I/O
    with pytest.raises(SweepError, match="needs a client certificate"):
        connect("tls://127.0.0.1:1")
    with pytest.raises(SweepError, match="for a tls:// scheduler, not tcp://127.0.0.1:1"):
        connect("tcp://127.0.0.1:1", security=security)
    with pytest.raises(SweepError, match="local cluster listens on 127.0.0.1 only"):
        connect(security=security)


def test_the_help_shows_tls(capsys):
    with pytest.raises(SystemExit) as exit:
        main(["sweep", "--help"])
    assert exit.value.code == 0
    text = capsys.readouterr().out
    assert "--scheduler tls://10.0.0.5:8786" in text and "tcp://10.0.0.5" not in text
    for flag in ("--tls-ca-file", "--tls-cert", "--tls-key"):
        assert f"{flag} " in text


@pytest.mark.dask
def test_the_local_cluster_listens_on_loopback_only():
    client, cluster = connect(workers=1)
    try:
        info = client.scheduler_info(n_workers=-1)
        addresses = [info["address"], cluster.scheduler_address]
        for worker, details in info["workers"].items():
            addresses += [worker, details["nanny"]]
        assert len(info["workers"]) == 1
        assert all(a.startswith(f"tcp://{LOOPBACK}:") for a in addresses), addresses
        # the scheduler and the nannies live in this process, the workers in their own
        pids = [os.getpid(), *client.run(os.getpid).values()]
        sockets = listening(pids)
        ports = {p for _, p in sockets}
        assert {port_of(a) for a in addresses} <= ports
        # the HTTP servers (health, metrics) too, the scheduler's not on Dask's 8787
        http = [cluster.scheduler.http_server.port] + [
            d["services"]["dashboard"] for d in info["workers"].values()]
        assert set(http) <= ports and 8787 not in http
        assert {ip for ip, _ in sockets} == {LOOPBACK}, sockets
    finally:
        client.close()
        cluster.close()
