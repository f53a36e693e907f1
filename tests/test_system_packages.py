"""scripts/system_packages.sh: the full tier's Debian packages, named in one line when missing.

Run as a user who cannot install them (uid 65534 when the tests run as root), with
some of the tools hidden from ``command -v``: the check must stop, before anything
else runs, with one line naming exactly the missing packages and the command that
installs them.
"""

import os
import shutil
import subprocess

import pytest

from helpers import REPO

SCRIPT = REPO / "scripts" / "system_packages.sh"


def check(hidden):
    """Source the script with the tools ``hidden`` missing; run require_system_packages."""
    hide = " || ".join(f'[ "$2" = {tool} ]' for tool in hidden) or "false"
    # The script's text is given to bash, not its path: the other user may not read the
    # checkout (a clone in a private folder, e.g. of mktemp -d).
    code = (f"{SCRIPT.read_text()}\n"
            f'command() {{ if [ "$1" = -v ] && {{ {hide}; }}; then return 1; fi; '
            f'builtin command "$@"; }}\n'
            "require_system_packages\necho REACHED\n")
    prefix = []
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.fail("setpriv (util-linux) is needed to run the check as another user")
        prefix = [setpriv, "--reuid=65534", "--regid=65534", "--clear-groups"]
    return subprocess.run([*prefix, "bash", "-c", code], capture_output=True, text=True,
                          timeout=60, cwd="/")


#: Every package the check may name (the hidden tools' and those this machine may lack).
KNOWN = {"valgrind", "gcc-mingw-w64-x86-64", "openssl", "wine64", "libtbb12",
         "gcc-arm-none-eabi", "libnewlib-arm-none-eabi", "qemu-system-arm"}


def test_missing_packages_are_named_in_one_line_and_nothing_else_runs():
    proc = check(["valgrind", "x86_64-w64-mingw32-gcc", "openssl"])
    assert proc.returncode == 1 and "REACHED" not in proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    named = lines[0].split("Debian packages ", 1)[1].split(":", 1)[0].split()
    # the three hidden ones; the others only if this machine lacks them too
    assert {"valgrind", "gcc-mingw-w64-x86-64", "openssl"} <= set(named)
    assert set(named) <= KNOWN
    assert f"apt-get install {' '.join(named)}" in lines[0]


def test_the_target_toolchain_is_named_when_missing():
    # the processor-in-the-loop tests' cross compiler and emulator (tests/test_target.py)
    proc = check(["arm-none-eabi-gcc", "qemu-system-arm"])
    assert proc.returncode == 1 and "REACHED" not in proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    named = lines[0].split("Debian packages ", 1)[1].split(":", 1)[0].split()
    assert {"gcc-arm-none-eabi", "qemu-system-arm"} <= set(named) <= KNOWN


def test_nothing_missing_goes_on():
    # This machine has them (scripts/test.sh installed them, as root, before this run).
    proc = check([])
    assert proc.returncode == 0 and proc.stdout == "REACHED\n", proc.stderr
    assert proc.stderr == ""
