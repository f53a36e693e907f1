"""The engine ``c``: the master's closed loop in C over the native FMUs, a scenario per call.

The two-FMU route (:func:`cosim.host.fmus.run_cosim`) makes several FMI calls
per 5 ms plant step from Python, each through ctypes: a 5 s run costs 6-30 ms,
about 15-40 times its physics. This engine makes the same calls, in the same
order with the same arguments, from C (``cosim/host/native/cosim_loop.c``, the
library ``cosim_loop`` that ``scripts/build_fmus.py`` builds beside the native
FMUs), on the very FMU binaries that fmpy loaded: one ctypes call per run, every
sample written into a numpy buffer. The same binaries and the same calls give
the same numbers, bit for bit (``tests/test_engine_c.py`` compares both routes
over the shipped studies).

What the engine takes: native FMUs only (a pythonfmu FMU runs the host's
Python inside each call: nothing to gain, so it is refused), closed loops only
(a controller; an open-loop run goes through :class:`cosim.host.engines.FmuEngine`).
A refusal of an FMU is raised as :class:`cosim.host.fmi.FmuCallError` with the
text the Python master gives (the instance, the call, the time, the status and
the FMU's own log lines); input this engine cannot take (a run longer than
:attr:`LoopLibrary.max_ticks` plant steps, a buffer too small for the run) as
:class:`LoopInputError`, a ValueError, naming it.
"""

from __future__ import annotations

import ctypes
import shutil
import tempfile
import weakref
from pathlib import Path

import numpy as np

from .errors import FmuCallError
from .interface import CONTROLLER_DIAGNOSTICS, MEASUREMENTS, PLANT_OUTPUTS, check_roles, \
    controller_outputs

__all__ = ["LoopLibrary", "CEngine", "LoopInputError", "FUNCTIONS", "CODES"]

#: The FMI functions the loop calls, in the order of the C struct ClFunctions.
FUNCTIONS = ("fmi2Instantiate", "fmi2FreeInstance", "fmi2SetupExperiment",
             "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
             "fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean", "fmi2GetReal",
             "fmi2GetInteger", "fmi2GetBoolean", "fmi2DoStep")
#: The C enumerators the host uses (their values come from the library, cl_code).
CODES = ("CL_OK", "CL_REFUSED", "CL_BAD_INPUT", "CL_PLANT", "CL_CONTROLLER", "CL_REAL",
         "CL_INTEGER", "CL_BOOLEAN")


class LoopInputError(ValueError):
    """A run the C loop cannot take (too long, a buffer too small); the text says which."""


_uint_p = ctypes.POINTER(ctypes.c_uint)
_int_p = ctypes.POINTER(ctypes.c_int)
_double_p = ctypes.POINTER(ctypes.c_double)


class _Functions(ctypes.Structure):
    _fields_ = [(name, ctypes.c_void_p) for name in FUNCTIONS]


class _List(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int), ("vr", _uint_p), ("type", _int_p)]


class _Fmu(ctypes.Structure):
    _fields_ = [("fmi", _Functions), ("instance_name", ctypes.c_char_p),
                ("guid", ctypes.c_char_p), ("resource_location", ctypes.c_char_p),
                ("n_sets", ctypes.c_int), ("set_type", _int_p), ("set_count", _int_p),
                ("param_vr", _uint_p), ("param_real", _double_p), ("param_int", _int_p)]


class _Run(ctypes.Structure):
    _fields_ = [("plant", _Fmu), ("controller", _Fmu), ("T_plant", ctypes.c_double),
                ("T_y", ctypes.c_double), ("start_time", ctypes.c_double),
                ("stop_time", ctypes.c_double), ("n_ticks", ctypes.c_longlong),
                ("ratio", ctypes.c_int), ("delay_ticks", ctypes.c_int),
                ("plant_u", ctypes.c_uint), ("outputs", _List), ("n_meas", ctypes.c_int),
                ("meas_from", _int_p), ("meas_vr", _uint_p), ("commands", _List),
                ("diagnostics", _List)]


class LoopLibrary:
    """The loaded ``cosim_loop`` library.

    Parameters
    ----------
    path : path-like
        The library file (``scripts/build_fmus.py`` writes it into
        ``build/fmus/native/``: :func:`fmu_build.catalogue.loop_library_path`).

    Raises
    ------
    FileNotFoundError
        No such file.
    OSError
        Not a loadable library of this platform.
    """

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"no C loop library at {self.path}; build it with python "
                                    f"scripts/build_fmus.py")
        self._dll = ctypes.CDLL(str(self.path))
        self._dll.cl_max_ticks.restype = ctypes.c_longlong
        self._dll.cl_max_ticks.argtypes = []
        self._dll.cl_message_size.restype = ctypes.c_size_t
        self._dll.cl_message_size.argtypes = []
        self._dll.cl_run_size.restype = ctypes.c_size_t
        self._dll.cl_run_size.argtypes = []
        size = int(self._dll.cl_message_size())

        class Result(ctypes.Structure):
            _fields_ = [("status", ctypes.c_int), ("instance", ctypes.c_int),
                        ("fmi_status", ctypes.c_int), ("time", ctypes.c_double),
                        ("call", ctypes.c_char * 40), ("message", ctypes.c_char * size)]

        self._dll.cl_result_size.restype = ctypes.c_size_t
        self._dll.cl_result_size.argtypes = []
        # The structs' layout is the C one, or nothing runs.
        for name, struct in (("cl_run_size", _Run), ("cl_result_size", Result)):
            if getattr(self._dll, name)() != ctypes.sizeof(struct):
                raise OSError(f"{self.path}: {name}() = {getattr(self._dll, name)()} bytes, "
                              f"this module's struct has {ctypes.sizeof(struct)}: another "
                              f"version of cosim_loop.c (rebuild with python "
                              f"scripts/build_fmus.py)")
        self.Result = Result
        self._run = self._dll.cl_run
        self._run.restype = ctypes.c_int
        self._run.argtypes = [ctypes.POINTER(_Run), _double_p, ctypes.c_size_t,
                              ctypes.POINTER(Result)]
        #: The longest run the loop takes, in plant steps.
        self.max_ticks = int(self._dll.cl_max_ticks())
        self._dll.cl_code.restype = ctypes.c_int
        self._dll.cl_code.argtypes = [ctypes.c_char_p]
        #: The C enumerators by name (:data:`CODES`).
        self.codes = {name: int(self._dll.cl_code(name.encode())) for name in CODES}
        if min(self.codes.values()) < 0:
            raise OSError(f"{self.path} lacks {[n for n, c in self.codes.items() if c < 0]}: "
                          f"another version of cosim_loop.c (rebuild with python "
                          f"scripts/build_fmus.py)")
        #: The FMI types by fmpy's name, as the loop's codes.
        self.types = {"Real": self.codes["CL_REAL"], "Integer": self.codes["CL_INTEGER"],
                      "Boolean": self.codes["CL_BOOLEAN"]}
        self.roles = {self.codes["CL_PLANT"]: "plant", self.codes["CL_CONTROLLER"]: "controller"}

    def run(self, run, out, capacity):
        """``cl_run``: run ``run`` (a ``_Run``) into ``out`` (capacity doubles); the Result."""
        result = self.Result()
        self._run(ctypes.byref(run), out, capacity, ctypes.byref(result))
        return result

    @classmethod
    def from_bytes(cls, data, name):
        """The library from its file's bytes: file ``name`` of a temp folder, removed at exit."""
        folder = tempfile.mkdtemp(prefix="cosim-loop-")
        path = Path(folder) / name
        path.write_bytes(data)
        lib = cls(path)
        weakref.finalize(lib, shutil.rmtree, folder, ignore_errors=True)
        return lib


def _array(c_type, values):
    return (c_type * max(1, len(values)))(*values)


class _Side:
    """One FMU of the loop: its functions from the library fmpy loaded, its variables."""

    def __init__(self, fmu, role, types):
        md = fmu.model_description
        self._types = types
        if md.coSimulation is not None and md.coSimulation.needsExecutionTool:
            raise ValueError(f"{fmu.path.name} is a pythonfmu build (it needs the host's "
                             f"Python): the engine c steps native FMUs only; run it with the "
                             f"engine fmu")
        self.fmu, self.role = fmu, role
        # One library handle of the FMU's own, kept as long as the FMU (fmpy loads it).
        self._slave = fmu._take_library(f"{role}-c")
        dll = self._slave.dll
        self.functions = _Functions(*[ctypes.cast(getattr(dll, name), ctypes.c_void_p).value
                                      for name in FUNCTIONS])
        self.name = role.encode()
        self.guid = md.guid.encode()
        self.resources = Path(fmu.unzipdir, "resources").as_uri().encode()
        self._vars = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
        self._layouts = {}          # parameter names -> the set calls' fixed arrays

    def check_loaded(self):
        """ValueError if the FMU was cleaned up: its functions are gone with its library."""
        if not any(slave is self._slave for slave in self.fmu._loaded):
            raise ValueError(f"{self.fmu.path.name} was cleaned up (ExtractedFmu.cleanup): "
                             f"the engine c cannot call its unloaded library")

    def lookup(self, name):
        try:
            return self._vars[name]
        except KeyError:
            known = ", ".join(sorted(self._vars))
            raise KeyError(f"{self.role} has no variable {name!r}; it has: {known}") from None

    def list(self, names):
        """A _List of the named variables and the arrays it points to."""
        refs = [self.lookup(n) for n in names]
        for name, (_, kind) in zip(names, refs):
            if kind not in self._types:
                raise ValueError(f"{self.role}: {name} is a {kind}; the loop reads numbers only")
        vr = _array(ctypes.c_uint, [r[0] for r in refs])
        kinds = _array(ctypes.c_int, [self._types[r[1]] for r in refs])
        return _List(len(refs), vr, kinds), (vr, kinds)

    def _layout(self, names):
        """The set calls of parameters ``names`` (in order): the arrays that depend on names only.

        As :meth:`cosim.host.fmi.FmuInstance.set` sets them: one call per type, the
        types in the order of their first parameter. Returns ``(types, counts, vrs,
        order, kinds)``: ``order`` the parameters' positions in call order, ``kinds``
        their types in that order.
        """
        layout = self._layouts.get(names)
        if layout is not None:
            return layout
        groups = {}
        for pos, name in enumerate(names):
            vr, kind = self.lookup(name)
            if kind not in self._types:
                raise ValueError(f"{self.role}: {name} is a {kind} parameter; the loop sets "
                                 f"numbers only")
            groups.setdefault(kind, []).append((pos, vr))
        order = [pos for members in groups.values() for pos, _ in members]
        kinds = [kind for kind, members in groups.items() for _ in members]
        layout = (_array(ctypes.c_int, [self._types[k] for k in groups]),
                  _array(ctypes.c_int, [len(m) for m in groups.values()]),
                  _array(ctypes.c_uint, [vr for m in groups.values() for _, vr in m]),
                  order, kinds)
        if len(self._layouts) < 256:            # a study has a few sets of names
            self._layouts[names] = layout
        return layout

    def fill(self, target, parameters):
        """Fill the _Fmu ``target`` with this FMU and ``parameters``; the arrays to keep."""
        parameters = parameters or {}
        names = tuple(parameters)
        types, counts, vrs, order, kinds = self._layout(names)
        values = list(parameters.values())
        reals, ints = [], []
        for pos, kind in zip(order, kinds):
            value = values[pos]
            if kind == "Real":
                reals.append(value)
            else:
                ints.append(int(value) if kind == "Integer" else bool(value))
        keep = (types, counts, vrs, _array(ctypes.c_double, reals), _array(ctypes.c_int, ints))
        target.fmi = self.functions
        target.instance_name, target.guid = self.name, self.guid
        target.resource_location = self.resources
        target.n_sets = len(counts) if names else 0
        target.set_type, target.set_count, target.param_vr, target.param_real, \
            target.param_int = keep
        return keep


class CEngine:
    """Runs closed loops through a native plant FMU and a native controller FMU, in C.

    Parameters
    ----------
    plant, controller : cosim.host.fmi.ExtractedFmu
        Native FMUs with the plant's and the controller's interface; they must
        outlive the engine (it calls into their loaded libraries).
    library : LoopLibrary

    Raises
    ------
    ValueError
        A pythonfmu FMU, or FMUs without their roles' variables.
    """

    name = "c"

    def __init__(self, plant, controller, library):
        check_roles(plant, controller)
        self.library = library
        self._plant = _Side(plant, "plant", library.types)
        self._controller = _Side(controller, "controller", library.types)
        self.n_outputs = controller_outputs(controller)
        commands = [f"U[{j}]" for j in range(1, self.n_outputs + 1)]
        self._names = (("time", "u") + PLANT_OUTPUTS + tuple(commands)
                       + CONTROLLER_DIAGNOSTICS)
        self._lists = {"outputs": self._plant.list(PLANT_OUTPUTS),
                       "commands": self._controller.list(commands),
                       "diagnostics": self._controller.list(CONTROLLER_DIAGNOSTICS)}
        meas = [PLANT_OUTPUTS.index(n) for n in MEASUREMENTS]
        self._meas = (_array(ctypes.c_int, meas),
                      _array(ctypes.c_uint, [self._controller.lookup(n)[0]
                                             for n in MEASUREMENTS]))
        self._u = self._plant.lookup("u")[0]

    @property
    def columns(self):
        """The names of a sample's values, in the buffer's order (``time`` first)."""
        return self._names

    def run(self, schedule, plant_params, controller_params=None, open_loop_u=None, out=None):
        """One closed-loop run, as :meth:`cosim.host.engines.FmuEngine.run`.

        Parameters
        ----------
        schedule : cosim.host.schedule.Schedule
        plant_params, controller_params : dict, optional
            Parameters by name (the controller also gets ``T_y`` of the schedule,
            first, as the Python master sets it).
        open_loop_u : None
            Not taken: the loop needs a controller.
        out : ndarray, optional
            A C-contiguous float64 buffer to write into (default: a new one of
            ``(schedule.n_ticks + 1, len(columns))``); its size is checked.

        Returns
        -------
        dict of ndarray
            ``time``, ``u``, the plant's outputs, ``U[1..n]`` and the
            diagnostics, one value per plant communication point (columns of
            one array, as :func:`cosim.host.loop.run_loop` returns them).

        Raises
        ------
        FmuCallError
            An FMU refused a call; the text is the Python master's.
        LoopInputError
            A run longer than the library takes, or ``out`` too small.
        """
        if open_loop_u is not None:
            raise ValueError("the engine c runs closed loops (a controller); an open-loop run "
                             "needs the engine fmu")
        self._plant.check_loaded()
        self._controller.check_loaded()
        n_ticks = schedule.n_ticks
        run = _Run()
        keep = [self._plant.fill(run.plant, plant_params),
                self._controller.fill(run.controller,
                                      {"T_y": schedule.T_y, **(controller_params or {})})]
        run.T_plant, run.T_y = schedule.T_plant, schedule.T_y
        run.start_time, run.stop_time = schedule.start_time, schedule.stop_time
        run.n_ticks, run.ratio = n_ticks, schedule.ratio
        run.delay_ticks = schedule.master_delay_ticks
        run.plant_u = self._u
        run.outputs, run.commands, run.diagnostics = (self._lists[k][0] for k in
                                                      ("outputs", "commands", "diagnostics"))
        run.n_meas = len(MEASUREMENTS)
        run.meas_from, run.meas_vr = self._meas
        if out is None:
            # a run too long is the library's to say; no buffer is made for it
            out = (np.empty((n_ticks + 1, len(self._names))) if n_ticks <= self.library.max_ticks
                   else np.empty((0, len(self._names))))
        if out.dtype != np.float64 or not out.flags.c_contiguous:
            raise LoopInputError("the output buffer must be a C-contiguous float64 array")
        result = self.library.run(run, out.ctypes.data_as(_double_p), out.size)
        del keep
        codes = self.library.codes
        if result.status == codes["CL_REFUSED"]:
            lines = result.message.decode("utf-8", "replace").split("\n")
            raise FmuCallError(self.library.roles[result.instance], result.call.decode(),
                               result.time, result.fmi_status, [line for line in lines if line])
        if result.status != codes["CL_OK"]:
            raise LoopInputError(f"engine c: {result.message.decode('utf-8', 'replace')}")
        data = out.reshape(-1)[:(n_ticks + 1) * len(self._names)].reshape(n_ticks + 1, -1)
        return {name: data[:, i] for i, name in enumerate(self._names)}
