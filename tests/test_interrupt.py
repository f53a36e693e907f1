"""cosim.interrupt: a Ctrl-C held while the packages load, and one that a callback swallowed
delivered again. Each case in a fresh interpreter (they install signal handlers)."""

from helpers import run_python

HELD = """
import os, signal, sys
from cosim.interrupt import HeldInterrupt, raise_interrupt
held = HeldInterrupt()
signal.signal(signal.SIGINT, held)
os.kill(os.getpid(), signal.SIGINT)          # while held: noted, nothing raised
print("held", held.requested)
try:
    held.release()
except KeyboardInterrupt:
    print("raised on release")
print("then ignored", signal.getsignal(signal.SIGINT) is signal.SIG_IGN)
quiet = HeldInterrupt()
signal.signal(signal.SIGINT, quiet)
quiet.release()                              # no Ctrl-C held: nothing raised
print("installed", signal.getsignal(signal.SIGINT) is raise_interrupt)
"""

SWALLOWED = """
import signal, sys, time
from cosim.interrupt import raise_interrupt, redeliver_lost
if {hook}:
    sys.unraisablehook = redeliver_lost
signal.signal(signal.SIGINT, raise_interrupt)

class Callback:
    def __del__(self):                       # Python ignores what a __del__ raises
        raise KeyboardInterrupt
try:
    Callback()
    deadline = time.monotonic() + 0.5          # the redelivery comes after 1 ms
    while time.monotonic() < deadline:
        pass
    print("lost")
except KeyboardInterrupt:
    print("delivered")
"""


def test_a_held_ctrl_c_is_raised_once_the_imports_are_done():
    proc = run_python(HELD)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == ["held True", "raised on release", "then ignored True",
                                        "installed True"]


def test_a_ctrl_c_a_callback_swallowed_is_delivered_again():
    without = run_python(SWALLOWED.format(hook=False))
    assert without.returncode == 0 and without.stdout == "lost\n", without.stderr
    assert "Exception ignored" in without.stderr             # what Python does by itself
    hooked = run_python(SWALLOWED.format(hook=True))
    assert hooked.returncode == 0 and hooked.stdout == "delivered\n", hooked.stderr
    assert "Exception ignored" not in hooked.stderr
