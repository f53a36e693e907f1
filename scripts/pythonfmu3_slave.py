"""Thin FMI 3.0 co-simulation slave over a project FMU class, for pythonfmu3 (evaluation only).

:class:`Fmi3Adapter` makes a pythonfmu3 slave of one of the project's FMI 2.0
slave classes (:class:`fmu_support.slave.GuardedSlave` subclasses such as
``plant_fmu.slave.PneumaticIsolationTable``): it holds one instance of that
class, built as a plain Python object (no pythonfmu 0.7.0 C layer), and maps
each pythonfmu3 call onto the FMI 2.0 method of the same meaning, so that the
numerical core, the variable table, the state machine and every check are the
ones of the FMI 2.0 build, unchanged. Only the C layer differs: that is what
``scripts/evaluate_pythonfmu3.py`` measures (docs/pythonfmu3.md).

The model description is the FMI 2.0 one (:func:`fmu_support.model_description.
model_description_element`) rewritten into FMI 3.0 terms by
:func:`fmi3_description`: Real/Integer/Boolean become Float64/Int32/Boolean,
``guid`` becomes ``instantiationToken``, the ModelStructure lists value
references, and the independent variable ``time`` FMI 3.0 requires is added
(value reference: the number of variables of the table).

This file is copied into the FMU's ``resources`` folder by the evaluation
script; the project does not import it.
"""

from __future__ import annotations

import ctypes
import functools
import uuid
from xml.etree.ElementTree import Element, SubElement, tostring

from pythonfmu3 import Fmi3Slave, Fmi3Status, Fmi3StepResult
from pythonfmu3.logmsg import LogMsg

from fmu_support import pythonfmu_070
from fmu_support.fmi_states import FmuUsageError

__all__ = ["Fmi3Adapter", "fmi3_description"]

_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
#: CoSimulation attributes of FMI 2.0 that FMI 3.0 keeps, and their FMI 3.0 spelling.
_CS_ATTRIBUTES = {"modelIdentifier": "modelIdentifier",
                  "needsExecutionTool": "needsExecutionTool",
                  "canHandleVariableCommunicationStepSize":
                      "canHandleVariableCommunicationStepSize",
                  "canBeInstantiatedOnlyOncePerProcess": "canBeInstantiatedOnlyOncePerProcess",
                  "canGetAndSetFMUstate": "canGetAndSetFMUState",
                  "canSerializeFMUstate": "canSerializeFMUState",
                  "providesDirectionalDerivative": "providesDirectionalDerivatives",
                  "maxOutputDerivativeOrder": "maxOutputDerivativeOrder"}
_TOKEN_NAMESPACE = uuid.UUID("0b6f7e39-5a3e-4b8e-8d55-3c1f2a9e7d10")


def fmi3_description(fmi2_root, generation_tool):
    """The FMI 3.0 ``fmiModelDescription`` element of an FMI 2.0 CS description.

    Parameters
    ----------
    fmi2_root : xml.etree.ElementTree.Element
        What :func:`fmu_support.model_description.model_description_element` returns.
    generation_tool : str

    Returns
    -------
    xml.etree.ElementTree.Element
    """
    attrib = {k: v for k, v in fmi2_root.attrib.items()
              if k not in ("guid", "numberOfEventIndicators")}
    attrib.update(fmiVersion="3.0", generationTool=generation_tool,
                  instantiationToken="{00000000-0000-0000-0000-000000000000}")
    root = Element("fmiModelDescription", attrib)
    cs = fmi2_root.find("CoSimulation")
    SubElement(root, "CoSimulation", {new: cs.get(old) for old, new in _CS_ATTRIBUTES.items()
                                      if cs.get(old) is not None})
    for name in ("UnitDefinitions", "LogCategories", "DefaultExperiment"):
        element = fmi2_root.find(name)
        if element is not None:
            root.append(element)
    variables = SubElement(root, "ModelVariables")
    vr_of_index = {}
    for index, sv in enumerate(fmi2_root.find("ModelVariables"), start=1):
        typed = sv[0]
        vr_of_index[str(index)] = sv.get("valueReference")
        SubElement(variables, _TYPE[typed.tag], {**sv.attrib, **typed.attrib})
    # FMI 3.0 requires exactly one independent variable; FMI 2.0's is implicit.
    SubElement(variables, "Float64", {"name": "time", "valueReference": str(len(vr_of_index)),
                                      "causality": "independent", "variability": "continuous",
                                      "unit": "s", "description": "Simulation time"})
    structure = SubElement(root, "ModelStructure")
    fmi2_structure = fmi2_root.find("ModelStructure")
    for fmi2_name, fmi3_name in (("Outputs", "Output"), ("InitialUnknowns", "InitialUnknown")):
        for unknown in fmi2_structure.findall(f"{fmi2_name}/Unknown"):
            deps = " ".join(vr_of_index[i] for i in unknown.get("dependencies", "").split())
            SubElement(structure, fmi3_name, {"valueReference": vr_of_index[unknown.get("index")],
                                              "dependencies": deps})
    token = uuid.uuid5(_TOKEN_NAMESPACE, tostring(root, encoding="unicode"))
    root.set("instantiationToken", "{" + str(token) + "}")
    return root


def _forwarded(method):
    """Decorate an adapter method: hand the inner slave's log messages to pythonfmu3.

    The FMI 2.0 slave queues pythonfmu 0.7.0 ``LogMsg`` objects, which lack the
    ``debug`` attribute pythonfmu3's C layer reads (a queued object without it
    crashes the host: ``PyObject_IsTrue(NULL)`` in ``clearLogBuffer``), with
    ``%`` doubled for FMI 2.0's printf-style messages (FMI 3.0's are plain text).
    They are moved into pythonfmu3 ``LogMsg`` objects after each call, also when
    it raises (the C layer then logs them before the refusal).
    """

    @functools.wraps(method)
    def wrapper(self, *args):
        try:
            return method(self, *args)
        except Exception:
            if self.KEEP_ALIVE and self.hosted:
                # pythonfmu3's handle_py_exception drops one reference to each of these
                # (cleanPyObject) and goes on using them, as pythonfmu 0.7.0's does.
                for obj in (type(self), self, self.log_queue):
                    ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
            raise
        finally:
            queue = self.inner.log_queue
            self.log_queue.extend(LogMsg(m.status, m.category, m.msg.replace("%%", "%"), False)
                                  for m in queue)
            queue.clear()

    return wrapper


class Fmi3Adapter(Fmi3Slave):
    """A pythonfmu3 slave that forwards every call to an instance of :attr:`FMI2`.

    Subclasses set :attr:`FMI2` to a :class:`fmu_support.slave.GuardedSlave`
    subclass; the subclass's name must be that class's name (the model
    identifier). What pythonfmu3 does not pass to Python is noted where it
    is missing.
    """

    FMI2 = None
    #: Whether a refused call gives the C layer the references it is about to drop
    #: (pythonfmu 0.7.0's workaround 1, fmu_support/pythonfmu_070.py); off in the plain
    #: build, on in ``evaluate_pythonfmu3.py --keep-alive``.
    KEEP_ALIVE = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.hosted = "logger" in kwargs       # created by pythonfmu3's C layer
        # Without a "logger" argument the FMI 2.0 slave takes its plain path: a refused
        # call is logged and raised (fmu_support.slave.fmi_call), no pythonfmu 0.7.0 C layer.
        self.inner = self.FMI2(instance_name=kwargs["instance_name"],
                               resources=kwargs.get("resources"))
        self.log_categories = self.inner.log_categories
        self.modelName = type(self).__name__

    def to_xml(self, model_options=None):
        from pythonfmu3 import __version__
        return fmi3_description(self.inner.to_xml(),
                                f"multirate-mpc-fmu evaluate_pythonfmu3.py with PythonFMU3 "
                                f"{__version__}")

    # pythonfmu3 0.3.4 calls enter_initialization_mode() with no arguments:
    # fmi3EnterInitializationMode's startTime and stopTime never reach Python.
    @_forwarded
    def enter_initialization_mode(self):
        self.inner.setup_experiment(0.0, None, None)
        self.inner.enter_initialization_mode()

    @_forwarded
    def exit_initialization_mode(self):
        self.inner.exit_initialization_mode()

    @_forwarded
    def do_step(self, current_time, step_size):
        ok = self.inner.do_step(current_time, step_size)
        return Fmi3StepResult(status=Fmi3Status.ok if ok else Fmi3Status.discard)

    @_forwarded
    def terminate(self):
        self.inner.terminate()

    @_forwarded
    def get_float64(self, vrs):
        time_vr = len(self.FMI2.VARIABLES)        # the independent variable (fmi3_description)
        if time_vr in vrs:
            values = self.inner.get_real([vr for vr in vrs if vr != time_vr])
            return [self.inner.time if vr == time_vr else values.pop(0) for vr in vrs]
        return self.inner.get_real(vrs)

    @_forwarded
    def get_int32(self, vrs):
        return self.inner.get_integer(vrs)

    @_forwarded
    def get_boolean(self, vrs):
        return self.inner.get_boolean(vrs)

    @_forwarded
    def get_string(self, vrs):
        return self.inner.get_string(vrs)

    @_forwarded
    def set_float64(self, vrs, values):
        self.inner.set_real(vrs, values)

    @_forwarded
    def set_int32(self, vrs, values):
        self.inner.set_integer(vrs, values)

    @_forwarded
    def set_boolean(self, vrs, values):
        self.inner.set_boolean(vrs, values)

    @_forwarded
    def set_string(self, vrs, values):
        self.inner.set_string(vrs, values)

    @_forwarded
    def _refuse_type(self, call, vrs):
        text = f"{call}: this model has no variables of that type (valueReference {list(vrs)!r})"
        self.inner.log(text, Fmi3Status.error)
        raise FmuUsageError(text)

    @_forwarded
    def get_int64(self, vrs):
        self._refuse_type("fmi3GetInt64", vrs)

    @_forwarded
    def get_uint64(self, vrs):
        self._refuse_type("fmi3GetUInt64", vrs)

    @_forwarded
    def set_int64(self, vrs, values):
        self._refuse_type("fmi3SetInt64", vrs)

    @_forwarded
    def set_uint64(self, vrs, values):
        self._refuse_type("fmi3SetUInt64", vrs)

    @_forwarded
    def _get_fmu_state(self):
        return self.inner._get_fmu_state()

    @_forwarded
    def _set_fmu_state(self, state):
        self.inner._set_fmu_state(state)

    # pythonfmu3 calls these on the class, as pythonfmu 0.7.0 does: they must never raise.
    _fmu_state_to_bytes = staticmethod(pythonfmu_070.state_to_bytes)
    _fmu_state_from_bytes = staticmethod(pythonfmu_070.state_from_bytes)
