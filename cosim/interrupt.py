"""The command line's Ctrl-C: held while the packages load, raised once afterwards.

A ``KeyboardInterrupt`` raised in the middle of an import is not always a
``KeyboardInterrupt`` by the time it arrives: numpy turns one inside its C
extensions' import into an ``ImportError`` (status 1 and a page of advice),
and one inside a callback Python runs for itself (an import lock's weakref
callback, a ``__del__``) is printed as "Exception ignored" and lost. So while
:mod:`cosim.cli` and its packages load, a Ctrl-C is only noted
(:class:`HeldInterrupt`) and raised when the imports are done; from then on
:func:`raise_interrupt` raises it at once, and :func:`redeliver_lost` raises
again one that a callback swallowed.
"""

import signal
import sys


def raise_interrupt(signum, frame):
    """SIGINT handler: raise ``KeyboardInterrupt`` once, then ignore further Ctrl-C.

    One Ctrl-C is enough: a second one must not cut the clean-up short.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt


class HeldInterrupt:
    """SIGINT handler that only notes the Ctrl-C, for code that must not be interrupted."""

    def __init__(self):
        self.requested = False

    def __call__(self, signum, frame):
        self.requested = True

    def release(self):
        """Install :func:`raise_interrupt`; raise ``KeyboardInterrupt`` if a Ctrl-C was held."""
        signal.signal(signal.SIGINT, raise_interrupt)
        if self.requested:
            raise_interrupt(signal.SIGINT, None)


def redeliver_lost(unraisable, _default=sys.unraisablehook):
    """``sys.unraisablehook`` that sends a swallowed ``KeyboardInterrupt`` again.

    The exception was raised inside a callback whose exceptions Python ignores;
    a SIGALRM one millisecond later raises it again in the code that runs
    then. Any other unraisable exception goes to Python's default hook.
    """
    if (issubclass(unraisable.exc_type, KeyboardInterrupt)
            and hasattr(signal, "setitimer")):
        signal.signal(signal.SIGALRM, raise_interrupt)
        signal.setitimer(signal.ITIMER_REAL, 1e-3)
        return
    _default(unraisable)
