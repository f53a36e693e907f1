"""The engines of a run, behind one call: the FMUs through fmpy, the cores in process, or C.

The scenario runner and the studies choose an engine once
(:func:`make_engine`) and then call ``engine.run(...)`` per run:

- ``fmu``: the plant and controller FMUs through fmpy, the master's loop in
  Python (:mod:`cosim.host.loop`); any build, open loops too;
- ``inprocess``: the plain-Python cores in the same loop, no FMI;
- ``c``: the same loop in C over the native FMUs' own binaries, a whole
  scenario per call (:mod:`cosim.host.native_loop`): the same calls, the same
  numbers bit for bit, at the cost of the physics. The studies' default.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ENGINES", "FMU_ENGINES", "SCENARIO_ENGINES", "FmuEngine", "InProcessEngine",
           "CEngine", "make_engine"]

#: The engines by name: ``c`` (the loop in C over the native FMUs), ``fmu`` (the FMUs
#: through fmpy) and ``inprocess`` (the cores).
ENGINES = ("c", "fmu", "inprocess")
#: The engines that run FMUs (and need them).
FMU_ENGINES = ("c", "fmu")
#: The engines of the scenarios (``cosim run``): they have open-loop cases, which the
#: C loop does not run; the two-FMU route is what the scenarios exercise.
SCENARIO_ENGINES = ("fmu", "inprocess")


def __getattr__(name):
    # CEngine is re-exported from cosim.host.native_loop on first use: the engines'
    # names above are read by every command line, which must not load fmpy and numpy.
    if name == "CEngine":
        from .native_loop import CEngine
        return CEngine
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass(frozen=True)
class FmuEngine:
    """Runs through a plant FMU and a controller FMU (extracted once, :class:`ExtractedFmu`)."""

    plant: object
    controller: object = None
    #: The controller by FMI 3.0 Scheduled Execution (cosim.host.scheduled), not stepped.
    scheduled: bool = False
    name = "fmu"

    def run(self, schedule, plant_params, controller_params=None, open_loop_u=None):
        """One run: the closed loop, or the plant alone under ``open_loop_u(t)``.

        FMI 3.0 FMUs (:class:`cosim.host.fmi3.ExtractedFmu3`) run through
        :func:`cosim.host.fmi3.run_cosim3`, FMI 2.0 ones through
        :func:`cosim.host.fmus.run_cosim`: the same loop, the same calls; with
        ``scheduled``, the closed loops through :func:`cosim.host.scheduled.run_scheduled`
        (the controller's partition activated where it was stepped).

        Returns
        -------
        dict of ndarray
            As :func:`cosim.host.loop.run_loop`.
        """
        if self.plant.model_description.fmiVersion == "3.0":
            from .fmi3 import run_cosim3 as run_cosim
        else:
            from .fmus import run_cosim
        controller = self.controller if open_loop_u is None else None
        if self.scheduled and controller is not None:
            from .scheduled import run_scheduled
            return run_scheduled(schedule, self.plant, controller, plant_params,
                                 controller_params)
        return run_cosim(schedule, self.plant, controller, plant_params, controller_params,
                         open_loop_u=open_loop_u)


@dataclass(frozen=True)
class InProcessEngine:
    """Runs on the plain-Python cores of a plant model (``"linear"`` or ``"nonlinear"``)."""

    plant_model: str = "linear"
    name = "inprocess"

    def run(self, schedule, plant_params, controller_params=None, open_loop_u=None):
        """As :meth:`FmuEngine.run`."""
        # Imported here: the cores bring python-control and scipy.signal (1 s to import),
        # which a sweep's worker running FMUs never needs.
        from .inprocess import run_inprocess
        return run_inprocess(schedule, plant_params, controller_params,
                             open_loop_u=open_loop_u, plant_model=self.plant_model)


def make_engine(name, plant=None, controller=None, plant_model="linear", library=None,
                scheduled=False):
    """The engine ``name`` (one of :data:`ENGINES`).

    Parameters
    ----------
    name : {"c", "fmu", "inprocess"}
    plant, controller : cosim.host.fmi.ExtractedFmu or cosim.host.fmi3.ExtractedFmu3, optional
        The FMUs of the ``fmu`` engine, FMI 2.0 or 3.0 (the controller only for
        closed loops) and
        of the ``c`` engine (native builds, both).
    plant_model : {"linear", "nonlinear"}
        The cores of the ``inprocess`` engine.
    library : cosim.host.native_loop.LoopLibrary, optional
        The ``c`` engine's library.
    scheduled : bool
        The ``fmu`` engine's controller (FMI 3.0) by Scheduled Execution.
    """
    if name == "c":
        if plant is None or controller is None or library is None:
            raise ValueError("engine 'c' needs the plant and controller FMUs and the C loop "
                             "library")
        from .native_loop import CEngine
        return CEngine(plant, controller, library)
    if name == "fmu":
        if plant is None:
            raise ValueError("engine 'fmu' needs the FMUs")
        return FmuEngine(plant, controller, scheduled)
    if name == "inprocess":
        return InProcessEngine(plant_model)
    raise ValueError(f"engine {name!r} is not one of {', '.join(ENGINES)}")
