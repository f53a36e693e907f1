"""FMI 2.0 conformance of the FMUs, through the real binaries loaded by fmpy.

Each test runs its FMU in a process of its own, forked from a warm interpreter
(tests/warm_python.py: a fresh interpreter without its start-up), and asserts on its
exit code first: a call that crashed the host shows up as a failed test, not as a
dead test run. The expectations come from the FMI 2.0
standard (allowed-state masks as the Reference-FMUs implement them, flags,
InitialUnknowns), from the values the test itself sets, and from the
modelDescription.xml, not from the FMUs' code.

A property that both builds have is tested once, parametrized by build
(``helpers.by_build``: the pythonfmu FMUs and the native ones, PneumaticIsolationTable,
MultirateMPCController and RateTransition); where the builds answer differently
(:data:`REFUSED`, the log category of a refusal, fmi2SetDebugLogging) the test
says so. The native build's own behaviour is in tests/test_native_fmi.py.
"""

import json
import textwrap
import zipfile
from xml.etree.ElementTree import fromstring

import pytest
from fmpy import read_model_description

from helpers import CLOSED_LOOP, CONTROLLER, NONLINEAR, PLANT, RATE, by_build
from warm_python import run_warm

MODELS = [PLANT, NONLINEAR, CONTROLLER, RATE]
#: The status of a refused call other than fmi2DoStep, by build: the native FMUs return
#: fmi2Error; pythonfmu 0.7.0 can only return fmi2Fatal (the instance survives it and stays
#: unchanged, fmu_support/slave.py). A refused step is fmi2Discard in both.
REFUSED = {"python": 4, "native": 3}
#: The log category of such a refusal, by build.
REFUSAL_CATEGORY = {"python": "logStatusFatal", "native": "logStatusError"}
#: canHandleVariableCommunicationStepSize of each FMU (the same in both builds).
VARIABLE_STEPS = {PLANT: True, NONLINEAR: True, CONTROLLER: False, RATE: False,
                  CLOSED_LOOP: False}

# A driver around fmpy's raw FMI functions with a logger that keeps status and category.
DRIVER = '''
import ctypes, json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                       fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2FMUstate,
                       fmi2True, fmi2False)
from fmpy import calloc, free

LOG = []

def _logger(env, name, status, category, message):
    LOG.append((status, category.decode() if category else None,
                message.decode("utf-8", "replace") if message else ""))

_CB = fmi2CallbackLoggerTYPE(_logger)


class Dut:
    """One FMU instance driven by raw FMI calls; every call returns its status."""

    def __init__(self, path, name="dut", guid=None, unzipdir=None):
        self.md = read_model_description(path)
        self.dir = unzipdir or extract(path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.slave = FMU2Slave(guid=guid or self.md.guid, unzipDirectory=self.dir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=name)
        self.cb = fmi2CallbackFunctions()
        self.cb.logger = _CB
        self.cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.slave.instantiate(loggingOn=True, callbacks=self.cb)
        self.f, self.c = self.slave._functions, self.slave.component

    def call(self, name, *args):
        return self.f[name](self.c, *args)

    def setup(self, start=0.0, stop=None):
        return self.call("fmi2SetupExperiment", fmi2False, 0.0, start,
                         fmi2False if stop is None else fmi2True, stop or 0.0)

    def init(self, stop=None, **params):
        assert self.setup(stop=stop) == 0
        assert self.call("fmi2EnterInitializationMode") == 0
        for name, value in params.items():
            assert self.set(name, value) == 0, LOG[-3:]
        assert self.call("fmi2ExitInitializationMode") == 0, LOG[-3:]

    def _buf(self, type_name, values=None, n=1):
        c = ctypes.c_double if type_name == "Real" else ctypes.c_int
        return (c * n)(*values) if values is not None else (c * n)()

    def set(self, name, value, as_type=None):
        var = self.vars[name]
        t = as_type or var.type
        vr = (ctypes.c_uint * 1)(var.valueReference)
        return self.call(f"fmi2Set{t}", vr, 1, self._buf(t, [value]))

    def get(self, name, as_type=None):
        var = self.vars[name]
        t = as_type or var.type
        vr = (ctypes.c_uint * 1)(var.valueReference)
        buf = self._buf(t)
        status = self.call(f"fmi2Get{t}", vr, 1, buf)
        return status, buf[0]

    def step(self, t, h):
        return self.call("fmi2DoStep", t, h, fmi2True)

    def get_state(self):
        s = fmi2FMUstate()
        assert self.call("fmi2GetFMUstate", ctypes.byref(s)) == 0
        return s

    def serialize(self, s):
        size = ctypes.c_size_t()
        assert self.call("fmi2SerializedFMUstateSize", s, ctypes.byref(size)) == 0
        buf = ctypes.create_string_buffer(size.value)
        assert self.call("fmi2SerializeFMUstate", s, buf, size) == 0
        return buf.raw

    def deserialize(self, data):
        s = fmi2FMUstate()
        buf = ctypes.create_string_buffer(data, len(data))
        assert self.call("fmi2DeSerializeFMUstate", buf, len(data), ctypes.byref(s)) == 0
        return s

    def logging(self, on, categories):
        arr = (ctypes.c_char_p * max(1, len(categories)))(*[c.encode() for c in categories])
        return self.call("fmi2SetDebugLogging", fmi2True if on else fmi2False,
                         len(categories), arr)

    def free(self):
        self.slave.freeInstance()


def since(k):
    return LOG[k:]


def report(**values):
    print("RESULT " + json.dumps(values))
'''


def drive(code, timeout=300):
    """Run ``code`` after the driver in a process of its own; return its RESULT dict."""
    proc = run_warm(DRIVER + textwrap.dedent(code), timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]           # no crash
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert lines, proc.stdout[-2000:] + proc.stderr[-2000:]
    return json.loads(lines[-1][len("RESULT "):])


# -- fmi2GetString / fmi2SetString -------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_get_string_is_refused_and_the_host_goes_on(fmus, model):
    r = drive(f"""
        d = Dut({str(fmus[model])!r})
        d.init()
        vr = (ctypes.c_uint * 2)(0, 1)
        out = (ctypes.c_char_p * 2)()
        k = len(LOG)
        first = d.call("fmi2GetString", vr, 2, out)
        msg = since(k)
        second = d.call("fmi2GetString", vr, 1, out)          # crashed the host before
        none = d.call("fmi2GetString", vr, 0, out)
        vals = (ctypes.c_char_p * 1)(b"x")
        set_status = d.call("fmi2SetString", vr, 1, vals)
        h = float(d.md.defaultExperiment.stepSize)
        step = d.step(0.0, h)
        real = d.get(next(v.name for v in d.md.modelVariables if v.causality == "output"
                          and v.type == "Real"))
        d.free()
        report(first=first, second=second, none=none, set_status=set_status, step=step,
               real_status=real[0], msg=[m[2] for m in msg])
    """)
    assert r["first"] != 0 and r["second"] != 0 and r["set_status"] != 0
    assert r["none"] == 0                                # no references: nothing to refuse
    assert any("no String variables" in m for m in r["msg"])
    assert r["step"] == 0 and r["real_status"] == 0    # the instance still works


# -- saved states ----------------------------------------------------------------------------
CORRUPTIONS = {
    "time is a string": ("time", "x"),
    "start_time is null": ("start_time", None),
    "values too short": ("values", [0.0]),
    "a value of the wrong type": ("values", "WRONG_VALUE"),
    "unknown FMI state": ("fmi_state", "running"),
    "core is a list": ("core", [1, 2]),
    "core field of the wrong type": ("core", "WRONG_CORE"),
    "core lacks a field": ("core", "MISSING_CORE"),
    "time outside the experiment": ("time", -5.0),
}


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_wrongly_typed_states_are_refused_by_name_and_change_nothing(fmus, model):
    r = drive(f"""
        d = Dut({str(fmus[model])!r})
        d.init()
        h = float(d.md.defaultExperiment.stepSize)
        for k in range(3):
            assert d.step(k * h, h) == 0
        good = json.loads(d.serialize(d.get_state()))
        outputs = [v.name for v in d.md.modelVariables if v.causality == "output"]
        before = [d.get(n)[1] for n in outputs]
        results = {{}}
        for label, (field, value) in {CORRUPTIONS!r}.items():
            bad = json.loads(json.dumps(good))
            if value == "WRONG_VALUE":
                bad["values"][0] = "0.1"
            elif value == "WRONG_CORE":
                key = sorted(bad["core"])[0]
                bad["core"][key] = "nonsense"
            elif value == "MISSING_CORE":
                del bad["core"][sorted(bad["core"])[0]]
            else:
                bad[field] = value
            k = len(LOG)
            status = d.call("fmi2SetFMUstate", d.deserialize(json.dumps(bad).encode()))
            results[label] = (status, [m[2] for m in since(k)])
        # A Python dict that is not a state at all (valid JSON, wrong shape).
        for label, text in (("a list", b"[1, 2]"), ("truncated", json.dumps(good).encode()[:40]),
                            ("random bytes", bytes(range(256)))):
            k = len(LOG)
            status = d.call("fmi2SetFMUstate", d.deserialize(text))
            results[label] = (status, [m[2] for m in since(k)])
        after = [d.get(n)[1] for n in outputs]
        step = d.step(3 * h, h)
        d.free()
        report(results=results, same=before == after, step=step)
    """)
    for label, (status, messages) in r["results"].items():
        assert status != 0, f"{label}: accepted"
        assert messages and "fmi2SetFMUstate" in " ".join(messages), label
    joined = {label: " ".join(m) for label, (_, m) in r["results"].items()}
    assert "time = 'x' is not a number" in joined["time is a string"]
    assert "start_time = None is not a number" in joined["start_time is null"]
    assert "values is not a list of" in joined["values too short"]
    assert "'0.1' is not a" in joined["a value of the wrong type"]
    assert "fmi_state = 'running'" in joined["unknown FMI state"]
    assert "core = [1, 2] is not a dict" in joined["core is a list"]
    assert "core." in joined["core field of the wrong type"]
    assert "lacks" in joined["core lacks a field"]
    assert "outside" in joined["time outside the experiment"]
    assert r["same"] and r["step"] == 0      # nothing was taken, the run goes on


# -- flags in modelDescription.xml -------------------------------------------------------------
@pytest.mark.parametrize("build, model", by_build())
def test_cosimulation_flags_say_what_the_fmu_needs_and_accepts(build_fmus, build, model):
    cs = read_model_description(str(build_fmus(build)[model])).coSimulation
    # A pythonfmu FMU runs on the host's Python; a native one is its binary alone.
    assert cs.needsExecutionTool is (build == "python")
    assert cs.canHandleVariableCommunicationStepSize is VARIABLE_STEPS[model]


@pytest.mark.slow
@pytest.mark.parametrize("build, model", by_build([RATE]))
def test_a_fixed_step_fmu_takes_only_its_first_step_size_a_divisor_of_t_y(build_fmus, build,
                                                                          model):
    r = drive(f"""
        d = Dut({str(build_fmus(build)[model])!r})
        d.init()
        k = len(LOG)
        odd = d.step(0.0, 0.003)                      # does not divide T_y = 20 ms
        msg = [m[2] for m in since(k)]
        first = d.step(0.0, 0.005)
        other = d.step(0.005, 0.01)                   # must stay 5 ms
        same = d.step(0.005, 0.005)
        d.free()
        report(odd=odd, msg=msg, first=first, other=other, same=same)
    """)
    assert r["odd"] == 2 and "must divide T_y" in " ".join(r["msg"])     # fmi2Discard
    assert r["first"] == 0 and r["other"] == 2 and r["same"] == 0


@pytest.mark.slow
def test_controller_warns_at_initialization_when_the_stop_time_is_off_its_grid(fmus):
    r = drive(f"""
        d = Dut({str(fmus[CONTROLLER])!r})
        k = len(LOG)
        d.init(stop=4.994)
        warned = [m for m in since(k) if m[0] == 1]
        steps = [d.step(j * 0.02, 0.02) for j in range(249)]      # to 4.98 s
        last = d.step(4.98, 0.014)                                 # to the stop time
        d.free()
        good = Dut({str(fmus[CONTROLLER])!r}, name="on grid")
        k = len(LOG)
        good.init(stop=5.0)
        quiet = [m for m in since(k) if m[0] == 1]
        good.free()
        report(warned=warned, steps=steps, last=last, quiet=quiet)
    """)
    assert len(r["warned"]) == 1
    status, category, text = r["warned"][0]
    assert category == "logStatusWarning" and "4.994" in text and "4.98" in text
    assert set(r["steps"]) == {0} and r["last"] == 2          # the short step: fmi2Discard
    assert r["quiet"] == []


# -- Initialization Mode ----------------------------------------------------------------------------
# The nonlinear plant publishes the pressures it computes from the air masses: p_a0 comes
# back through the polytrope, to round-off.
UNRELATED = {PLANT: (("k_m", 2000.0), 0.0), NONLINEAR: (("impulse", 0.5), 1e-12)}


@pytest.mark.slow
@pytest.mark.parametrize("build, model", by_build([PLANT, NONLINEAR]))
def test_plant_outputs_in_initialization_mode_follow_the_parameters(build_fmus, build, model):
    unrelated, rel = UNRELATED[model]
    r = drive(f"""
        d = Dut({str(build_fmus(build)[model])!r})
        d.setup()
        d.call("fmi2EnterInitializationMode")
        start = [d.get(n)[1] for n in ("z", "z_meas", "dz", "p_a")]
        d.set("z0", 0.003); d.set("p_a0", 120.0)
        first = [d.get(n)[1] for n in ("z", "z_meas", "p_a", "p_a_meas")]
        d.set(*{unrelated!r})                        # not an initial dependency of z
        unrelated = d.get("z")[1]
        d.set("sensor_noise", True); d.set("seed", 7)
        noisy = [d.get(n)[1] for n in ("z", "z_meas", "p_a_meas")]
        assert d.call("fmi2ExitInitializationMode") == 0
        after = [d.get(n)[1] for n in ("z", "z_meas", "p_a_meas")]
        d.free()
        report(start=start, first=first, unrelated=unrelated, noisy=noisy, after=after)
    """)
    assert r["start"] == [0.0, 0.0, 0.0, 0.0]
    assert r["first"][:2] == [0.003, 0.003]                 # the values just set
    assert r["first"][2:] == pytest.approx([120.0, 120.0], rel=rel, abs=0)
    assert r["first"][2] == r["first"][3]                   # no noise yet
    assert r["unrelated"] == 0.003
    z, z_meas, p_meas = r["noisy"]
    assert z == 0.003 and z_meas != z and p_meas != 120.0     # noise from the seed, now
    assert r["after"] == r["noisy"]                            # what exit publishes


@pytest.mark.slow
@pytest.mark.parametrize("build, model", by_build([PLANT]))
def test_outputs_in_initialization_mode_follow_each_set_and_reset_starts_over(build_fmus, build,
                                                                              model):
    r = drive(f"""
        d = Dut({str(build_fmus(build)[model])!r})
        d.setup(); d.call("fmi2EnterInitializationMode")
        d.set("z0", 0.001)
        first = [d.get(n)[1] for n in ("z", "z_meas")]     # from the parameters set so far
        d.set("z0", 0.002)
        second = d.get("z")[1]
        assert d.call("fmi2ExitInitializationMode") == 0
        assert d.step(0.0, 0.01) == 0
        reset = d.call("fmi2Reset")
        k = len(LOG)
        after_reset = d.get("z")[0]                         # instantiated again
        msg = [m[2] for m in since(k)]
        d.init()
        again = d.get("z")[1]
        step = d.step(0.0, 0.01)
        d.free()
        report(first=first, second=second, reset=reset, after_reset=after_reset, msg=msg,
               again=again, step=step)
    """)
    assert r["first"] == [0.001, 0.001] and r["second"] == 0.002
    assert r["reset"] == 0
    assert r["after_reset"] == REFUSED[build]
    assert "fmi2GetReal is not allowed in instantiated" in " ".join(r["msg"])
    assert r["again"] == 0.0 and r["step"] == 0               # z0 back at its start value


# Each parameter is moved off its start value: halved (the linear plant, any value >= 0 is
# physical) or by 1 % (the nonlinear plant: n_poly, r_lam and P_s have narrow ranges).
@pytest.mark.slow
@pytest.mark.parametrize("model, moved", [(PLANT, "start * 0.5 + 0.001"),
                                          (NONLINEAR, "start * 1.01 if start else 0.001")])
def test_initial_unknowns_depend_only_on_their_declared_parameters(fmus, model, moved):
    md = read_model_description(str(fmus[model]))
    deps = {u.variable.name: {v.name for v in u.dependencies} for u in md.initialUnknowns}
    params = {v.name: v for v in md.modelVariables if v.causality == "parameter" and v.type == "Real"}
    r = drive(f"""
        d = Dut({str(fmus[model])!r})
        d.setup(); d.call("fmi2EnterInitializationMode")
        d.set("sensor_noise", True)
        outputs = {sorted(deps)!r}
        base = {{n: d.get(n)[1] for n in outputs}}
        changed = {{}}
        for p, start in {[(n, float(v.start)) for n, v in params.items()]!r}:
            assert d.set(p, {moved}) == 0, p
            now = {{n: d.get(n) for n in outputs}}
            assert all(s == 0 for s, _ in now.values()), p
            changed[p] = [n for n in outputs if now[n][1] != base[n]]
            d.set(p, start)
        d.free()
        report(changed=changed)
    """)
    for param, outputs in r["changed"].items():
        for out in outputs:
            assert param in deps[out], f"{out} changed with {param}, not a declared dependency"
    assert {"z", "z_meas"} <= set(r["changed"]["z0"]) and "p_a" in r["changed"]["p_a0"]
    assert r["changed"]["sigma_z"] == ["z_meas"]


@pytest.mark.slow
@pytest.mark.parametrize("model, params", [
    (CONTROLLER, {"method": 3, "kalman": True}), (RATE, {"T_y": 0.04})])
def test_outputs_in_initialization_mode_are_what_exit_publishes(fmus, model, params):
    r = drive(f"""
        d = Dut({str(fmus[model])!r})
        d.setup(); d.call("fmi2EnterInitializationMode")
        for n, v in {params!r}.items():
            assert d.set(n, v) == 0
        outputs = [v.name for v in d.md.modelVariables if v.causality == "output"]
        during = [d.get(n) for n in outputs]
        assert d.call("fmi2ExitInitializationMode") == 0
        after = [d.get(n)[1] for n in outputs]
        d.free()
        report(during=during, after=after, outputs=outputs)
    """)
    assert all(status == 0 for status, _ in r["during"])
    assert [v for _, v in r["during"]] == r["after"]
    # Before the first measurement the controller commands nothing: every U and u is 0.
    for name, value in zip(r["outputs"], r["after"]):
        if name == "u" or name.startswith("U["):
            assert value == 0.0


# -- state masks -----------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("build, model", by_build())
def test_calls_outside_their_fmi_states_are_refused(build_fmus, build, model):
    r = drive(f"""
        d = Dut({str(build_fmus(build)[model])!r})
        out = next(v.name for v in d.md.modelVariables if v.causality == "output" and v.type == "Real")
        k = len(LOG)
        get_instantiated = d.get(out)[0]
        msg_get = [m[2] for m in since(k)]
        d.setup(); d.call("fmi2EnterInitializationMode")
        k = len(LOG)
        terminate_init = d.call("fmi2Terminate")
        msg_term = [m[2] for m in since(k)]
        get_init = d.get(out)[0]
        d.call("fmi2ExitInitializationMode")
        terminate_step = d.call("fmi2Terminate")
        get_terminated = d.get(out)[0]
        terminate_again = d.call("fmi2Terminate")
        d.free()
        report(get_instantiated=get_instantiated, msg_get=msg_get, terminate_init=terminate_init,
               msg_term=msg_term, get_init=get_init, terminate_step=terminate_step,
               get_terminated=get_terminated, terminate_again=terminate_again)
    """)
    refused = REFUSED[build]
    assert r["get_instantiated"] == refused
    assert "fmi2GetReal is not allowed in instantiated" in " ".join(r["msg_get"])
    assert r["terminate_init"] == refused and "fmi2Terminate" in " ".join(r["msg_term"])
    assert r["get_init"] == 0 and r["terminate_step"] == 0 and r["get_terminated"] == 0
    assert r["terminate_again"] == refused


@pytest.mark.slow
@pytest.mark.parametrize("build, model", by_build())
def test_sets_after_terminate_are_refused_naming_the_state(build_fmus, build, model):
    # One variable of each type, one the FMU would take in step mode where there is one
    # (a Real input, a tunable Boolean); an FMU without Integers or Booleans is asked to
    # set its Real input through fmi2SetInteger/fmi2SetBoolean, refused for the state
    # before its type is looked at.
    r = drive(f"""
        d = Dut({str(build_fmus(build)[model])!r})
        d.init()
        h = float(d.md.defaultExperiment.stepSize)
        assert d.step(0.0, h) == 0
        variables = d.md.modelVariables
        real = next(v.name for v in variables if v.causality == "input" and v.type == "Real")
        pick = {{}}
        for t in ("Real", "Integer", "Boolean"):
            named = [v.name for v in variables if v.type == t and v.causality != "output"]
            tunable = [v.name for v in variables if v.type == t and v.variability == "tunable"]
            pick[t] = real if t == "Real" or not named else (tunable or named)[0]
        before = {{t: d.get(n)[1] for t, n in pick.items()}}
        outputs = [v.name for v in variables if v.causality == "output" and v.type == "Real"]
        out_before = [d.get(n)[1] for n in outputs]
        assert d.call("fmi2Terminate") == 0
        results = {{}}
        for t, name in pick.items():
            k = len(LOG)
            status = d.set(name, 1, as_type=t)
            results[t] = (name, status, [m[2] for m in since(k)])
        after = {{t: d.get(n) for t, n in pick.items()}}
        out_after = [d.get(n) for n in outputs]
        d.free()
        report(results=results, before=before, after=after, out_before=out_before,
               out_after=out_after)
    """)
    for type_name, (name, status, messages) in r["results"].items():
        assert status == REFUSED[build], (type_name, name, status, messages)
        text = " ".join(messages)
        assert f"fmi2Set{type_name} is not allowed in terminated" in text, (type_name, text)
    # Nothing was taken, and the instance still answers.
    for type_name, (status, value) in r["after"].items():
        assert status == 0 and value == r["before"][type_name], type_name
    assert [s for s, _ in r["out_after"]] == [0] * len(r["out_before"])
    assert [v for _, v in r["out_after"]] == r["out_before"]


REAL_INPUT = {PLANT: "u", NONLINEAR: "u", CONTROLLER: "z_meas", RATE: "U[1]",
              CLOSED_LOOP: "f_d"}


@pytest.mark.slow
@pytest.mark.parametrize("build, model", by_build())
def test_integer_and_boolean_sets_on_a_real_are_refused_by_name(build_fmus, build, model):
    real_input = REAL_INPUT[model]
    r = drive(f"""
        d = Dut({str(build_fmus(build)[model])!r})
        d.init()
        assert d.set({real_input!r}, 1e-4) == 0
        out = {{}}
        for t in ("Integer", "Boolean"):
            k = len(LOG)
            out[t] = (d.set({real_input!r}, 1, as_type=t), [m[2] for m in since(k)])
        value = d.get({real_input!r})[1]
        d.free()
        report(out=out, value=value)
    """)
    for type_name, (status, messages) in r["out"].items():
        assert status == REFUSED[build], type_name
        text = " ".join(messages)
        assert real_input in text and "of type Real" in text and f"not {type_name}" in text
    assert r["value"] == 1e-4                  # not 1.0


# -- GUID ------------------------------------------------------------------------------------
@pytest.mark.slow
def test_a_model_description_from_another_build_is_refused_at_instantiation(fmus, tmp_path):
    # pythonfmu does not pass fmi2Instantiate's GUID to Python; the FMU compares the
    # modelDescription.xml next to its resources with the GUID its build recorded.
    source = fmus[RATE]
    swapped = tmp_path / "RateTransition.fmu"
    other = "{12345678-0000-0000-0000-000000000000}"
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(swapped, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                guid = fromstring(data).get("guid")
                data = data.replace(guid.encode(), other.encode())
            zout.writestr(item, data)
    r = drive(f"""
        results = {{}}
        for label, path in (("swapped", {str(swapped)!r}), ("as built", {str(source)!r})):
            k = len(LOG)
            try:
                d = Dut(path, name=label)
                results[label] = ("instantiated", [])
                d.free()
            except Exception as exc:
                results[label] = ("refused", [m[2] for m in since(k)])
        report(results=results)
    """)
    assert r["results"]["as built"][0] == "instantiated"
    state, messages = r["results"]["swapped"]
    assert state == "refused"
    text = " ".join(messages)
    assert "GUID mismatch" in text and other in text and guid in text


# -- log categories ----------------------------------------------------------------------------
def _declared_categories(path):
    with zipfile.ZipFile(path) as z:
        root = fromstring(z.read("modelDescription.xml"))
    return [c.get("name") for c in root.iter("Category")]


def _warning_discard_and_refusal(path, categories):
    """A NaN measurement (a warning), a step of negative size (fmi2Discard) and a set of a
    fixed parameter in step mode (refused), with ``categories`` selected (None: none)."""
    return drive(f"""
        d = Dut({str(path)!r})
        d.init()
        if {categories!r} is not None:
            assert d.logging(True, {categories!r}) == 0
        k = len(LOG)
        d.set("z_meas", float("nan"))
        step = d.step(0.0, 0.02)
        discard = d.step(0.02, -1.0)
        refused = d.set("T_y", 0.04)                 # a fixed parameter in step mode
        got = since(k)
        d.free()
        report(got=got, step=step, discard=discard, refused=refused)
    """)


@pytest.mark.slow
@pytest.mark.parametrize("build, model", by_build([CONTROLLER]))
def test_every_message_has_a_declared_category(build_fmus, build, model):
    path = build_fmus(build)[model]
    declared = _declared_categories(path)
    assert {"logEvents", "logStatusWarning", "logStatusError", "logAll"} <= set(declared)
    r = _warning_discard_and_refusal(path, None)
    assert (1, "logStatusWarning") in {(s, c) for s, c, _ in r["got"]}
    assert (2, "logStatusDiscard") in {(s, c) for s, c, _ in r["got"]}
    for status, category, text in r["got"]:
        if category is None:
            # Only pythonfmu's own fmi2Fatal report of a refusal comes without one
            # (pythonfmu 0.7.0 logs it with no category; a documented limit).
            assert build == "python", text
            assert status == 4 and text.startswith("Fatal py exception encountered"), text
        else:
            assert category in declared, text
    assert any("fixed parameter" in t for _, _, t in r["got"])
    assert r["discard"] == 2 and r["refused"] == REFUSED[build]


@pytest.mark.slow
@pytest.mark.parametrize("build, model", by_build([CONTROLLER]))
def test_log_all_delivers_every_message(build_fmus, build, model):
    r = _warning_discard_and_refusal(build_fmus(build)[model], ["logAll"])
    texts = [t for _, _, t in r["got"]]
    assert any("valves closed" in t for t in texts)            # the warning
    assert any("communicationStepSize" in t for t in texts)    # the refused step
    assert any("fixed parameter" in t for t in texts)          # the refusal
    assert {c for _, c, _ in r["got"]} == {"logAll"}           # each as logAll


@pytest.mark.slow
@pytest.mark.parametrize("build, model", by_build([CONTROLLER]))
def test_a_selected_category_delivers_only_its_messages(build_fmus, build, model):
    path = build_fmus(build)[model]
    r = _warning_discard_and_refusal(path, ["logStatusWarning"])
    assert r["discard"] == 2 and r["refused"] == REFUSED[build]
    warnings = [m for m in r["got"] if m[1] == "logStatusWarning"]
    assert warnings and all(s == 1 for s, _, _ in warnings)
    others = [m for m in r["got"] if m[1] != "logStatusWarning"]
    if build == "python":
        assert others == []                   # the refused step and the refusal: not shown
    else:
        # The native FMUs deliver every error whatever is selected (no silent refusal);
        # the refused step is not shown.
        assert [(s, c) for s, c, _ in others] == [(3, "logStatusError")]
        assert "fixed parameter" in others[0][2]
    # The refusals' category alone: the refusal is delivered, the warning and the
    # refused step are not.
    r = _warning_discard_and_refusal(path, [REFUSAL_CATEGORY[build]])
    assert r["discard"] == 2 and r["refused"] == REFUSED[build]
    assert r["got"] and {c for _, c, _ in r["got"]} == {REFUSAL_CATEGORY[build]}
    assert any("fixed parameter" in t for _, _, t in r["got"])
    assert all(s == REFUSED[build] for s, _, _ in r["got"])


@pytest.mark.slow
@pytest.mark.parametrize("build, model", by_build([PLANT]))
def test_an_unknown_category_is_reported_by_name(build_fmus, build, model):
    # The native FMU refuses fmi2SetDebugLogging at once (fmi2Error); pythonfmu 0.7.0
    # returns fmi2OK without asking the FMU, which reports the category at its next call.
    r = drive(f"""
        d = Dut({str(build_fmus(build)[model])!r})
        d.init()
        k = len(LOG)
        status = d.logging(True, ["logEvents", "noSuchCategory"])
        d.call("fmi2Terminate")
        got = since(k)
        d.free()
        report(status=status, got=got)
    """)
    assert r["status"] == {"python": 0, "native": 3}[build]
    errors = [(c, t) for s, c, t in r["got"] if s == 3]
    assert len(errors) == 1
    category, text = errors[0]
    assert category == "logStatusError" and "'noSuchCategory'" in text and "logEvents" in text
    assert "unknown log category 'noSuchCategory'" in text


@pytest.mark.slow
def test_the_controller_step_with_a_bad_measurement_logs_a_warning(fmus):
    # pythonfmu's doStep can return only fmi2OK or fmi2Discard: the warning is in the
    # log (status fmi2Warning) and in measurement_ok, the status stays OK (a documented limit).
    r = drive(f"""
        d = Dut({str(fmus[CONTROLLER])!r})
        d.init()
        d.set("z_meas", 2e-4); d.step(0.0, 0.02)
        acting = [d.get(f"U[{{j}}]")[1] for j in range(1, 5)]
        k = len(LOG)
        d.set("z_meas", float("nan")); status = d.step(0.02, 0.02)
        warned = [m for m in since(k) if m[0] == 1]
        closed = [d.get(f"U[{{j}}]")[1] for j in range(1, 5)] + [d.get("measurement_ok")[1]]
        d.free()
        report(acting=acting, status=status, warned=warned, closed=closed)
    """)
    assert any(r["acting"])                      # 0.2 mm up: the valves act
    assert r["status"] == 0 and len(r["warned"]) == 1 and "z_meas = nan" in r["warned"][0][2]
    assert r["closed"] == [0.0, 0.0, 0.0, 0.0, 0]


# -- absurd finite values ------------------------------------------------------------------------
@pytest.mark.slow
def test_absurd_finite_values_are_refused_or_treated_as_bad_measurements(fmus):
    md = {m: read_model_description(str(fmus[m])) for m in (PLANT, CONTROLLER)}
    bound = {v.name: float(v.max) for v in md[PLANT].modelVariables if v.max is not None}
    r = drive(f"""
        p = Dut({str(fmus[PLANT])!r})
        p.setup(); p.call("fmi2EnterInitializationMode")
        k = len(LOG)
        sigma = p.set("sigma_z", 1e308)
        msg_sigma = [m[2] for m in since(k)]
        p.call("fmi2ExitInitializationMode")
        k = len(LOG)
        u = p.set("u", 1e300)                               # the step-mode fast path
        msg_u = [m[2] for m in since(k)]
        p.set("u", 2e-4); p.set("sensor_noise", True); p.set("sigma_z", 1.0)
        step = p.step(0.0, 0.005)
        z_meas = p.get("z_meas")[1]
        p.free()
        c = Dut({str(fmus[CONTROLLER])!r})
        c.init()
        c.set("z_meas", 1e308)
        k = len(LOG)
        status = c.step(0.0, 0.02)
        warned = [m[2] for m in since(k) if m[0] == 1]
        outs = [c.get(n)[1] for n in ("U[1]", "u", "J", "V", "dV", "z_hat")]
        ok = c.get("measurement_ok")[1]
        c.free()
        report(sigma=sigma, msg_sigma=msg_sigma, u=u, msg_u=msg_u, step=step, z_meas=z_meas,
               status=status, warned=warned, outs=outs, ok=ok)
    """)
    assert r["sigma"] != 0 and "sigma_z" in " ".join(r["msg_sigma"])
    assert f"{bound['sigma_z']:g}" in " ".join(r["msg_sigma"])         # names the bound
    assert r["u"] != 0 and "|u| <= " in " ".join(r["msg_u"])
    assert r["step"] == 0 and abs(r["z_meas"]) < 10                     # sigma at its bound: finite
    assert r["status"] == 0 and r["ok"] == 0
    assert r["warned"] and "1e+308" in r["warned"][0] and "beyond" in r["warned"][0]
    import math
    assert all(math.isfinite(x) for x in r["outs"]) and r["outs"][:2] == [0.0, 0.0]


def test_every_bound_is_declared_as_min_and_max(fmus):
    for model in MODELS:
        for v in read_model_description(str(fmus[model])).modelVariables:
            if v.type == "Real" and v.causality in ("parameter", "input") and "meas" not in v.name \
                    and v.name != "dV_threshold":
                assert v.max is not None and v.min is not None, f"{model}.{v.name}"
                assert float(v.min) <= float(v.start) <= float(v.max)


# -- sys.path ------------------------------------------------------------------------------------
@pytest.mark.slow
def test_sys_path_stays_flat_over_600_instantiations(fmus):
    r = drive(f"""
        base = len(sys.path)
        lengths = []
        for k in range(600):
            d = Dut({str(fmus[RATE])!r}, name=f"i{{k}}") if k == 0 else d
            if k:
                d.slave.instantiate(loggingOn=True, callbacks=d.cb)
                d.c = d.slave.component
            d.free()
            lengths.append(len(sys.path))
        report(base=base, first=lengths[0], last=lengths[-1], most=max(lengths),
               resources=[p for p in sys.path if p.endswith("resources")])
    """, timeout=600)
    assert r["base"] == r["first"] == r["last"] == r["most"]
    assert r["resources"] == []


# -- the nonlinear plant: physical parameters, the physical domain -----------------------------
def _equilibrium(path):
    """``P0`` [Pa] and the equilibrium air masses ``M_a0``, ``M_b0`` [kg] from the start values.

    ``P0 = P_atm + m g / A_e``, ``rho0 = P0 / (R T)``, ``M = rho0 V`` (docs/nonlinear_model.md).
    """
    s = {v.name: float(v.start) for v in read_model_description(str(path)).modelVariables
         if v.causality == "parameter" and v.type == "Real"}
    P0 = s["P_atm"] + s["m"] * s["g"] / s["A_e"]
    rho0 = P0 / (s["R"] * s["T"])
    return P0, rho0 * s["V_a0"], rho0 * s["V_b"], s


@pytest.mark.slow
@pytest.mark.parametrize("name, value, text", [
    ("V_a0", 0.0, "V_a0 = 0.0 m3 must be finite and > 0"),
    ("V_b", -1e-3, "V_b = -0.001 m3 must be finite and > 0"),
    ("A_e", 0.0, "A_e = 0.0 m2 must be finite and > 0"),
    ("P_atm", 0.0, "P_atm = 0.0 Pa must be finite and > 0"),
    ("T", 0.0, "T = 0.0 K must be finite and >= 1"),
    ("C_exh", -1e-9, "C_exh = -1e-09 m3/(s.Pa) must be finite and > 0"),
    ("n_poly", 0.99, "n_poly = 0.99 must be in [1, 1.67]"),
    ("n_poly", 1.7, "n_poly = 1.7 must be in [1, 1.67]"),
    ("b", 1.0, "b = 1.0 must be in (0, 1)"), ("G_minus", 1e-4, "G_minus = 0.0001 kg/s must be < 0")])
def test_nonlinear_plant_refuses_a_non_physical_value_when_it_is_set(fmus, name, value, text):
    # Each value alone is judged by the variable table's check, in its words and unit.
    r = drive(f"""
        d = Dut({str(fmus[NONLINEAR])!r})
        d.setup(); d.call("fmi2EnterInitializationMode")
        k = len(LOG)
        set_status = d.set({name!r}, {value!r})
        refusal = [m[2] for m in since(k)]
        exit_status = d.call("fmi2ExitInitializationMode")      # nothing was taken
        d.free()
        report(set_status=set_status, refusal=refusal, exit_status=exit_status)
    """)
    assert r["set_status"] == REFUSED["python"]
    assert any(text in m for m in r["refusal"]), r["refusal"]
    assert r["exit_status"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("name, value, bound", [
    ("P_s", "just below P0", "equilibrium pressure P0 = P_atm + m g / A_e"),
    ("r_lam", 0.4, "(b = 0.5, 1)")])
def test_nonlinear_plant_refuses_non_physical_parameters_when_initialization_ends(
        fmus, name, value, bound):
    P0, _, _, start = _equilibrium(fmus[NONLINEAR])
    if value == "just below P0":
        value = P0 * (1 - 1e-6)
    r = drive(f"""
        d = Dut({str(fmus[NONLINEAR])!r})
        d.setup(); d.call("fmi2EnterInitializationMode")
        set_status = d.set({name!r}, {value!r})        # each value alone may be fine: accepted
        k = len(LOG)
        get_status = d.get("p_a")[0]                   # the InitialUnknowns need the core
        exit_status = d.call("fmi2ExitInitializationMode")
        refusal = [m[2] for m in since(k)]
        # Nothing was taken: with the start value back, the same instance initializes.
        d.set({name!r}, {start[name]!r})
        again = d.call("fmi2ExitInitializationMode")
        step = d.step(0.0, 0.005)
        d.free()
        report(set_status=set_status, get_status=get_status, exit_status=exit_status,
               refusal=refusal, again=again, step=step)
    """)
    assert r["set_status"] == 0
    # Refused (pythonfmu returns fmi2Fatal for any refusal; the instance stays usable).
    assert r["get_status"] != 0 and r["exit_status"] in (3, 4)
    lines = [m for m in r["refusal"] if "exit_initialization_mode" in m]
    assert len(lines) == 1, r["refusal"]
    assert f"parameter {name}" in lines[0] and bound in lines[0], lines[0]
    assert r["again"] == 0 and r["step"] == 0


@pytest.mark.slow
def test_nonlinear_plant_takes_a_supply_pressure_just_above_p0(fmus):
    P0, _, _, _ = _equilibrium(fmus[NONLINEAR])
    r = drive(f"""
        d = Dut({str(fmus[NONLINEAR])!r})
        d.init(P_s={P0 * (1 + 1e-6)!r})
        d.set("u", 2.7e-4)
        steps = [d.step(j * 0.005, 0.005) for j in range(10)]
        d.free()
        report(steps=steps)
    """)
    assert r["steps"] == [0] * 10


STATE_OUTPUTS = ["z", "dz", "p_a", "p_b", "z_meas", "dz_meas", "p_a_meas", "p_b_meas", "u_act"]


@pytest.mark.slow
def test_a_step_out_of_the_physical_domain_is_refused_and_changes_nothing(fmus):
    # A downward force at the bound on a 7 kg table: the spring's volume would vanish
    # within the step. The twin instance never sees that step; the command tried with it
    # (the full supply flow) must leave no trace in the delay line either.
    r = drive(f"""
        outputs = {STATE_OUTPUTS!r}
        d, twin = Dut({str(fmus[NONLINEAR])!r}, "dut"), Dut({str(fmus[NONLINEAR])!r}, "twin")
        h = 0.005
        for x in (d, twin):
            x.init(impulse=0.0)
            for j in range(3):
                x.set("u", 2.7e-4 if j == 1 else 0.0)
                assert x.step(j * h, h) == 0
        saved = d.get_state()
        before = [d.get(n)[1] for n in outputs]
        d.set("u", 2.7e-4); d.set("f_d", -1e6)
        k = len(LOG)
        refused = d.step(3 * h, h)
        messages = [m for m in since(k)]
        kept = [d.get(n) for n in outputs]
        rows, twin_rows = [], []
        for x, out in ((d, rows), (twin, twin_rows)):
            x.set("u", 0.0); x.set("f_d", 0.0)
            for j in range(3, 13):
                assert x.step(j * h, h) == 0
                out.append([x.get(n)[1] for n in outputs])
        restored = d.call("fmi2SetFMUstate", saved)
        at_saved = [d.get(n)[1] for n in outputs]
        replay = []
        for j in range(3, 13):
            assert d.step(j * h, h) == 0
            replay.append([d.get(n)[1] for n in outputs])
        d.free(); twin.free()
        report(before=before, refused=refused, messages=messages, kept=kept, rows=rows,
               twin_rows=twin_rows, restored=restored, at_saved=at_saved, replay=replay)
    """)
    assert r["refused"] == 2                                     # fmi2Discard
    text = " ".join(m for s, c, m in r["messages"] if c == "logStatusDiscard")
    assert "refused" in text and "physical domain" in text and "kept" in text, r["messages"]
    assert [s for s, _ in r["kept"]] == [0] * len(STATE_OUTPUTS)
    assert [v for _, v in r["kept"]] == r["before"]              # the previous values
    assert r["rows"] == r["twin_rows"]                           # as if never tried
    assert max(abs(row[0]) for row in r["rows"]) > 1e-7          # (the loop did move)
    assert r["restored"] == 0 and r["at_saved"] == r["before"] and r["replay"] == r["rows"]


@pytest.mark.slow
def test_a_table_too_fast_for_the_isothermal_spring_is_refused_and_restorable(fmus):
    # 100 m/s into an isothermal spring: V / V0 = exp(-kinetic energy / (P0 V0)) is below
    # the smallest float, so the volume vanishes numerically within the first step.
    r = drive(f"""
        outputs = {STATE_OUTPUTS!r}
        d = Dut({str(fmus[NONLINEAR])!r})
        d.init(n_poly=1.0, dz0=-100.0, impulse=0.0)
        saved = d.get_state()
        before = [d.get(n)[1] for n in outputs]
        k = len(LOG)
        refused = [d.step(0.0, 0.005), d.step(0.0, 0.001)]
        messages = [m[2] for m in since(k)]
        kept = [d.get(n)[1] for n in outputs]
        restored = d.call("fmi2SetFMUstate", saved)
        at_saved = [d.get(n)[1] for n in outputs]
        terminate = d.call("fmi2Terminate")
        d.free()
        report(before=before, refused=refused, messages=messages, kept=kept, restored=restored,
               at_saved=at_saved, terminate=terminate)
    """)
    assert r["before"][1] == -100.0
    assert r["refused"] == [2, 2] and len(r["messages"]) == 2
    assert all("physical domain" in m and "t = 0.0 s is kept" in m for m in r["messages"])
    assert r["kept"] == r["before"]
    assert r["restored"] == 0 and r["at_saved"] == r["before"] and r["terminate"] == 0


@pytest.mark.slow
def test_nonlinear_saved_states_outside_the_domain_are_refused_by_name(fmus):
    P0, M_a0, M_b0, start = _equilibrium(fmus[NONLINEAR])
    V_a0, A_e = start["V_a0"], start["A_e"]
    nan, inf = float("nan"), float("inf")

    def y(good, index, value):
        out = list(good)
        out[index] = value
        return out
    r = drive(f"""
        nan, inf = float("nan"), float("inf")
        d = Dut({str(fmus[NONLINEAR])!r})
        d.init()
        h = 0.005
        for j in range(3):
            d.set("u", 2.7e-4 if j == 0 else 0.0)
            assert d.step(j * h, h) == 0
        good = json.loads(d.serialize(d.get_state()))
        report(y=good["core"]["y"])
    """)
    good_y = r["y"]
    assert len(good_y) == 7 and good_y[6] > 0                   # 6 deviations, the next step
    cases = {
        "6 numbers": (good_y[:6], "core.y is not a list of 7"),
        "8 numbers": (good_y + [0.0], "core.y is not a list of 7"),
        "NaN velocity": (y(good_y, 1, nan), "is not finite"),
        "infinite z": (y(good_y, 0, inf), "is not finite"),
        "no next step": (y(good_y, 6, 0.0), "core.y[6]"),
        "a negative next step": (y(good_y, 6, -1e-3), "core.y[6]"),
        "no air in the spring": (y(good_y, 2, -1.5 * M_a0), "physical domain"),
        "no air in the tank": (y(good_y, 3, -1.01 * M_b0), "physical domain"),
        "no spring volume": (y(good_y, 0, -1.01 * V_a0 / A_e), "physical domain"),
        "a pressure beyond any float": (y(good_y, 2, 1e300), "largest float"),
        "a valve open 500 %": (y(good_y, 4, 5.0), "[0, 1]"),
        "a command held after the state's time": ("DELAY", "after the state's time"),
    }
    r = drive(f"""
        nan, inf = float("nan"), float("inf")
        outputs = {STATE_OUTPUTS!r}
        d = Dut({str(fmus[NONLINEAR])!r})
        d.init()
        h = 0.005
        for j in range(3):
            d.set("u", 2.7e-4 if j == 0 else 0.0)
            assert d.step(j * h, h) == 0
        good = json.loads(d.serialize(d.get_state()))
        before = [d.get(n)[1] for n in outputs]
        results = {{}}
        for label, (new_y, _) in {cases!r}.items():
            bad = json.loads(json.dumps(good))
            if new_y == "DELAY":
                bad["core"]["delay_times"].append(bad["core"]["t"] + 1.0)
                bad["core"]["delay_values"].append(0.0)
            else:
                bad["core"]["y"] = new_y
            k = len(LOG)
            status = d.call("fmi2SetFMUstate", d.deserialize(json.dumps(bad).encode()))
            results[label] = (status, [m[2] for m in since(k)])
        # Half the spring's air gone is still a state of the table: taken.
        half = json.loads(json.dumps(good))
        half["core"]["y"][2] = -0.5 * {M_a0!r}
        half_status = d.call("fmi2SetFMUstate", d.deserialize(json.dumps(half).encode()))
        half_step = d.step(3 * h, h)
        half_p_a = d.get("p_a")[1]
        back = d.call("fmi2SetFMUstate", d.deserialize(json.dumps(good).encode()))
        after = [d.get(n)[1] for n in outputs]
        step = d.step(3 * h, h)
        d.free()
        report(results=results, half_status=half_status, half_step=half_step,
               half_p_a=half_p_a, back=back, same=before == after, step=step)
    """)
    for label, (_, words) in cases.items():
        status, messages = r["results"][label]
        text = " ".join(messages)
        assert status != 0, f"{label}: accepted"
        assert "fmi2SetFMUstate" in text and words in text, (label, text)
    # The core was taken: with half the air the polytrope puts the spring at P0 (1/2)^n_poly;
    # over the step the tank's air flows back and the falling table compresses the spring,
    # both only raise it, and 5 ms is far too short to refill it (the tank's time constant).
    assert r["half_status"] == 0 and r["half_step"] == 0
    lowest = P0 * (0.5 ** start["n_poly"] - 1)
    assert lowest * (1 + 1e-9) <= r["half_p_a"] < -0.25 * P0, (r["half_p_a"], lowest)
    assert r["back"] == 0 and r["same"] and r["step"] == 0


@pytest.mark.slow
def test_absurd_values_on_the_nonlinear_plant_are_refused_at_the_set_by_their_bound(fmus):
    # The physical bound |value| <= bound of the table (the declared max is narrower where
    # a range check is: n_poly <= 1.67).
    from plant_fmu.variables import NONLINEAR_VARIABLES
    bound = {v.name: v.bound for v in NONLINEAR_VARIABLES if v.bound is not None}
    r = drive(f"""
        d = Dut({str(fmus[NONLINEAR])!r})
        d.setup(); d.call("fmi2EnterInitializationMode")
        out = {{}}
        for name, value in (("m", 1e300), ("k", -1e300), ("V_a0", 1e30), ("P_s", 1e300),
                            ("tolerance", 0.5), ("n_poly", 1e9)):
            k = len(LOG)
            out[name] = (d.set(name, value), [m[2] for m in since(k)])
        exit_status = d.call("fmi2ExitInitializationMode")    # with the start values
        k = len(LOG)
        u = d.set("u", 1e300)
        msg_u = [m[2] for m in since(k)]
        d.set("u", 0.0)
        step = d.step(0.0, 0.005)
        d.free()
        report(out=out, exit_status=exit_status, u=u, msg_u=msg_u, step=step)
    """)
    for name, (status, messages) in r["out"].items():
        text = " ".join(messages)
        assert status != 0 and name in text, (name, text)
        assert f"{bound[name]:g}" in text, (name, text)        # names the bound
    assert r["exit_status"] == 0 and r["step"] == 0
    assert r["u"] != 0 and "|u| <= " in " ".join(r["msg_u"])
