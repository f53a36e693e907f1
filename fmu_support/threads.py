"""Keep the BLAS library of the process at one thread.

The FMUs and the co-simulation master multiply 4x4 and 20x4 matrices
thousands of times per simulated second. OpenBLAS may hand such a product to
its worker threads, which then spin waiting for the next one: on an idle
2-core machine that costs little, on a busy one the spinning threads compete
with the simulation for the cores (measured: the real-time factor of the
closed loop fell from about 110 to 13 with two busy processes, and to 54
with ``OPENBLAS_NUM_THREADS=1``). One thread is always enough here.

The limit applies to the whole process, as thread pools do; a pythonfmu FMU
runs inside its host's Python, so loading one of the FMUs limits the host's
BLAS too. threadpoolctl is used when the host has it; without it the
OpenBLAS libraries loaded into the process are found in ``/proc/self/maps``
(Linux) and limited through their own C function. Without either it does
nothing: the results are the same, only slower on a busy machine.
"""

from __future__ import annotations

import ctypes
import os

__all__ = ["limit_blas_threads", "blas_threads"]

# Exported names of OpenBLAS's thread-count setter in the builds numpy and
# scipy ship (plain, and the prefixed 32/64-bit-integer "scipy_openblas" wheels).
_SETTERS = ("openblas_set_num_threads", "openblas_set_num_threads64_",
            "scipy_openblas_set_num_threads", "scipy_openblas_set_num_threads64_")
_GETTERS = tuple(name.replace("set_", "get_") for name in _SETTERS)

_limited = set()        # sets of OpenBLAS files already limited by this copy of the module


def _openblas_files():
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as maps:
            paths = {line.split(None, 5)[-1].strip() for line in maps if "openblas" in line.lower()}
    except OSError:
        return []
    return sorted(p for p in paths if os.path.isfile(p))


def _symbol(path, names):
    try:
        lib = ctypes.CDLL(path, mode=getattr(os, "RTLD_NOLOAD", 0) | ctypes.RTLD_GLOBAL)
    except OSError:
        return None
    for name in names:
        fn = getattr(lib, name, None)
        if fn is not None:
            return fn
    return None


def limit_blas_threads(threads=1, recheck=False):
    """Limit every BLAS library loaded into this process to ``threads`` threads.

    Parameters
    ----------
    threads : int
        Maximum number of BLAS threads.
    recheck : bool
        Look for newly loaded libraries even if this copy of the module has
        limited the process before (the check reads ``/proc/self/maps``,
        about 0.3 ms); without it, later calls do nothing (about 0.1 us).
        Another copy of this module (e.g. in a second FMU) checks again.

    Returns
    -------
    int
        How many libraries were newly limited.
    """
    if _limited and not recheck:
        return 0
    files = frozenset(_openblas_files())
    if files in _limited:
        return 0
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        threadpool_limits = None
    if threadpool_limits is not None:
        threadpool_limits(threads, user_api="blas")
    else:
        for path in files:
            fn = _symbol(path, _SETTERS)
            if fn is not None:
                fn.argtypes = [ctypes.c_int]
                fn(int(threads))
    new = len(files - set().union(*_limited)) if _limited else len(files)
    _limited.add(files)
    return new


def blas_threads():
    """``{library file: thread count}`` of the OpenBLAS libraries in this process."""
    out = {}
    for path in _openblas_files():
        fn = _symbol(path, _GETTERS)
        if fn is not None:
            fn.restype = ctypes.c_int
            out[path] = int(fn())
    return out
