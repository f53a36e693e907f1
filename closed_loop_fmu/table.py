"""The PneumaticIsolationTableMPC FMU's description: its table and attributes, no code.

The native build (``fmu_build/native_build.py``) reads a slave class's
``VARIABLES`` and class attributes to write ``modelDescription.xml`` and
``config.h``; this class holds them for the closed loop, which has only the
native build (the C model steps the plant and the controller itself).
"""

from __future__ import annotations

from fmu_support.slave import GuardedSlave

from .variables import (ARRAY_DESCRIPTIONS, COMMANDS, MEASUREMENTS, PLANT_INPUT, SOURCE, T_PLANT,
                        VARIABLES)

__all__ = ["PneumaticIsolationTableMPC"]


class PneumaticIsolationTableMPC:
    """The paper's closed loop (Fig. 13 and the experiments) as one co-simulation FMU."""

    VARIABLES = VARIABLES
    ARRAY_DESCRIPTIONS = ARRAY_DESCRIPTIONS
    MODEL_DESCRIPTION = (
        "Closed loop of the pneumatic isolation table (PneumaticIsolationTable, linear, Eq. 1) "
        "and the multirate discrete-valued MPC controller (MultirateMPCController) in one FMU: "
        "the plant stepped every T_plant, the controller measuring every T_y and its commands "
        "U[j] fed to the plant at once (controller first: the loop delay is plant.L). Input "
        "f_d; outputs of both. Steps: any whole multiple of T_plant.")
    MODEL_VERSION = "0.1.0"
    DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 5.0, "stepSize": T_PLANT}
    CAN_GET_AND_SET_STATE = True
    # Only whole multiples of T_plant: a tool must not choose the step size freely.
    VARIABLE_STEP_SIZE = False
    log_categories = GuardedSlave.log_categories

    #: The wiring, generated into config.h (FMU_CONST_*): per value reference the
    #: variable's name in the plant or in the controller ("" if not that part's); the
    #: plant's commanded input; the measurements; the commands U[1..N].
    NATIVE_CONSTANTS = {
        "PLANT_NAME": [name if part == "plant" else "" for part, name in SOURCE],
        "CONTROLLER_NAME": [name if part == "controller" else "" for part, name in SOURCE],
        "PLANT_INPUT": [PLANT_INPUT],
        "MEASUREMENTS": list(MEASUREMENTS),
        "COMMANDS": list(COMMANDS),
    }
