"""The FMI 3.0 clocks a slave class declares: periodic input clocks of Scheduled Execution.

A slave class that offers FMI 3.0 Scheduled Execution beside co-simulation lists its
clocks in ``FMI3_CLOCKS`` (the controller: ``decide``, every ``T_y``). Each clock's
interval is one of the class's parameters, so it follows that parameter as set before
initialization (``intervalVariability="fixed"``); its partition is one step of the
model of that length, the same model code a co-simulation step of that length runs.
:mod:`fmu_build.fmi3_description` writes the ``<ScheduledExecution>`` element and the
``<Clock>`` variables from it, :mod:`fmu_build.fmi3_build` the layer's
``fmi3_config.h`` (``fmu_support/native/fmi3Functions.c`` serves the partitions).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PeriodicInputClock"]


@dataclass(frozen=True)
class PeriodicInputClock:
    """A periodic input clock whose interval is a parameter, activating one model partition.

    Attributes
    ----------
    name : str
        The clock's variable name (``decide``).
    interval : str
        The Float64 parameter [s] whose value is the clock's interval (``T_y``): the
        description's ``intervalDecimal`` is its start value, the instance's interval
        its value at ``fmi3ExitInitializationMode``.
    description : str
        The clock variable's description.
    must_be_zero : str, optional
        A Float64 parameter [s] that must be 0 in a Scheduled Execution instance (the
        controller's ``T_step``: a partition is one step of the whole interval).
    """

    name: str
    interval: str
    description: str
    must_be_zero: str | None = None
