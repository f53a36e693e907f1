"""``python -m cosim`` and the ``cosim`` command (see :mod:`cosim.cli`).

What a Ctrl-C gives depends only on whether cosim's own code runs yet:

- from this module's first statements on: ``cosim: interrupted`` on stderr,
  status 130, the previous results as they were;
- before them, while the interpreter starts and imports its site packages
  (the first 20 to 60 ms of the process on an idle machine), Python's own
  rule applies: the process is ended by SIGINT (a shell's ``$?`` is 130 all
  the same), after a ``KeyboardInterrupt`` traceback if Python had already
  installed its handler. Nothing of cosim has run, so nothing is written.
"""

import signal

from .interrupt import HeldInterrupt, redeliver_lost

# Installed at import, before anything else loads: the window left to Python's
# own handler is the import of this module only.
_held = HeldInterrupt()
if __name__ in ("__main__", "cosim.__main__"):
    signal.signal(signal.SIGINT, _held)

import ctypes  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402


def entry():
    """Run the command line and exit with its status (130 after a Ctrl-C at any moment).

    The command-line module is imported here, not at the top, with a Ctrl-C
    held until its packages (numpy, scipy, fmpy) have loaded
    (:mod:`cosim.interrupt` says why); then it is raised, and the command
    reports it as one line with status 130. The status is decided inside the
    ``try``: a Ctrl-C just as the command returns is an interruption too,
    never a traceback.
    """
    signal.signal(signal.SIGINT, _held)
    sys.unraisablehook = redeliver_lost
    try:
        from .cli import main
        _held.release()
        status = main()
        signal.signal(signal.SIGINT, signal.SIG_IGN)   # no traceback from a Ctrl-C at exit
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        print("cosim: interrupted", file=sys.stderr)
        status = 130
    if status == 130:
        _exit_interrupted()
    sys.exit(status)


def _exit_interrupted():
    # CPython remembers a KeyboardInterrupt that left code run by exec() of a string
    # (as scipy's imports do) and then ends the process by SIGINT, whatever status
    # sys.exit gave: forget it (Python <= 3.11 exports the flag), or leave at once.
    try:
        ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt").value = 0
    except (ValueError, AttributeError):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    sys.exit(130)


if __name__ == "__main__":
    entry()
