"""``python -m cosim`` and the ``cosim`` command (see :mod:`cosim.cli`)."""

import ctypes
import os
import signal
import sys


def entry():
    """Run the command line and exit with its status.

    The command-line module is imported here, not at the top, so that a
    Ctrl-C while numpy, fmpy and matplotlib load is also reported as one line
    with status 130.
    """
    try:
        from .cli import main
        status = main()
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        print("cosim: interrupted", file=sys.stderr)
        status = 130
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # no traceback from a Ctrl-C at exit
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
