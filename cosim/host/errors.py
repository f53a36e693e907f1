"""The FMI host's exceptions and its Ctrl-C guard, without fmpy.

:class:`FmuCallError` (a failed FMI call, its text the FMU's own message) and
:class:`FmuFileError` (a file that is not a usable FMU) are what the command
line catches; :func:`interrupts_deferred` holds Ctrl-C back while FMU code or
a write runs. They live here, apart from :mod:`cosim.host.fmi` (which
re-exports them), so that a caller can name them without importing fmpy and
numpy: every ``cosim`` command starts by importing them.
"""

from __future__ import annotations

import ast
import contextlib
import re
import signal
import threading

__all__ = ["FmuCallError", "FmuFileError", "fmu_message", "interrupts_deferred"]

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


# pythonfmu 0.7.0 logs a Python exception raised in an FMI call as
# "Fatal py exception encountered: [setReal] PyObject_CallMethod FmuUsageError('...')";
# the FMU's own message is the exception's argument.
_PY_EXCEPTION = re.compile(r"Fatal py exception encountered:\s*\[(?P<call>\w+)\]\s*"
                           r"(?:PyObject_CallMethod\s*)?(?P<type>\w+)\((?P<args>.*)\)\s*$", re.S)


def fmu_message(line):
    """The FMU's own words in one log line, without the status tag and pythonfmu's wrapping.

    Parameters
    ----------
    line : str
        A log line as collected by :class:`FmuInstance` (``"[Fatal] ..."``).

    Returns
    -------
    str
        E.g. ``"T_u = -1.0 s must be finite and > 0"`` for pythonfmu's
        ``"[Fatal] Fatal py exception encountered: [setReal] PyObject_CallMethod
        FmuUsageError('set_real: fmi2SetReal: T_u = -1.0 s must be finite and > 0')"``.
    """
    text = re.sub(r"^\[\w+\]\s*", "", line.strip())
    match = _PY_EXCEPTION.search(text)
    if match:
        try:
            args = ast.literal_eval(f"({match['args']},)") if match["args"] else ()
        except (ValueError, SyntaxError):
            args = (match["args"],)
        inner = str(args[0]) if len(args) == 1 else ", ".join(map(str, args)) or match["type"]
        if match["type"] not in ("FmuUsageError", "StepRefused", "ValueError"):
            inner = f"{match['type']}: {inner}"
        # The project's FMUs send the queued log messages along, joined by " | ", and
        # prefix the Python method and the FMI call: keep the FMU's own words.
        pieces = []
        for piece in (text[:match.start()] + inner).split(" | "):
            piece = re.sub(r"^[a-z_]+: (?=fmi2)", "", piece.strip())
            piece = re.sub(r"^(?:[a-z]+_[a-z_]+|fmi2\w+): ", "", piece)
            if piece and piece not in pieces:
                pieces.append(piece)
        text = "; ".join(pieces)
    return " ".join(text.replace("%%", "%").split())


class FmuCallError(RuntimeError):
    """An FMI call failed (see the module docs for which statuses count).

    The text is one line: ``"<instance>: <call> at t = <time> s failed (<status>): <the
    FMU's own message>"``.

    Attributes
    ----------
    instance : str
        Instance name of the FMU.
    call : str
        FMI function that failed.
    time : float or None
        Simulation time of the call [s].
    status : int
        FMI status code.
    log : list of str
        Log messages of the instance up to the failure, as the FMU sent them.
    message : str
        The FMU's own explanation (its last error messages, unwrapped).
    """

    def __init__(self, instance, call, time, status, log):
        self.instance, self.call, self.time, self.status, self.log = instance, call, time, status, log
        where = "" if time is None else f" at t = {time:.6g} s"
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        problems = [m for m in log if not m.startswith(("[OK]", "[Warning]"))] or log
        parts = []
        for line in problems[-3:]:
            piece = fmu_message(line)
            if piece and piece not in parts:
                parts.append(piece)
        self.message = "; ".join(parts) if parts else "the FMU logged nothing"
        super().__init__(f"{instance}: {call}{where} failed ({label}): {self.message}")


class FmuFileError(ValueError):
    """A file that is not a usable FMU; the text names the file and what is wrong."""


@contextlib.contextmanager
def interrupts_deferred():
    """Hold Ctrl-C (SIGINT) back while FMU code runs; raise it at safe points.

    A pythonfmu FMU runs Python code inside the FMI calls and fmpy's logger
    callback. A KeyboardInterrupt raised there becomes ``fmi2Fatal`` (and
    pythonfmu then releases objects it goes on using) or is swallowed by
    ctypes with a traceback. Inside this block SIGINT only sets a flag; the
    yielded ``check()`` raises the interrupt from the master's own code, and
    leaving the block raises it if it is still pending. Outside the main
    thread (where no signal handler can be set) it does nothing.

    Yields
    ------
    callable
        ``check()``: raise the pending interrupt, if any (cheap: one list test).
    """
    if threading.current_thread() is not threading.main_thread():
        yield lambda: None
        return
    pending = []
    previous = signal.getsignal(signal.SIGINT)

    def hold(signum, frame):
        pending.append(signum)

    def deliver():
        signal.signal(signal.SIGINT, previous)
        if callable(previous):
            previous(signal.SIGINT, None)       # the default handler raises KeyboardInterrupt
        elif previous != signal.SIG_IGN:
            raise KeyboardInterrupt

    def check():
        if pending:
            pending.clear()
            deliver()

    signal.signal(signal.SIGINT, hold)
    try:
        yield check
    finally:
        if signal.getsignal(signal.SIGINT) is hold:
            signal.signal(signal.SIGINT, previous)
    if pending:
        deliver()
