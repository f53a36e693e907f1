"""The pythonfmu slave's layers: state machine, saved state, pythonfmu 0.7.0 workarounds.

``fmu_support/pythonfmu_070.py`` holds every runtime workaround for pythonfmu
0.7.0's C layer, to be deleted when pythonfmu is upgraded. These tests fail if
its work leaks back into the plain FMI modules (``slave.py``,
``saved_state.py``, ``fmi_states.py``), if the workaround module starts to
depend on the state machine, or if the state machine stops calling the
compensation the C layer needs (then a built FMU crashes its host instead of
refusing a call; the tests of the built FMUs see that only as a crash).
"""

import ast
import ctypes
import gc
import sys
from pathlib import Path

import pytest

from fmu_support.fmi_states import FmuUsageError
from fmu_support.saved_state import deserialize_state
from helpers import run_python
from rate_transition_fmu.slave import RateTransition

SUPPORT = Path(__file__).resolve().parents[1] / "fmu_support"
PLAIN = ("slave.py", "saved_state.py", "fmi_states.py")


def _imports(name):
    """``{module: names}`` a file of fmu_support imports (None for ``import module``)."""
    found = {}
    for node in ast.walk(ast.parse((SUPPORT / name).read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                found.setdefault(alias.name, set()).add(None)
        elif isinstance(node, ast.ImportFrom):
            module = "." * node.level + (node.module or "")
            found.setdefault(module, set()).update(alias.name for alias in node.names)
    return found


def _attributes(name):
    tree = ast.parse((SUPPORT / name).read_text(encoding="utf-8"))
    return {node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute)}


@pytest.mark.parametrize("name", PLAIN)
def test_the_plain_modules_use_no_c_level_tools(name):
    # Reference counts and the C logger's memory are the workaround module's business.
    imports = _imports(name)
    assert not {"ctypes", "struct"} & set(imports), name
    assert not {"log_queue", "pythonapi", "Py_IncRef"} & _attributes(name), name


def test_the_state_machine_takes_only_the_public_base_from_pythonfmu():
    pythonfmu = {m: names for m, names in _imports("slave.py").items()
                 if m.partition(".")[0] == "pythonfmu"}
    # The base class, the status enum, and the version named in modelDescription.xml.
    assert pythonfmu == {"pythonfmu": {"Fmi2Slave", "__version__"},
                         "pythonfmu.enums": {"Fmi2Status"}}


def test_the_state_machine_reaches_the_workarounds_only_through_the_module():
    # `pythonfmu_070.` (or the CLayer it made) at every hook: deleting the file
    # breaks exactly the lines that are to become the plain calls.
    imports = _imports("slave.py")
    assert imports["."] >= {"pythonfmu_070"}
    assert ".pythonfmu_070" not in imports


@pytest.mark.parametrize("name", ["saved_state.py", "fmi_states.py"])
def test_the_saved_state_and_the_states_know_nothing_of_pythonfmu(name):
    modules = set(_imports(name))
    assert not {m for m in modules if m.partition(".")[0] == "pythonfmu"}, name
    assert not {".pythonfmu_070", ".slave"} & modules, name
    assert "pythonfmu_070" not in _imports(name).get(".", set()), name


def test_the_saved_state_imports_without_pythonfmu():
    proc = run_python("""
        import sys
        sys.modules["pythonfmu"] = None          # import pythonfmu now fails
        import fmu_support.saved_state, fmu_support.fmi_states
        print(sorted(m for m in sys.modules if m.startswith("fmu_support.")))
    """)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "['fmu_support.fmi_states', 'fmu_support.saved_state']"


def test_the_workaround_module_does_not_depend_on_the_state_machine():
    relative = {m for m in _imports("pythonfmu_070.py") if m.startswith(".")}
    assert relative <= {".saved_state", ".fmi_states"}
    assert "slave" not in _imports("pythonfmu_070.py").get(".", set())


def _refusal_text(call):
    try:
        call()
    except FmuUsageError as exc:
        return str(exc)
    raise AssertionError("the call was not refused")


def _refcounts(objects):
    gc.collect()
    return [sys.getrefcount(o) for o in objects]


def test_a_hosted_refusal_gives_the_c_layer_the_references_it_drops(tmp_path):
    # Only pythonfmu's C layer passes `logger`; 0 is no logger object to read.
    slave = RateTransition(instance_name="hosted", resources=str(tmp_path), logger=0)
    slave.log("a note before the refusal")
    objects = (type(slave), slave, slave.log_queue)
    before = _refcounts(objects)
    text = _refusal_text(lambda: slave.get_real([0]))
    after = _refcounts(objects)
    for obj in objects:              # drop them as the C layer would
        ctypes.pythonapi.Py_DecRef(ctypes.py_object(obj))
    assert [a - b for a, b in zip(after, before)] == [1, 1, 1]
    # The queue is emptied (the C layer would flush it with the exception pending)
    # and its message travels in the exception's text.
    assert slave.log_queue == []
    assert text.startswith("a note before the refusal | get_real: fmi2GetReal is not allowed "
                           "in instantiated")


def test_a_refusal_in_python_logs_and_raises_without_compensating():
    slave = RateTransition(instance_name="plain")
    slave.log("a note")
    objects = (type(slave), slave, slave.log_queue)
    before = _refcounts(objects)
    text = _refusal_text(lambda: slave.get_real([0]))
    assert _refcounts(objects) == before
    assert text.startswith("get_real: fmi2GetReal is not allowed in instantiated")
    assert [m.msg for m in slave.log_queue] == ["a note", text]


def test_a_refused_step_of_a_hosted_instance_is_no_exception_and_not_compensated(tmp_path):
    slave = RateTransition(instance_name="hosted", resources=str(tmp_path), logger=0)
    slave.setup_experiment(0.0, None, None)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    objects = (type(slave), slave, slave.log_queue)
    before = _refcounts(objects)
    assert slave.do_step(1.0, 0.005) is False           # fmi2Discard: not at t = 1 s
    assert _refcounts(objects) == before
    assert slave.log_queue[-1].msg.startswith("doStep refused: currentCommunicationPoint = 1.0 s")


def test_the_serialization_pythonfmu_calls_on_the_class_never_raises():
    garbage = b"\xff not json"
    with pytest.raises(ValueError):
        deserialize_state(garbage)                       # the plain form raises
    state = RateTransition._fmu_state_from_bytes(garbage)
    assert RateTransition._fmu_state_to_bytes(object()) == b"{}"
    slave = RateTransition(instance_name="plain")
    text = _refusal_text(lambda: slave._set_fmu_state(state))
    assert text.startswith("_set_fmu_state: fmi2SetFMUstate: the bytes are not a serialized "
                           "state of this FMU (")
