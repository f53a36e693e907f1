"""Every runtime workaround of the FMUs for pythonfmu 0.7.0's C layer, in one file.

pythonfmu 0.7.0 (``pyproject.toml`` pins it) puts a C++ layer (``fmi2.cpp``,
``PySlaveInstance.cpp``) between the host and the slave's Python code. Where
that layer does something no plain FMI code can live with, the answer is
here, and :mod:`fmu_support.slave` reaches it only through a handful of
one-line hooks, each marked ``pythonfmu_070``:

1. **A Python exception frees the instance.** ``handle_py_exception`` logs
   the exception, returns ``fmi2Fatal`` and *drops one reference* to the
   slave instance, its class and its log queue, although it keeps using them
   and drops them again in ``fmi2FreeInstance``: the next call after an
   exception runs on a freed object and crashes the host (seen: a
   segmentation fault in fmpy). :meth:`CLayer.refusal` (called by
   :func:`fmu_support.slave.fmi_call` for every refused call but a refused
   step) gives the C layer the references it is about to drop
   (:func:`_keep_alive_for_host`), so the instance stays alive and unchanged
   whatever the host calls next. Only the pythonfmu binary drops those
   references, so this is done only when the C layer created the instance: it
   alone passes a ``logger`` argument (:attr:`CLayer.hosted`).
2. **Queued log messages are flushed while the exception is pending.** The C
   layer then runs Python code (the host's logger callback) with an exception
   set, which loses the exception and can corrupt memory. So
   :meth:`CLayer.refusal` empties the log queue first; its messages travel in
   the exception's text, which the C layer logs as ``fmi2Fatal`` with no
   category (a printf format there: ``%`` is doubled) or, when the host
   selected categories (the C layer drops a message without one), go to the
   host's logger directly, each with its category, the refusal with
   ``logStatusFatal``.
3. **fmi2Instantiate does not pass fmuGUID to Python.** The host's GUID cannot
   be checked; :func:`guid_problem` compares the GUID the build recorded in
   ``resources/model_guid.txt`` (``fmu_build/python_build.py``) with the
   modelDescription.xml the host unpacked next to ``resources``
   (:meth:`CLayer.instantiation_problem`; raised in ``__init__``, the C
   layer's fmi2Instantiate returns NULL with the text).
4. **The state (de)serialization is called on the class.** An exception there
   has no instance to protect and cannot be survived, so
   :func:`state_to_bytes` and :func:`state_from_bytes` never raise: they wrap
   :func:`fmu_support.saved_state.serialize_state` and
   :func:`~fmu_support.saved_state.deserialize_state`, and a bad buffer becomes
   a state that fmi2SetFMUstate refuses by name.
5. **fmi2SetDebugLogging is handled in C only.** The call returns ``fmi2OK``
   whatever the categories, stores ``loggingOn`` and the category list in the
   C layer's logger object, and then delivers a queued Python message only if
   its category is literally one of the listed names (an empty list: every
   message); the Python side never hears of the call. :class:`HostLogger`
   reads the selection from that object (its layout verified first), so that
   selecting ``logAll`` delivers everything (:meth:`CLayer.category`) and an
   unknown category is reported as an error naming it
   (:meth:`CLayer.report_unknown_categories`).

Build-time workarounds for the same version live with the build, not here:
the generated entry script (``fmu_build/python_build.py``'s
``ENTRY_TEMPLATE``: ``findClass``'s dropped reference to the module globals,
the ``sys.path`` entry added per instantiation, the use-after-free at process
exit) and the recording of ``model_guid.txt`` (``_repack``).

When pythonfmu is upgraded: check each of the problems above against the new
version (``tests/test_fmi_conformance.py`` and ``tests/test_robustness.py``
exercise them), delete this file, and turn the hooks in
:mod:`fmu_support.slave` into the plain calls: a refused call logs its text
and raises it (the non-hosted path of ``fmi_call``), ``__init__`` compares the
GUID pythonfmu passes, ``log`` sends the category it chose,
``_check_log_selection`` goes (or checks what ``fmi2SetDebugLogging``
passes), and ``_fmu_state_to_bytes``/``_fmu_state_from_bytes`` become
``serialize_state``/``deserialize_state``. Then drop the build-time
workarounds and ``model_guid.txt`` from ``fmu_build/python_build.py``.
pythonfmu3 0.3.4 (FMI 3.0) has problems 1 to 5 too, and more (measured in
docs/pythonfmu3.md): it is no way out.

The C logger's layout read by :class:`HostLogger` is the one of pythonfmu
0.7.0's ``Fmi2Logger`` built with GCC's libstdc++ on 64-bit Linux (vtable
pointer; ``bool debugLogging_``; ``std::string instanceName_``;
``std::vector<std::string> categories_``; ``const fmi2CallbackFunctions*
f_``). It is verified before anything else is read: the instance name stored
there must be the one pythonfmu passed to ``__init__``. If it is not (another
pythonfmu, another platform), :class:`HostLogger` reports ``known = False``
and the FMU falls back to tagging each message with its own category, which
the C layer then filters.
"""

from __future__ import annotations

import ctypes
import os
import struct
import sys
from xml.etree.ElementTree import parse

from pythonfmu.enums import Fmi2Status

from .saved_state import deserialize_state, not_a_state, serialize_state

__all__ = ["CLayer", "HostLogger", "guid_problem", "state_to_bytes", "state_from_bytes"]


class CLayer:
    """What one slave instance knows of the pythonfmu 0.7.0 C layer, and does for it.

    Parameters
    ----------
    kwargs : dict
        The keyword arguments of the slave's ``__init__`` (pythonfmu passes
        ``instance_name``, ``resources``, ``visible`` and ``logger``).

    Attributes
    ----------
    hosted : bool
        Whether the C layer created the instance (only it passes ``logger``);
        False for an instance a Python user or a test constructs directly.
    logger : HostLogger
        The host's log-category selection, read from the C layer.
    """

    def __init__(self, kwargs):
        self.hosted = "logger" in kwargs
        self._resources = str(kwargs.get("resources", ""))
        self.logger = HostLogger(kwargs.get("logger"), str(kwargs.get("instance_name", "")))
        self._reported_categories = ()

    def instantiation_problem(self):
        """Why fmi2Instantiate must fail (workaround 3), or None.

        Returns
        -------
        str or None
            The text of :func:`guid_problem` when hosted; None otherwise.
        """
        return guid_problem(self._resources) if self.hosted else None

    def category(self, category):
        """The category to send a message with (workaround 5).

        Parameters
        ----------
        category : str
            The message's own category.

        Returns
        -------
        str
            ``logAll`` when the host selected it (the C layer's exact-match
            filter would drop every other category), else ``category``.
        """
        return "logAll" if "logAll" in self.logger.selection()[1] else category

    def report_unknown_categories(self, declared):
        """Report, once per selection, categories the host selected that are not declared.

        ``fmi2SetDebugLogging`` never reaches Python and returns OK for any
        category (workaround 5): the report (status Error, category
        ``logStatusError``) goes to the host's logger directly, if logging is on.

        Parameters
        ----------
        declared : iterable of str
            The FMU's log categories.
        """
        if not self.logger.known:
            return
        on, selected = self.logger.selection()
        declared = list(declared)
        unknown = tuple(c for c in selected if c not in declared)
        if not unknown or unknown == self._reported_categories:
            return
        self._reported_categories = unknown
        text = (f"fmi2SetDebugLogging: unknown log categor{'ies' if len(unknown) > 1 else 'y'} "
                f"{', '.join(repr(c) for c in unknown)} (this FMU has: "
                f"{', '.join(declared)}); pythonfmu returned fmi2OK and ignores "
                f"{'them' if len(unknown) > 1 else 'it'}")
        if on:
            self.logger.deliver(Fmi2Status.error, "logStatusError", text.replace("%", "%%"))

    def refusal(self, slave, text):
        """Prepare ``slave`` for raising the refusal ``text`` into the C layer (workarounds 1, 2).

        Empties the slave's log queue, gives the C layer the references its
        exception handling will drop, and delivers the queued messages and the
        refusal to the host's logger directly if the host selected categories.

        Parameters
        ----------
        slave : pythonfmu.Fmi2Slave
            The instance whose call is refused.
        text : str
            The refusal, naming the call and what was wrong.

        Returns
        -------
        str
            The text of the exception to raise now (a printf format: ``%``
            doubled): the refusal, preceded by the queued messages unless they
            were delivered directly.
        """
        queued = list(slave.log_queue)
        slave.log_queue.clear()
        _keep_alive_for_host(slave)
        refusal = text.replace("%", "%%")
        if self._deliver_directly(queued, refusal):
            return refusal
        return " | ".join([m.msg for m in queued] + [refusal])

    def _deliver_directly(self, messages, refusal):
        # With categories selected, send the refusal and the messages queued before
        # it to the host with their categories. False: not possible.
        host = self.logger
        on, selected = host.selection()
        if not (on and selected and host.known):
            return False
        for m in messages:
            cat = "logAll" if "logAll" in selected else m.category
            if cat in selected:
                host.deliver(m.status, cat, m.msg)
        cat = "logAll" if "logAll" in selected else "logStatusFatal"
        if cat in selected:
            host.deliver(Fmi2Status.fatal, cat, refusal)
        return True


def _keep_alive_for_host(slave):
    # pythonfmu's handle_py_exception decrefs these three objects once more
    # than it increfed them; give it the references it will drop.
    for obj in (type(slave), slave, slave.log_queue):
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))


def guid_problem(resources):
    """Text naming a GUID mismatch between this FMU's build and its modelDescription.xml.

    pythonfmu 0.7.0 does not pass ``fmi2Instantiate``'s ``fmuGUID`` to Python,
    so the host's GUID cannot be checked. What can be checked: the build wrote
    the GUID of its modelDescription.xml into ``resources/model_guid.txt``; the
    modelDescription.xml the host unpacked next to ``resources`` must carry
    the same one, else the description and the code are from different builds.

    Parameters
    ----------
    resources : str
        The resources folder pythonfmu passes to the slave.

    Returns
    -------
    str or None
        None if they agree, or if either file is missing (nothing to compare).
    """
    try:
        with open(os.path.join(resources, "model_guid.txt"), encoding="utf-8") as f:
            built = f.read().strip()
        described = parse(os.path.join(os.path.dirname(os.path.abspath(resources)),
                                       "modelDescription.xml")).getroot().get("guid")
    except (OSError, ValueError, SyntaxError):
        return None
    if described == built:
        return None
    return (f"fmi2Instantiate: GUID mismatch: modelDescription.xml next to this FMU's resources "
            f"has guid {described!r}, but this FMU was built with guid {built!r} (the model "
            f"description and the code are from different builds; use the FMU as built)")


def state_to_bytes(state):
    """:func:`~fmu_support.saved_state.serialize_state` that never raises (workaround 4).

    Parameters
    ----------
    state : object
        What ``fmi2GetFMUstate`` gave out.

    Returns
    -------
    bytes
        The serialized state, or ``b"{}"`` (a state fmi2SetFMUstate refuses)
        if it cannot be serialized.
    """
    try:
        return serialize_state(state)
    except Exception:
        return b"{}"


def state_from_bytes(data):
    """:func:`~fmu_support.saved_state.deserialize_state` that never raises (workaround 4).

    Parameters
    ----------
    data : object
        The bytes the host passed to ``fmi2DeSerializeFMUstate``.

    Returns
    -------
    dict
        The state, or a :func:`~fmu_support.saved_state.not_a_state` naming
        why the bytes are not one.
    """
    try:
        return deserialize_state(data)
    except Exception as exc:
        return not_a_state(f"the bytes are not a serialized state of this FMU ({exc})")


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
