"""The two engines of a run, behind one call: the FMUs through fmpy, or the cores in process.

The scenario runner and the studies choose an engine once
(:func:`make_engine`) and then call ``engine.run(...)`` per run; both
engines drive the same loop (:mod:`cosim.host.loop`).
"""

from __future__ import annotations

from dataclasses import dataclass

from .fmus import run_cosim
from .inprocess import run_inprocess

__all__ = ["ENGINES", "FmuEngine", "InProcessEngine", "make_engine"]

#: The engines by name: ``fmu`` (the FMUs through fmpy) and ``inprocess`` (the cores).
ENGINES = ("fmu", "inprocess")


@dataclass(frozen=True)
class FmuEngine:
    """Runs through a plant FMU and a controller FMU (extracted once, :class:`ExtractedFmu`)."""

    plant: object
    controller: object = None
    name = "fmu"

    def run(self, schedule, plant_params, controller_params=None, open_loop_u=None):
        """One run: the closed loop, or the plant alone under ``open_loop_u(t)``.

        Returns
        -------
        dict of ndarray
            As :func:`cosim.host.loop.run_loop`.
        """
        controller = self.controller if open_loop_u is None else None
        return run_cosim(schedule, self.plant, controller, plant_params, controller_params,
                         open_loop_u=open_loop_u)


@dataclass(frozen=True)
class InProcessEngine:
    """Runs on the plain-Python cores of a plant model (``"linear"`` or ``"nonlinear"``)."""

    plant_model: str = "linear"
    name = "inprocess"

    def run(self, schedule, plant_params, controller_params=None, open_loop_u=None):
        """As :meth:`FmuEngine.run`."""
        return run_inprocess(schedule, plant_params, controller_params,
                             open_loop_u=open_loop_u, plant_model=self.plant_model)


def make_engine(name, plant=None, controller=None, plant_model="linear"):
    """The engine ``name`` (one of :data:`ENGINES`).

    Parameters
    ----------
    name : {"fmu", "inprocess"}
    plant, controller : cosim.host.fmi.ExtractedFmu, optional
        The FMUs of the ``fmu`` engine (the controller only for closed loops).
    plant_model : {"linear", "nonlinear"}
        The cores of the ``inprocess`` engine.
    """
    if name == "fmu":
        if plant is None:
            raise ValueError("engine 'fmu' needs the FMUs")
        return FmuEngine(plant, controller)
    if name == "inprocess":
        return InProcessEngine(plant_model)
    raise ValueError(f"engine {name!r} is not one of {', '.join(ENGINES)}")
