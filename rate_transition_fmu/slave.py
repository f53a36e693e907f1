"""FMI glue of the RateTransition FMU: hold the controller's decision, emit it element by element."""

from __future__ import annotations

from fmu_support.fmi_states import FmuUsageError, StepRefused, time_tolerance
from fmu_support.saved_state import check_state_value
from fmu_support.slave import GuardedSlave
from fmu_support.variables import check_positive, real_input, real_output, real_parameter
from table_model.timegrid import whole_multiple

from .build_options import N_INPUTS

__all__ = ["RateTransition"]

VARIABLES = (
    *(real_input(f"U[{j}]", "kg/s", f"The controller's command for the {j}-th of {N_INPUTS} equal "
                 f"parts of its period (connect to the controller's U[{j}])", bound=1.0)
      for j in range(1, N_INPUTS + 1)),
    real_output("u", "kg/s", "The command for the step that starts at the last doStep (connect "
                "to the plant's u)", variability="discrete"),
    real_parameter("T_y", 0.02, "s", "Period of the controller (its communication step size); "
                   "this FMU's own step size must divide it", check=check_positive, bound=10.0),
)

#: The description of the FMI 3.0 array U (fmu_build/fmi3_description.py).
ARRAY_DESCRIPTIONS = {
    "U": (f"The controller's commands: U[j] for the j-th of {N_INPUTS} equal parts of its period "
          "(connect to the controller's U)")}


class RateTransition(GuardedSlave):
    """Latch U[1..n] at the start of each controller period; output its elements in turn."""

    VARIABLES = VARIABLES
    ARRAY_DESCRIPTIONS = ARRAY_DESCRIPTIONS
    MODEL_DESCRIPTION = (
        f"Rate transition for a multirate loop: latches U[1]..U[{N_INPUTS}] at the start of each "
        "controller period T_y and outputs, after each of its own steps, the element for that "
        "step as u. Under a Jacobi master it adds one of its steps of delay (see README).")
    DEFAULT_EXPERIMENT = {"startTime": 0.0, "stopTime": 5.0, "stepSize": 0.005}
    CAN_GET_AND_SET_STATE = True
    VARIABLE_STEP_SIZE = False       # the first step's size, a divisor of T_y, throughout

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = self.MODEL_DESCRIPTION
        self.latched = [0.0] * N_INPUTS
        self.steps = 0               # own steps since the start
        self.step_size = None        # fixed by the first step

    def setup(self):
        self.latched = [0.0] * N_INPUTS
        self.steps = 0
        self.step_size = None
        self._v[_VR_U] = 0.0

    def step(self, current_time, step_size):
        T_y = self._v[_VR_T_Y]
        if self.step_size is None:
            if not whole_multiple(T_y, step_size):
                raise StepRefused(f"communicationStepSize = {step_size!r} s must divide "
                                  f"T_y = {T_y!r} s")
            self.step_size = step_size
        elif abs(step_size - self.step_size) > time_tolerance(self.step_size):
            raise StepRefused(f"communicationStepSize = {step_size!r} s must stay "
                              f"{self.step_size!r} s (the first step's size)")
        per = round(T_y / self.step_size)
        phase = self.steps % per
        if phase == 0:                         # a new controller period starts: new decision
            self.latched = [self._v[vr] for vr in _VR_INPUTS]
        self._v[_VR_U] = self.latched[phase * N_INPUTS // per]
        self.steps += 1

    def core_state(self):
        return {"latched": list(self.latched), "steps": self.steps, "step_size": self.step_size}

    def check_core_state(self, state):
        for key in ("latched", "steps", "step_size"):
            if key not in state:
                raise FmuUsageError(f"fmi2SetFMUstate: the rate-transition state lacks {key}")
        for u in check_state_value(state["latched"], "finites", "core.latched", N_INPUTS):
            if abs(u) > 1.0:
                raise FmuUsageError(f"fmi2SetFMUstate: core.latched: {u!r} kg/s is beyond the "
                                    f"bound of U, 1 kg/s")
        check_state_value(state["steps"], "int", "core.steps")
        if state["step_size"] is not None:
            h = check_state_value(state["step_size"], "finite", "core.step_size")
            T_y = self._v[_VR_T_Y]
            if not whole_multiple(T_y, h):
                raise FmuUsageError(f"fmi2SetFMUstate: core.step_size = {h!r} s does not divide "
                                    f"T_y = {T_y!r} s")

    def restore_core_state(self, state):
        self.latched = [float(v) for v in state["latched"]]
        self.steps = int(state["steps"])
        self.step_size = state["step_size"]


_VR_INPUTS = [RateTransition.VR[f"U[{j}]"] for j in range(1, N_INPUTS + 1)]
_VR_U = RateTransition.VR["u"]
_VR_T_Y = RateTransition.VR["T_y"]
