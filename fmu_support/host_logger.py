"""What the host selected with ``fmi2SetDebugLogging``, read from pythonfmu's C layer.

pythonfmu 0.7.0 handles ``fmi2SetDebugLogging`` in C++ only: the call returns
``fmi2OK`` whatever the categories, stores ``loggingOn`` and the category list
in its logger object, and then delivers a queued Python message only if its
category is literally one of the listed names (an empty list: every message).
The Python side never hears of the call. It does get the address of that
logger object (the ``logger`` argument of the slave's ``__init__``), so this
module reads the selection from there, and can hand a message to the host's
logger callback directly (bypassing the C layer's filter).

The object's layout is the one of pythonfmu 0.7.0's ``Fmi2Logger`` built with
GCC's libstdc++ on 64-bit Linux (vtable pointer; ``bool debugLogging_``;
``std::string instanceName_``; ``std::vector<std::string> categories_``;
``const fmi2CallbackFunctions* f_``). It is verified before anything else is
read: the instance name stored there must be the one pythonfmu passed to
``__init__``. If it is not (another pythonfmu, another platform),
:class:`HostLogger` reports ``known = False`` and the FMU falls back to tagging
each message with its own category, which the C layer then filters.
"""

from __future__ import annotations

import ctypes
import struct
import sys

__all__ = ["HostLogger"]

# Offsets in pythonfmu 0.7.0's Fmi2Logger (linux64, libstdc++).
_DEBUG, _NAME, _CATEGORIES, _CALLBACKS, _SIZE = 8, 16, 48, 72, 80
_STRING = 32            # sizeof(std::string): data pointer, length, 16-byte buffer
_MAX_CATEGORIES = 64

_LOGGER_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                              ctypes.c_char_p, ctypes.c_char_p)


class _Callbacks(ctypes.Structure):
    # fmi2CallbackFunctions (FMI 2.0, fmi2FunctionTypes.h)
    _fields_ = [("logger", ctypes.c_void_p), ("allocateMemory", ctypes.c_void_p),
                ("freeMemory", ctypes.c_void_p), ("stepFinished", ctypes.c_void_p),
                ("componentEnvironment", ctypes.c_void_p)]


def _read_string(address):
    data, length = struct.unpack("QQ", ctypes.string_at(address, 16))
    if not 0 <= length <= 4096 or data == 0:
        raise ValueError("not a std::string")
    return ctypes.string_at(data, length).decode("utf-8", "replace")


class HostLogger:
    """Read-only view of pythonfmu's C++ logger of one instance.

    Parameters
    ----------
    address : int or None
        The ``logger`` argument pythonfmu passes to the slave's ``__init__``.
    instance_name : str
        The ``instance_name`` argument, used to verify the layout.
    """

    def __init__(self, address, instance_name):
        self.address = None
        self._name = instance_name.encode("utf-8", "replace")
        if (isinstance(address, int) and address > 0 and sys.platform.startswith("linux")
                and sys.maxsize > 2**32 and self._layout_matches(address, instance_name)):
            self.address = address

    @staticmethod
    def _layout_matches(address, instance_name):
        try:
            from pythonfmu import __version__
            if __version__ != "0.7.0":
                return False
            return _read_string(address + _NAME) == instance_name
        except Exception:
            return False

    @property
    def known(self):
        """Whether the selection can be read (the layout was verified)."""
        return self.address is not None

    def selection(self):
        """``(logging_on, categories)`` as the host last set them.

        Returns
        -------
        logging_on : bool
        categories : tuple of str
            Empty: every category. ``(True, ())`` if the selection is unknown.
        """
        if self.address is None:
            return True, ()
        a = self.address
        on = ctypes.string_at(a + _DEBUG, 1) != b"\x00"
        begin, end = struct.unpack("QQ", ctypes.string_at(a + _CATEGORIES, 16))
        count = (end - begin) // _STRING
        if end < begin or (end - begin) % _STRING or count > _MAX_CATEGORIES:
            return on, ()
        return on, tuple(_read_string(begin + i * _STRING) for i in range(count))

    def deliver(self, status, category, message):
        """Call the host's logger callback now, past the C layer's category filter.

        Returns False (and delivers nothing) if the layout is unknown.
        """
        if self.address is None:
            return False
        (pointer,) = struct.unpack("Q", ctypes.string_at(self.address + _CALLBACKS, 8))
        if not pointer:
            return False
        callbacks = _Callbacks.from_address(pointer)
        if not callbacks.logger:
            return False
        _LOGGER_FN(callbacks.logger)(callbacks.componentEnvironment, self._name, int(status),
                                     category.encode("utf-8"), message.encode("utf-8", "replace"))
        return True
