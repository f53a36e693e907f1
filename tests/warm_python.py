"""Code run in a new process forked from a warm interpreter: a fresh interpreter's isolation
without its start-up.

The conformance tests run each FMU in a process of its own, so that a call that
crashes the host fails one test instead of ending the test run. A fresh
interpreter per test pays Python's start and numpy's, scipy's and fmpy's
imports (about 1.5 s of CPU) every time. Here one server process per test
process imports those libraries once, and forks a child per piece of code: the
child starts from that state (no FMU loaded, no project module imported: the
pythonfmu FMUs import their own packaged copies), runs the code as ``__main__``,
runs the ``atexit`` handlers and exits with the status ``python -c`` would give.
A crash ends the child only (``returncode`` is then minus the signal, as for
``subprocess``). BLAS is pinned to one thread in the server so that no thread
pool exists when it forks.

Tests that check what a fresh interpreter imports or how it starts use
:func:`helpers.run_python` instead.
"""

import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

#: The server: imports the libraries, then forks a child per request (one JSON line on
#: stdin: code, timeout, output files) and answers one JSON line with the exit status.
SERVER = r'''
import atexit, json, os, signal, sys, time, traceback
import numpy, scipy.linalg, scipy.optimize, fmpy, fmpy.fmi2, fmpy.validation   # noqa: F401

requests, answers = sys.stdin, os.fdopen(os.dup(1), "w")
null = os.open(os.devnull, os.O_RDONLY)
for line in requests:
    job = json.loads(line)
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        os.dup2(null, 0)
        for fd, path in ((1, job["stdout"]), (2, job["stderr"])):
            out = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            os.dup2(out, fd)
            os.close(out)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        status = 0
        try:
            exec(compile(job["code"], "<string>", "exec"), {"__name__": "__main__"})
        except SystemExit as exc:
            code = exc.code
            status = code if isinstance(code, int) else (0 if code is None else 1)
            if not isinstance(code, int) and code is not None:
                print(code, file=sys.stderr)
        except BaseException:
            traceback.print_exc()
            status = 1
        try:
            atexit._run_exitfuncs()
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(status)
    deadline = time.monotonic() + job["timeout"]
    done, wait_status = os.waitpid(pid, os.WNOHANG)
    while not done and time.monotonic() < deadline:
        time.sleep(0.002)
        done, wait_status = os.waitpid(pid, os.WNOHANG)
    if not done:                                    # still running: out of time
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        answer = {"timeout": True}
    elif os.WIFSIGNALED(wait_status):
        answer = {"returncode": -os.WTERMSIG(wait_status)}
    else:
        answer = {"returncode": os.WEXITSTATUS(wait_status)}
    answers.write(json.dumps(answer) + "\n")
    answers.flush()
'''


class WarmPython:
    """One server process (started on first use) that forks a child per :meth:`run`."""

    def __init__(self):
        self._server = None
        self._folder = Path(tempfile.mkdtemp(prefix="warm_python_"))
        self._count = 0

    def _start(self):
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
                   MKL_NUM_THREADS="1")
        self._server = subprocess.Popen([sys.executable, "-u", "-c", SERVER], text=True,
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        env=env)

    def run(self, code, timeout=120):
        """Run ``code`` in a forked child; return a ``subprocess.CompletedProcess``.

        Raises ``subprocess.TimeoutExpired`` (the child killed) after ``timeout`` s.
        """
        if self._server is None or self._server.poll() is not None:
            self._start()
        self._count += 1
        out = self._folder / f"{self._count}.out"
        err = self._folder / f"{self._count}.err"
        code = textwrap.dedent(code)
        job = {"code": code, "timeout": timeout, "stdout": str(out), "stderr": str(err)}
        self._server.stdin.write(json.dumps(job) + "\n")
        self._server.stdin.flush()
        answer = self._server.stdout.readline()
        if not answer:
            raise RuntimeError("the warm interpreter's server died")
        answer = json.loads(answer)
        stdout = out.read_text(errors="replace") if out.exists() else ""
        stderr = err.read_text(errors="replace") if err.exists() else ""
        out.unlink(missing_ok=True)
        err.unlink(missing_ok=True)
        args = [sys.executable, "-c", code]
        if answer.get("timeout"):
            raise subprocess.TimeoutExpired(args, timeout, stdout, stderr)
        return subprocess.CompletedProcess(args, answer["returncode"], stdout, stderr)

    def close(self):
        """Stop the server; remove its output folder."""
        if self._server is not None and self._server.poll() is None:
            self._server.stdin.close()
            try:
                self._server.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self._server.kill()
                self._server.wait()
        self._server = None
        for path in self._folder.glob("*"):
            path.unlink()
        self._folder.rmdir()


_shared = None


def run_warm(code, timeout=120):
    """:meth:`WarmPython.run` on this test process's one server (started on first use,
    stopped when the process exits)."""
    global _shared
    if _shared is None:
        import atexit
        _shared = WarmPython()
        atexit.register(_shared.close)
    return _shared.run(code, timeout)
