"""The checks of scripts/evaluate_pythonfmu3.py: FMI 3.0 calls through fmpy, one process each.

Every check is Python code run after :data:`DRIVER` in a fresh interpreter; it
ends with ``report(...)`` and a judge turns the reported values into
``(passed, detail)``. The expectation of each is what the FMI 2.0 pythonfmu
FMUs do in the test named beside it (tests/test_fmi_conformance.py and
neighbours): a refused call returns an error status (pythonfmu: fmi2Fatal, the
only one it can return) with a message naming the call, and the instance
stays alive and unchanged; a refused step is Discard.
"""

from __future__ import annotations

DRIVER = r'''
import ctypes, json, sys
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave, fmi3FMUState, fmi3True, fmi3False, fmi3Boolean, fmi3Float64

LOG = []

def _log(env, status, category, message):
    LOG.append((status, category.decode() if category else None,
                message.decode("utf-8", "replace") if message else ""))

TYPES = {"Float64": ctypes.c_double, "Int32": ctypes.c_int32, "Boolean": ctypes.c_bool,
         "Float32": ctypes.c_float}
PATH = sys.argv[1]
BYTES = ctypes.POINTER(ctypes.c_ubyte)


class Dut:
    """One FMI 3.0 instance driven by raw calls; every call returns its status."""

    def __init__(self, path=PATH, name="dut", token=None, unzipdir=None):
        self.md = read_model_description(path)
        self.dir = unzipdir or extract(path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.slave = FMU3Slave(guid=token or self.md.guid, unzipDirectory=self.dir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=name)
        self.slave.instantiate(loggingOn=True, logMessage=_log)
        self.f, self.c = self.slave._functions, self.slave.component

    def call(self, name, *args):
        return self.f[name](self.c, *args)

    def enter(self, start=0.0, stop=None):
        return self.call("fmi3EnterInitializationMode", fmi3False, 0.0, start,
                         fmi3False if stop is None else fmi3True, stop or 0.0)

    def init(self, start=0.0, stop=None, **params):
        assert self.enter(start, stop) == 0, LOG[-3:]
        for name, value in params.items():
            assert self.set(name, value) == 0, LOG[-3:]
        assert self.call("fmi3ExitInitializationMode") == 0, LOG[-3:]

    def set_vr(self, vr, value, t):
        return self.call(f"fmi3Set{t}", (ctypes.c_uint32 * 1)(vr), 1, (TYPES[t] * 1)(value), 1)

    def get_vr(self, vr, t):
        buf = (TYPES[t] * 1)()
        status = self.call(f"fmi3Get{t}", (ctypes.c_uint32 * 1)(vr), 1, buf, 1)
        return status, buf[0]

    def set(self, name, value, as_type=None):
        var = self.vars[name]
        return self.set_vr(var.valueReference, value, as_type or var.type)

    def get(self, name, as_type=None):
        var = self.vars[name]
        return self.get_vr(var.valueReference, as_type or var.type)

    def outputs(self):
        return [self.get(v.name)[1] for v in self.md.modelVariables
                if v.causality == "output" and v.type == "Float64"]

    def step(self, t, h):
        ev, term, early, last = fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64()
        return self.call("fmi3DoStep", t, h, fmi3True, ctypes.byref(ev), ctypes.byref(term),
                         ctypes.byref(early), ctypes.byref(last))

    def get_state(self):
        s = fmi3FMUState()
        return self.call("fmi3GetFMUState", ctypes.byref(s)), s

    def serialize(self, s):
        size = ctypes.c_size_t()
        assert self.call("fmi3SerializedFMUStateSize", s, ctypes.byref(size)) == 0
        buf = ctypes.create_string_buffer(size.value)
        assert self.call("fmi3SerializeFMUState", s, ctypes.cast(buf, BYTES), size) == 0
        return buf.raw

    def deserialize(self, data):
        s = fmi3FMUState()
        buf = ctypes.create_string_buffer(data, len(data))
        return self.call("fmi3DeserializeFMUState", ctypes.cast(buf, BYTES), len(data),
                         ctypes.byref(s)), s

    def logging(self, on, categories):
        arr = (ctypes.c_char_p * max(1, len(categories)))(*[c.encode() for c in categories])
        return self.call("fmi3SetDebugLogging", fmi3True if on else fmi3False, len(categories),
                         arr)

    def free(self):
        self.call("fmi3FreeInstance")


def since(k):
    return [m[2] for m in LOG[k:]]


def report(**values):
    print("RESULT " + json.dumps(values), flush=True)


_md = read_model_description(PATH)
H = float(_md.defaultExperiment.stepSize)
INPUT = "u" if "f_d" in {v.name for v in _md.modelVariables} else "z_meas"
#: A Real parameter that must be finite (the plant's mass, the controller's T_y).
PARAMETER = "m" if INPUT == "u" else "T_y"
'''


def _refused(status):
    return status in (3, 4)


#: (name, FMI 2.0 counterpart, code, judge). ``judge(result) -> (passed, detail)``.
CHECKS = []


def check(name, counterpart):
    def register(fn):
        code, judge = fn()
        CHECKS.append((name, counterpart, code, judge))
        return fn
    return register


@check("get before initialization, then go on",
       "test_fmi_conformance::test_calls_outside_their_fmi_states_are_refused")
def _():
    code = '''
        d = Dut()
        out = next(v.name for v in d.md.modelVariables if v.causality == "output")
        k = len(LOG)
        status = d.get(out)[0]
        msgs = since(k)
        report(status=status, msgs=msgs)
        d.init()
        step = d.step(0.0, H)
        report(status=status, msgs=msgs, step=step, get=d.get(out)[0])
        d.free()
        report(status=status, msgs=msgs, step=step, get=0, freed=True)
    '''

    def judge(r):
        ok = (_refused(r["status"]) and any("not allowed in instantiated" in m for m in r["msgs"])
              and r.get("step") == 0 and r.get("freed"))
        return ok, f"status {r['status']}, then doStep {r.get('step', 'not reached')}"
    return code, judge


@check("terminate in initialization mode, and twice",
       "test_fmi_conformance::test_calls_outside_their_fmi_states_are_refused")
def _():
    code = '''
        d = Dut()
        d.enter()
        k = len(LOG)
        t_init = d.call("fmi3Terminate")
        msgs = since(k)
        report(t_init=t_init, msgs=msgs)
        exit_ = d.call("fmi3ExitInitializationMode")
        t_step = d.call("fmi3Terminate")
        t_again = d.call("fmi3Terminate")
        report(t_init=t_init, msgs=msgs, exit=exit_, t_step=t_step, t_again=t_again)
        d.free()
        report(t_init=t_init, msgs=msgs, exit=exit_, t_step=t_step, t_again=t_again, freed=True)
    '''

    def judge(r):
        ok = (_refused(r["t_init"]) and r.get("t_step") == 0 and _refused(r.get("t_again", 0))
              and r.get("freed"))
        return ok, (f"terminate in init {r['t_init']}, exit {r.get('exit', '-')}, terminate "
                    f"{r.get('t_step', '-')}, again {r.get('t_again', '-')}")
    return code, judge


@check("unknown value reference, then go on",
       "test_fuzz (fuzz_fmi.py: unknown valueReference) / test_slaves")
def _():
    code = '''
        d = Dut()
        d.init()
        assert d.step(0.0, H) == 0
        k = len(LOG)
        status = d.get_vr(99999, "Float64")[0]
        msgs = since(k)
        report(status=status, msgs=msgs)
        after = d.get(INPUT)[0]
        step = d.step(H, H)
        report(status=status, msgs=msgs, after=after, step=step)
        d.free()
        report(status=status, msgs=msgs, after=after, step=step, freed=True)
    '''

    def judge(r):
        ok = (_refused(r["status"]) and any("99999" in m for m in r["msgs"])
              and r.get("after") == 0 and r.get("step") == 0 and r.get("freed"))
        return ok, f"status {r['status']}, next get {r.get('after', 'not reached')}"
    return code, judge


@check("a parameter set to NaN refused by name, value unchanged",
       "test_slaves::test_refused_sets_name_the_variable_and_change_nothing")
def _():
    code = '''
        d = Dut()
        assert d.enter() == 0
        before = d.get(PARAMETER)[1]
        k = len(LOG)
        nan = d.set(PARAMETER, float("nan"))
        msgs = since(k)
        report(nan=nan, msgs=msgs)
        value = d.get(PARAMETER)[1]
        report(nan=nan, msgs=msgs, same=value == before)
        d.free()
        report(nan=nan, msgs=msgs, same=value == before, freed=True)
    '''

    def judge(r):
        ok = (_refused(r["nan"]) and any(" = nan" in m for m in r["msgs"]) and r.get("same")
              and r.get("freed"))
        return ok, (f"set NaN: status {r['nan']}, value unchanged "
                    f"{r.get('same', 'not reached')}")
    return code, judge


@check("Int32 set on a Real refused by name",
       "test_fmi_conformance::test_integer_and_boolean_sets_on_a_real_are_refused_by_name")
def _():
    code = '''
        d = Dut()
        d.init()
        assert d.set(INPUT, 1e-4) == 0
        k = len(LOG)
        status = d.set(INPUT, 1, as_type="Int32")
        msgs = since(k)
        report(status=status, msgs=msgs)
        value = d.get(INPUT)[1]
        report(status=status, msgs=msgs, value=value)
        d.free()
        report(status=status, msgs=msgs, value=value, freed=True)
    '''

    def judge(r):
        ok = (_refused(r["status"]) and any("of type Real" in m for m in r["msgs"])
              and r.get("value") == 1e-4 and r.get("freed"))
        return ok, f"status {r['status']}, value after {r.get('value', 'not reached')}"
    return code, judge


@check("refused step is Discard, the next step goes on",
       "test_slaves::test_a_step_past_the_stop_time_or_of_no_length_is_refused_and_changes_"
       "nothing")
def _():
    code = '''
        d = Dut()
        d.init()
        k = len(LOG)
        wrong = d.step(0.5, H)           # not the instance's time
        msgs = since(k)
        report(wrong=wrong, msgs=msgs)
        right = d.step(0.0, H)
        d.free()
        report(wrong=wrong, msgs=msgs, right=right, freed=True)
    '''

    def judge(r):
        ok = r["wrong"] == 2 and r.get("right") == 0 and r.get("freed")
        return ok, f"wrong step {r['wrong']}, right step {r.get('right', 'not reached')}"
    return code, judge


@check("getFMUState / setFMUState replay bit for bit, serialized too",
       "test_fmu_state::test_restore_gives_bit_identical_runs")
def _():
    code = '''
        d = Dut()
        d.init()
        t = 0.0
        for _ in range(60):
            d.step(t, H); t += H
        status, s = d.get_state()
        t_saved = t
        def run(t):
            out = []
            for _ in range(40):
                assert d.step(t, H) == 0
                t += H
                out.append(d.outputs())
            return out
        first = run(t)
        restore = d.call("fmi3SetFMUState", s)
        second = run(t_saved)
        data = d.serialize(s)
        ds, s2 = d.deserialize(data)
        restore2 = d.call("fmi3SetFMUState", s2)
        third = run(t_saved)
        free_state = d.call("fmi3FreeFMUState", ctypes.byref(s))
        d.free()
        report(status=status, restore=restore, restore2=restore2, same=first == second,
               same_serialized=first == third, free_state=free_state, freed=True)
    '''

    def judge(r):
        ok = (r["status"] == 0 and r["restore"] == 0 and r["restore2"] == 0 and r["same"]
              and r["same_serialized"] and r["free_state"] == 0)
        return ok, (f"get {r['status']}, set {r['restore']}, replay equal {r['same']}, "
                    f"serialized replay equal {r['same_serialized']}")
    return code, judge


@check("bad serialized state refused by name, then go on",
       "test_fmu_state::test_bad_states_are_refused_and_the_instance_goes_on")
def _():
    code = '''
        d = Dut()
        d.init()
        assert d.step(0.0, H) == 0
        ds, s = d.deserialize(b"not a state")
        k = len(LOG)
        restore = d.call("fmi3SetFMUState", s)
        msgs = since(k)
        report(ds=ds, restore=restore, msgs=msgs)
        step = d.step(H, H)
        report(ds=ds, restore=restore, msgs=msgs, step=step)
        d.free()
        report(ds=ds, restore=restore, msgs=msgs, step=step, freed=True)
    '''

    def judge(r):
        ok = (r["ds"] == 0 and _refused(r["restore"]) and r.get("step") == 0
              and r.get("freed"))
        return ok, (f"deserialize {r['ds']}, setFMUState {r['restore']}, next step "
                    f"{r.get('step', 'not reached')}")
    return code, judge


@check("reset repeats the run bit for bit",
       "test_fmu_state::test_reset_repeats_the_run_bit_identically")
def _():
    code = '''
        d = Dut()
        def run():
            d.init()
            out, t = [], 0.0
            for _ in range(60):
                assert d.step(t, H) == 0
                t += H
                out.append(d.outputs())
            return out
        first = run()
        reset = d.call("fmi3Reset")
        second = run()
        d.free()
        report(reset=reset, same=first == second, freed=True)
    '''

    def judge(r):
        return r["reset"] == 0 and r["same"], f"reset {r['reset']}, equal {r['same']}"
    return code, judge


@check("free, then instantiate again", "test_cosim (FmuPair: instances made and freed per run)")
def _():
    code = '''
        d = Dut()
        d.init()
        d.step(0.0, H)
        first = d.outputs()
        d.free()
        e = Dut(unzipdir=d.dir, name="again")
        e.init()
        e.step(0.0, H)
        second = e.outputs()
        e.free()
        report(same=first == second, freed=True)
    '''

    def judge(r):
        return r["same"], f"same outputs {r['same']}"
    return code, judge


@check("two instances in one process are independent",
       "test_cosim / test_fmi_conformance (two FMUs of one process)")
def _():
    code = '''
        a = Dut(name="a")
        b = Dut(name="b", unzipdir=a.dir)
        a.init()
        b.init()
        assert a.set(INPUT, 1e-3) == 0 and b.set(INPUT, -1e-3) == 0
        t = 0.0
        for _ in range(40):
            assert a.step(t, H) == 0 and b.step(t, H) == 0
            t += H
        c = Dut(name="c", unzipdir=a.dir)
        c.init()
        assert c.set(INPUT, 1e-3) == 0
        t = 0.0
        for _ in range(40):
            assert c.step(t, H) == 0
            t += H
        oa, ob, oc = a.outputs(), b.outputs(), c.outputs()
        for x in (a, b, c):
            x.free()
        report(differ=oa != ob, same=oa == oc, freed=True)
    '''

    def judge(r):
        return r["differ"] and r["same"], (f"a != b {r['differ']}, a == c (same inputs) "
                                           f"{r['same']}")
    return code, judge


@check("calls after a refused call: several refusals, then free",
       "test_robustness::test_random_fmi_calls_never_crash_and_every_refusal_says_why")
def _():
    code = '''
        d = Dut()
        d.init()
        statuses = []
        for i in range(5):
            statuses.append(d.get_vr(99999 + i, "Float64")[0])
            report(statuses=statuses)
        statuses.append(d.step(0.0, H))
        report(statuses=statuses)
        d.free()
        report(statuses=statuses, freed=True)
    '''

    def judge(r):
        s = r["statuses"]
        ok = len(s) == 6 and all(_refused(x) for x in s[:5]) and s[5] == 0 and r.get("freed")
        return ok, f"statuses {s}"
    return code, judge


@check("instantiationToken of another build refused at instantiation",
       "test_fmi_conformance::test_a_model_description_from_another_build_is_refused_at_"
       "instantiation")
def _():
    code = '''
        try:
            d = Dut(token="{00000000-1111-2222-3333-444444444444}")
            accepted = True
            d.free()
        except Exception:
            accepted = False
        report(accepted=accepted, msgs=since(0))
    '''

    def judge(r):
        return not r["accepted"], ("accepted" if r["accepted"] else "refused") + \
            " a wrong instantiationToken"
    return code, judge


@check("unknown log category reported by name",
       "test_fmi_conformance::test_an_unknown_category_is_reported_by_name")
def _():
    code = '''
        d = Dut()
        k = len(LOG)
        status = d.logging(True, ["logNoSuchThing"])
        d.init()
        msgs = since(k)
        d.free()
        report(status=status, named=any("logNoSuchThing" in m for m in msgs), freed=True)
    '''

    def judge(r):
        return r["status"] != 0 or r["named"], (f"fmi3SetDebugLogging {r['status']}, "
                                                f"reported by name {r['named']}")
    return code, judge


@check("startTime other than 0 (fmi3EnterInitializationMode)",
       "test_slaves / cosim --start (fmi2SetupExperiment's startTime)")
def _():
    code = '''
        d = Dut()
        d.init(start=1.0)
        k = len(LOG)
        step = d.step(1.0, H)
        msgs = since(k)
        time = d.get_vr(len(d.md.modelVariables) - 1, "Float64")[1]
        d.free()
        report(step=step, msgs=msgs, time=time, freed=True)
    '''

    def judge(r):
        return r["step"] == 0, (f"doStep(1.0, h) status {r['step']}"
                                + (f": {r['msgs'][-1][:120]}" if r["msgs"] else ""))
    return code, judge


@check("a step past stopTime refused (Discard)",
       "test_slaves::test_a_step_past_the_stop_time_or_of_no_length_is_refused_and_changes_"
       "nothing")
def _():
    code = '''
        d = Dut()
        d.init(stop=H)
        first = d.step(0.0, H)
        past = d.step(H, H)
        d.free()
        report(first=first, past=past, freed=True)
    '''

    def judge(r):
        return r["first"] == 0 and r["past"] == 2, (f"step to stopTime {r['first']}, step "
                                                    f"past it {r['past']}")
    return code, judge


@check("sys.path stays flat over 200 instantiations",
       "test_fmi_conformance::test_sys_path_stays_flat_over_600_instantiations")
def _():
    code = '''
        first = Dut(name="i0")
        n0 = len(sys.path)
        first.free()
        for i in range(200):
            Dut(name=f"i{i + 1}", unzipdir=first.dir).free()
        report(growth=len(sys.path) - n0, freed=True)
    '''

    def judge(r):
        return r["growth"] <= 1, f"sys.path grew by {r['growth']} entries"
    return code, judge


@check("an FMI 3.0 function the FMU does not implement (fmi3GetFloat32)",
       "test_fmi_conformance::test_get_string_is_refused_and_the_host_goes_on")
def _():
    code = '''
        d = Dut()
        d.init()
        report(started=True)
        status = d.get_vr(0, "Float32")[0]
        report(status=status)
        d.free()
        report(status=status, freed=True)
    '''

    def judge(r):
        return "status" in r and _refused(r["status"]), (
            f"status {r['status']}" if "status" in r else "no status returned")
    return code, judge


@check("process exit after instantiate, a refused and a good step, free (40 processes)",
       "fmu_build/python_build.py _release_at_exit (pythonfmu 0.7.0 use-after-free at exit)")
def _():
    code = '''
        d = Dut()
        d.init()
        d.step(0.5, H)                   # refused (Discard), with a log message
        d.step(0.0, H)
        d.free()
        report(freed=True)
    '''

    def judge(r):
        return r.get("freed", False), "exit code 0"
    return code, judge


#: The plant + controller impulse scenario (Fig. 13's, proposed MPC, 5 s) through FMI 3.0
#: with the call sequence of cosim/host (cosim.host.loop.run_loop, controller first), and
#: through the FMI 2.0 pythonfmu FMUs with cosim.host.fmus.run_cosim, each in a process of its
#: own (an FMI 2.0 and an FMI 3.0 pythonfmu FMU of the same model cannot share one: the second
#: finds the first's entry module under the model's name). argv: "fmi3" or "fmi2", the plant,
#: the controller, the plant's parameters (JSON), the .npz file to write.
SCENARIO = r"""
import json, sys
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave
from cosim.host.fmi import ExtractedFmu
from cosim.host.fmus import run_cosim
from cosim.host.interface import CONTROLLER_DIAGNOSTICS, MEASUREMENTS, PLANT_OUTPUTS
from cosim.host.loop import run_loop
from cosim.host.schedule import Schedule

build, plant_path, controller_path, out = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[5]
plant_params = json.loads(sys.argv[4])
schedule = Schedule()


class Instance3:
    def __init__(self, path, name, params):
        md = read_model_description(path)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.types = {v.name: v.type for v in md.modelVariables}
        self.slave = FMU3Slave(guid=md.guid, unzipDirectory=extract(path),
                               modelIdentifier=md.coSimulation.modelIdentifier,
                               instanceName=name)
        self.slave.instantiate(loggingOn=True, logMessage=lambda *a: None)
        self.slave.enterInitializationMode(startTime=schedule.start_time,
                                           stopTime=schedule.stop_time)
        for n, v in params.items():
            getattr(self.slave, "set" + self.types[n])([self.vr[n]], [v])
        self.slave.exitInitializationMode()

    def getter(self, names):
        # One get per type (as the FMI 2.0 host's getter), the values in the order asked.
        by_type = {}
        for i, n in enumerate(names):
            by_type.setdefault(self.types[n], []).append((i, self.vr[n]))
        calls = [(getattr(self.slave, "get" + t), [i for i, _ in pairs], [vr for _, vr in pairs])
                 for t, pairs in by_type.items()]

        def get():
            values = [0.0] * len(names)
            for call, places, vrs in calls:
                for i, x in zip(places, call(vrs)):
                    values[i] = float(x)
            return values
        return get

    def stepper(self, h):
        def step(t):
            self.slave.doStep(t, h)      # fmpy raises on a status worse than warning
        return step


class Plant3:
    def __init__(self, inst):
        vr = [inst.vr["u"]]
        self.set_input = lambda u: inst.slave.setFloat64(vr, [u])
        self.step = inst.stepper(schedule.T_plant)
        self.outputs = inst.getter(PLANT_OUTPUTS)


class Controller3:
    def __init__(self, inst):
        self.n_outputs = sum(1 for n in inst.vr if n.startswith("U["))
        vrs = [inst.vr[n] for n in MEASUREMENTS]
        self.set_measurements = lambda y: inst.slave.setFloat64(vrs, list(y))
        self.step = inst.stepper(schedule.T_y)
        self.commands = inst.getter([f"U[{j}]" for j in range(1, self.n_outputs + 1)])
        self.diagnostics = inst.getter(CONTROLLER_DIAGNOSTICS)


if build == "fmi3":
    result = run_loop(schedule, Plant3(Instance3(plant_path, "plant", plant_params)),
                      Controller3(Instance3(controller_path, "controller",
                                            {"T_y": schedule.T_y})))
else:
    result = run_cosim(schedule, ExtractedFmu(plant_path), ExtractedFmu(controller_path),
                       plant_params, None)
np.savez(out, **result)
print("RESULT " + json.dumps({"rows": len(result["time"])}), flush=True)
"""


@check("fmi3InstantiateScheduledExecution of an FMU without that interface returns NULL",
       "(FMI 3.0 only; the native FMI 2.0 layer returns NULL for an unsupported fmuType)")
def _():
    code = '''
        md = read_model_description(PATH)
        d = Dut()
        f = d.slave._functions["fmi3InstantiateScheduledExecution"]
        report(started=True)
        from fmpy.fmi3 import (fmi3InstanceEnvironment, fmi3LogMessageCallback,
                               fmi3ClockUpdateCallback, fmi3LockPreemptionCallback,
                               fmi3UnlockPreemptionCallback)
        cb = fmi3LogMessageCallback(_log)
        inst = f(b"se", md.guid.encode(), (str(d.dir) + "/resources/").encode(), fmi3False,
                 fmi3True, fmi3InstanceEnvironment(), cb, fmi3ClockUpdateCallback(),
                 fmi3LockPreemptionCallback(), fmi3UnlockPreemptionCallback())
        report(null=not inst)
        d.free()
        report(null=not inst, freed=True)
    '''

    def judge(r):
        return bool(r.get("null")) and r.get("freed", False), (
            "returned NULL" if r.get("null") else "no return")
    return code, judge
