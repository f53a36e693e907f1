"""Drive one FMI 3.0 co-simulation FMU through a long random sequence of legal and illegal calls.

Usage: python tests/fuzz_fmi3.py FMU SEED CALLS [scheduled]

The FMI 3.0 twin of fuzz_fmi.py (its tally and its corrupted states), run as a
child process by test_robustness.py so that a crash or a hang shows up as a
failed test; prints one JSON line with what it saw. The oracle of what is
illegal is independent of the FMU's code: the FMI 3.0 co-simulation state
machine without Event Mode (``eventModeUsed = false``), value references,
types, causality, variability and array sizes from modelDescription.xml, and
non-finite values. The calls:

- fmi3Get/Set Float64, Int32, Boolean and Int64 (an Enumeration's), with one
  to three value references, a wrong nValues, NULL arrays, unknown value
  references, a function of the wrong type; in every state;
- fmi3DoStep with bad times (not the last communication point, a step size
  of zero, negative, NaN, past stopTime) and NULL output flags;
- fmi3EnterInitializationMode with a non-finite start or a stop before it,
  fmi3ExitInitializationMode, fmi3Terminate, fmi3Reset, in wrong states;
- fmi3Get/Set/Free/Serialize/DeserializeFMUState, NULL arguments, a too small
  buffer, a wrong size, corrupted serializations (fuzz_fmi.corrupted), states
  freed already, of another instance, and a pointer to no state;
- the clock and event functions (fmi3GetClock, fmi3SetClock,
  fmi3ActivateModelPartition, fmi3UpdateDiscreteStates, fmi3EnterEventMode,
  fmi3EnterStepMode, fmi3GetIntervalDecimal), which a co-simulation instance
  without Event Mode must refuse whatever the model description declares;
  fmi3GetIntervalDecimal and fmi3GetShiftDecimal of a declared clock (the
  controller's ``decide``) are legal from Initialization Mode on (its interval
  the value of the parameter it follows, ``INTERVAL_PARAMETER``; its shift 0),
  fmi3SetIntervalDecimal always refused.

With ``scheduled`` (an FMU with a ``<ScheduledExecution>`` element) both
instances are made by fmi3InstantiateScheduledExecution, and the steps are
activations: fmi3ActivateModelPartition of the clock at the next tick
(``startTime + k T``, T the interval parameter's value; legal in Clock
Activation Mode, the shared Step Mode, while the partition ends by stopTime),
and illegal ones: at other ticks (past, later, before the start), off the grid,
at NaN, +-inf and negative times, past stopTime, of an unknown reference, of a
variable and of an array element's FMI 2 value reference, before or in
initialization, after a failed partition and after fmi3Terminate
(fmu_support/native/README.md, "Scheduled Execution"). fmi3DoStep is refused
in every state; the clock and event calls, the getters and setters and the
FMU-state calls are those of co-simulation.

Every refusal must be fmi3Error or fmi3Discard (never fmi3Fatal) with a log
message naming the refused function. A twin instance of the same FMU gets
every call the first one accepted (and none it refused): after each refusal
both serialize their state and read every variable, and from time to time both
take one more step; any difference means the refused call changed the
instance. The run is deterministic for a seed (the script runs itself with
PYTHONHASHSEED=0, see the end).
"""

import ctypes
import json
import math
import os
import random
import re
import struct
import sys

from fmpy import read_model_description
from fmpy.fmi3 import fmi3FMUState

from cosim.host.fmi3 import ExtractedFmu3, Fmu3Instance
from cosim.host.scheduled import ScheduledInstance
from fuzz_fmi import FLOATS, OK, corrupted, new_tally, record

FATAL = 4
INSTANTIATED, INIT, STEP, FAILED, TERMINATED = ("instantiated", "init", "step", "step failed",
                                                "terminated")
#: The functions and C types of the variables' FMI 3 types (an Enumeration as Int64).
KINDS = {"Float64": ctypes.c_double, "Int32": ctypes.c_int32, "Int64": ctypes.c_int64,
         "Boolean": ctypes.c_bool}
KIND_OF = {"Float64": "Float64", "Int32": "Int32", "Enumeration": "Int64", "Boolean": "Boolean"}
#: The parameter each clock's fixed interval follows (fmu_support/native/README.md,
#: "Scheduled Execution": intervalVariability="fixed", the value at initialization).
INTERVAL_PARAMETER = {"decide": "T_y"}
#: fmi3IntervalQualifier: fmi3IntervalUnchanged, fmi3IntervalChanged.
UNCHANGED, CHANGED = 1, 2
#: Room in every value buffer: an FMU that reads or writes past nValues stays in it.
ROOM = 16


def byte_buffer(data):
    """An fmi3Byte array: of ``data`` (bytes) or of ``data`` zero bytes (an int)."""
    if isinstance(data, int):
        return (ctypes.c_uint8 * data)()
    return (ctypes.c_uint8 * len(data)).from_buffer_copy(data)


class Side:
    """One instance and what the fuzzer keeps of it: its raw functions, its log, its states."""

    def __init__(self, fmu, name, scheduled=False):
        self.inst = (ScheduledInstance if scheduled else Fmu3Instance)(fmu, name)
        self.inst._slave.instantiate(loggingOn=True, logMessage=self.inst._log_callback)
        self.inst._alive = True
        self.raw, self.comp, self.log = self.inst._raw, self.inst._slave.component, self.inst.log
        self.last = fmi3FMUState()      # the state the last get/deserialize gave

    def __call__(self, fn, *args):
        return self.raw[fn](self.comp, *args)

    def serialized(self, s):
        size = ctypes.c_size_t()
        if self("fmi3SerializedFMUStateSize", s, ctypes.byref(size)) != OK:
            return None
        buf = byte_buffer(size.value)
        if self("fmi3SerializeFMUState", s, buf, size) != OK:
            return None
        return bytes(buf)


def elements(var, by_vr):
    """How many values a variable has: 1 for a scalar, the product of its dimensions."""
    n = 1
    for d in getattr(var, "dimensions", None) or []:
        if d.start is not None:
            n *= int(d.start)
        else:
            n *= int(by_vr[d.valueReference].start)
    return n


def main(path, seed, calls, scheduled=False):
    rng = random.Random(seed)
    md = read_model_description(path)
    variables = [v for v in md.modelVariables if v.type in KIND_OF]
    by_vr = {v.valueReference: v for v in md.modelVariables}
    unknown = [max(by_vr) + 1, max(by_vr) + 7, 10**6, 2**32 - 1]
    # The FMI 2 value references of an array's elements after its first: no variables.
    old_elements = [v.valueReference + k for v in variables
                    for k in range(1, elements(v, by_vr))]
    clocks = [v for v in md.modelVariables if v.type == "Clock"]
    if scheduled and (md.scheduledExecution is None or len(clocks) != 1):
        raise SystemExit(f"{path}: no Scheduled Execution interface with one clock")
    clock_vr = clocks[0].valueReference if clocks else None
    interval_vr = (next(v.valueReference for v in variables
                        if v.name == INTERVAL_PARAMETER[clocks[0].name]) if clocks else None)
    fmu = ExtractedFmu3(path)
    a, b = Side(fmu, "fuzz", scheduled), Side(fmu, "fuzz-twin", scheduled)
    other = Side(fmu, "fuzz-other", scheduled)
    foreign = fmi3FMUState()
    if other("fmi3GetFMUState", ctypes.byref(foreign)) != OK:
        raise RuntimeError("the second instance gave no state")
    n_serial = ctypes.c_size_t()
    other("fmi3SerializedFMUStateSize", foreign, ctypes.byref(n_serial))
    n_serial = n_serial.value
    not_a_state = ctypes.create_string_buffer(b"\xff" * 1024)
    state, time, stop, good_h, origin = INSTANTIATED, 0.0, None, [], 0.0
    saved = []                  # (state of a, state of b, time, fmi state, stop, doubt, origin)
    freed = []                  # addresses a freed, in the order it freed them
    doubt = [False]
    seen = new_tally()
    seen.update({"unnamed_refusals": [], "twin_checks": 0, "twin_steps": 0, "twin_diverged": [],
                 "clock_calls": {}, "array_calls": 0, "in_state": {},
                 "interface": "ScheduledExecution" if scheduled else "CoSimulation",
                 "activations_ok": 0, "activations_refused_by_model": 0,
                 "activations_failed": 0, "activations_illegal": 0, "activations_legal": 0,
                 "activations_refused": {}, "clock_values_wrong": [],
                 "interval_calls_ok": 0})

    def period():
        """The clock's interval [s]: its parameter's value, read on both instances alike
        (Clock Activation Mode and after, where the value is fixed)."""
        values = []
        for side in (a, b):
            x = (ctypes.c_double * 1)()
            side("fmi3GetFloat64", (ctypes.c_uint32 * 1)(interval_vr), 1, x, 1)
            values.append(x[0])
        return values[0]

    def activate_on(side, t, vr=None):
        """fmi3ActivateModelPartition(vr or the clock, t) on side: the status and what
        happened: "ran" (fmi3OK, or fmi3Warning: the partition ran), "refused" (by the
        model: nothing changed), "failed" (a non-finite output: the error state), or
        "not activated" (refused before the partition)."""
        before = len(side.log)
        status = side("fmi3ActivateModelPartition", clock_vr if vr is None else vr, t)
        words = " ".join(side.log[before:])
        return status, ("ran" if status <= 1 else "refused" if "is refused" in words
                        else "failed" if "error state" in words else "not activated")

    def took(s):
        if s.value in freed:
            freed.remove(s.value)

    def snapshot(side):
        """What can be seen of an instance: its serialized state and every variable.

        Not the serialized state in Initialization Mode: there the model's data is a
        cache that fmi3ExitInitializationMode (or a get) rebuilds from the variables
        once one changed, and a get refused because the values give no design leaves it
        half built (and marked to be rebuilt).
        """
        s = fmi3FMUState()
        out = []
        if state != INIT and side("fmi3GetFMUState", ctypes.byref(s)) == OK:
            out.append(side.serialized(s))
            side("fmi3FreeFMUState", ctypes.byref(s))
        for kind, c_type in KINDS.items():
            of_kind = [v for v in variables if KIND_OF[v.type] == kind]
            if not of_kind:
                continue
            vrs = [v.valueReference for v in of_kind]
            n = sum(elements(v, by_vr) for v in of_kind)
            buf = (c_type * n)()
            status = side(f"fmi3Get{kind}", (ctypes.c_uint32 * len(vrs))(*vrs), len(vrs), buf,
                          n)
            out.append((kind, status, [struct.pack("d", x).hex() if kind == "Float64" else x
                                       for x in buf] if status == OK else None))
        return out

    def twin_check(name, step):
        """After a refusal by a: a and b (which never got the call) must be the same."""
        nonlocal time, state
        seen["twin_checks"] += 1
        sa, sb = snapshot(a), snapshot(b)
        if sa != sb:
            parts = [("serialized state" if i == 0 else x[0]) for i, (x, y) in
                     enumerate(zip(sa, sb)) if x != y]
            seen["twin_diverged"].append(f"after {name}: {', '.join(parts)} differ")
            return
        # A Scheduled Execution instance spends fewer calls in Clock Activation Mode (a
        # quarter of its steps are fmi3DoStep, refused): one more activation more often.
        step = step or (scheduled and rng.random() < 0.35)
        if step and scheduled and state == STEP:
            T = period()
            if stop is not None and time + T > stop:
                return
            # One more activation at the next tick: the same on both.
            seen["twin_steps"] += 1
            res = [activate_on(side, time) for side in (a, b)]
            if res[0] != res[1] or snapshot(a) != snapshot(b):
                seen["twin_diverged"].append(f"an activation after {name}: {res}")
            if res[0][1] == "ran":
                time += T
            elif res[0][1] == "failed":
                time, state = time + T, FAILED
        elif step and state == STEP and good_h and (stop is None or time + good_h[-1] <= stop):
            # One more step of a size the instance took before: the same on both.
            seen["twin_steps"] += 1
            h = good_h[-1]
            res = [step_on(side, time, h) for side in (a, b)]
            if res[0] != res[1] or snapshot(a) != snapshot(b):
                seen["twin_diverged"].append(f"a step after {name}: {res}")
            if res[0][0] <= 1:
                time += h
            elif res[0][1] == time + h:
                time, state = time + h, FAILED

    def step_on(side, t, h, flags=True):
        out = [ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()]
        refs = [ctypes.byref(x) for x in out] if flags else [None] * 4
        status = side("fmi3DoStep", t, h, True, *refs)
        return status, out[3].value

    def call(name, legal, fn, replay=True, fn_name=None):
        """``fn(side)`` on a; what a accepted on b too; each refusal checked against b."""
        if doubt[0]:
            seen["in_doubt"] += 1
            legal = None if legal is True else legal
        seen["in_state"][state] = seen["in_state"].get(state, 0) + 1
        before = len(a.log)
        status = fn(a)
        messages = a.log[before:]
        record(seen, name, legal, status, messages, FATAL)
        fn_name = fn_name or re.match(r"fmi3\w+", name).group()
        if status > 1 and not any(fn_name in m for m in messages):
            seen["unnamed_refusals"].append(f"{name}: {messages[-1:]}")
        if replay and status <= 1:
            twin = fn(b)
            if twin != status:
                seen["twin_diverged"].append(f"{name}: {status} on the instance, {twin} on the "
                                             f"twin")
        elif status > 1 and replay is not None:
            twin_check(name, rng.random() < 0.25)
        return status

    def values_for(kind, var, n):
        # Near the start value of var (if of the function's type; an array's: its first
        # value) in part, so that a model with many parameters still gets initialized.
        start = None
        if var is not None and KIND_OF[var.type] == kind and var.start is not None:
            start = str(var.start).split()[0]
        if kind == "Float64":
            if start is not None and rng.random() < 0.4:
                return [float(start) * rng.choice([1.0, 0.9, 1.1])] * n
            return [rng.choice(FLOATS) for _ in range(n)]
        if kind == "Boolean":
            return [rng.random() < 0.5 for _ in range(n)]
        if start is not None and rng.random() < 0.4:
            return [int(start)] * n
        return [rng.choice([0, 1, 2, 3, -5, 7, 2**30, 2**31, -2**40]) for _ in range(n)]

    def legal_value(kind, var, x):
        if kind == "Float64":
            return math.isfinite(x) or var.causality == "input"
        if kind in ("Int32", "Int64"):
            return -2**31 <= x < 2**31
        return True

    def settable(var):
        if var.causality in ("output", "local", "independent", "calculatedParameter"):
            return False
        if state == INSTANTIATED:
            return var.variability != "constant"
        if state == INIT:
            return var.variability != "constant"
        if state == STEP:
            return var.causality == "input" or var.variability == "tunable"
        return False

    def get_or_set(op):
        kind = rng.choice(list(KINDS))
        of_kind = [v for v in variables if KIND_OF[v.type] == kind]
        wrong = [v for v in variables if KIND_OF[v.type] != kind]
        n = rng.choice([1, 1, 1, 2, 3])
        chosen, legal = [], True
        for _ in range(n):
            r = rng.random()
            if r < 0.08:
                chosen.append((rng.choice(unknown), None))
                legal = False
            elif r < 0.18 and wrong:
                chosen.append((None, rng.choice(wrong)))
                legal = False
            elif of_kind:
                chosen.append((None, rng.choice(of_kind)))
            else:
                chosen.append((rng.choice(unknown), None))
                legal = False
        vrs = [vr if var is None else var.valueReference for vr, var in chosen]
        size = sum(1 if var is None else elements(var, by_vr) for _, var in chosen)
        seen["array_calls"] += size != len(vrs)
        n_values = size
        r = rng.random()
        if r < 0.08:
            n_values, legal = rng.choice([size + 1, max(size - 1, 0) if size > 1 else size + 2,
                                          0, 2**40]), False
        null_vr, null_values = rng.random() < 0.04, rng.random() < 0.04
        legal = legal and not null_vr and not null_values
        c_type = KINDS[kind]
        if op == "get":
            legal = False if state == INSTANTIATED else (legal and (None if state == INIT else True))
            buf = (c_type * (size + ROOM))()
            name = f"fmi3Get{kind} {vrs} nValues={n_values} in {state}"
        else:
            buf = (c_type * (size + ROOM))(*values_for(kind, chosen[0][1], size))
            xs = buf[:size]             # what the FMU gets (an Int32 wraps around)
            for (_, var), x in zip(chosen, xs):
                if var is not None and KIND_OF[var.type] == kind:
                    if not settable(var) or not legal_value(kind, var, x):
                        legal = False
                    elif legal is True:
                        legal = None      # a value beyond a bound, a design made impossible
            name = f"fmi3Set{kind} {vrs}={xs!r} nValues={n_values} in {state}"
        arr = None if null_vr else (ctypes.c_uint32 * max(len(vrs), 1))(*vrs)
        values = None if null_values else buf
        call(name, legal, lambda s: s(f"fmi3{op.capitalize()}{kind}", arr, len(vrs), values,
                                      n_values))

    # Scheduled Execution: the steps are activations (and fmi3DoStep, refused, now and then).
    advance = ["activate", "activate", "activate", "step"] if scheduled else ["step"] * 3
    for _ in range(calls):
        op = rng.choice(["set", "set", "set", "get", "get", *advance, "state",
                         "serialize", "corrupt", "free", "misuse", "clock", "lifecycle",
                         "lifecycle"])
        if op in ("set", "get"):
            get_or_set(op)
        elif op == "step":
            h = rng.choice([0.005, 0.005, 0.02, 0.02, 0.001, 0.0, -0.005, float("nan"), 30.0,
                            1e9])
            t = time if rng.random() < 0.8 else rng.choice([time + 0.5, -1.0, float("nan")])
            flags = rng.random() > 0.03
            bad = (not (h > 0 and math.isfinite(h) and t == time) or state != STEP or not flags
                   or (stop is not None and t + h > stop + 1e-9)
                   or scheduled)         # a Scheduled Execution instance takes no step
            result = []
            status = call(f"fmi3DoStep({t}, {h}) in {state}", False if bad else None,
                          lambda s: result.append(step_on(s, t, h, flags)) or result[-1][0],
                          replay=None)
            if status <= 1:
                time = t + h
                good_h.append(h)
                seen["steps_ok"] += 1
                twin = step_on(b, t, h)
                if twin != result[0]:
                    seen["twin_diverged"].append(f"doStep({t}, {h}): {result[0]} on the "
                                                 f"instance, {twin} on the twin")
            elif not bad and result[0][1] == t + h:
                # The step was taken and left a non-finite output: the error state, by the
                # same step on the twin.
                time, state = t + h, FAILED
                twin = step_on(b, t, h)
                if twin != result[0]:
                    seen["twin_diverged"].append(f"failed doStep({t}, {h}): {twin} on the twin")
            else:
                twin_check(f"fmi3DoStep({t}, {h})", rng.random() < 0.25)
        elif op == "activate":
            T = period() if state in (STEP, FAILED, TERMINATED) else 0.02
            r = rng.random()
            vr = (clock_vr if r < 0.8 else
                  rng.choice(unknown) if r < 0.87 else
                  rng.choice(old_elements or unknown) if r < 0.93 else
                  rng.choice(variables).valueReference)
            t = (time if rng.random() < 0.7 else
                 rng.choice([time + T, time + 2 * T, time - T, origin - T, time + T / 2,
                             time + 0.013, origin + 0.5 * T, float("nan"), float("inf"),
                             float("-inf"), -1.0, -T]))
            next_tick = t == time
            past_stop = stop is not None and t + T > stop + 1e-9
            bad = state != STEP or vr != clock_vr or not next_tick or past_stop
            # Legal: it runs (fmi3OK, or fmi3Warning: say a non-finite measurement), or the
            # model refuses the partition of the fuzzed values, or the partition leaves a
            # non-finite output (the error state); each counted. The oracle cannot tell a
            # partition ending within the time tolerance after stopTime.
            legal = (False if bad else
                     None if stop is not None and t + T > stop else True)
            seen["clock_calls"]["fmi3ActivateModelPartition"] = \
                seen["clock_calls"].get("fmi3ActivateModelPartition", 0) + 1
            seen["activations_illegal"] += bad
            why = ("in " + state if state != STEP else "of no clock" if vr != clock_vr else
                   "not at the next tick" if not next_tick else "past stopTime" if past_stop
                   else None)
            if why:
                seen["activations_refused"][why] = seen["activations_refused"].get(why, 0) + 1
            result = []
            name = f"fmi3ActivateModelPartition({vr}, {t}) in {state}"
            status = call(name, False if bad else None,
                          lambda s: result.append(activate_on(s, t, vr)) or result[-1][0],
                          replay=None)
            if legal and not doubt[0] and result[0][1] == "not activated":
                seen["legal_refused"].append(f"{name}: {a.log[-1] if a.log else ''}")
            if bad and status == 1:
                seen["illegal_accepted"].append(f"{name} (a warning)")
            seen["activations_legal"] += legal is True
            if status <= 1:
                time = t + T
                seen["activations_ok"] += 1
                twin = activate_on(b, t, vr)
                if twin != result[0]:
                    seen["twin_diverged"].append(f"activation at {t}: {result[0]} on the "
                                                 f"instance, {twin} on the twin")
            elif not bad and result[0][1] == "failed":
                # The partition ran and left a non-finite output: the error state, by the
                # same activation on the twin.
                time, state = t + T, FAILED
                seen["activations_failed"] += 1
                twin = activate_on(b, t, vr)
                if twin != result[0]:
                    seen["twin_diverged"].append(f"failed activation at {t}: {twin} on the "
                                                 f"twin")
            else:
                seen["activations_refused_by_model"] += result[0][1] == "refused"
                twin_check(f"fmi3ActivateModelPartition({vr}, {t})", rng.random() < 0.25)
        elif op == "state":
            if saved and rng.random() < 0.5:
                entry = rng.choice(saved)
                pa, pb, s_time, s_state, s_stop, s_doubt, s_origin = entry
                status = call("fmi3SetFMUState", None if s_doubt else True,
                              lambda s: s("fmi3SetFMUState", pa if s is a else pb))
                if status == OK:
                    time, state, stop, doubt[0] = s_time, s_state, s_stop, s_doubt
                    origin = s_origin
            elif rng.random() < 0.1:
                call("fmi3GetFMUState(NULL)", False, lambda s: s("fmi3GetFMUState", None))
            else:
                pa, pb = fmi3FMUState(), fmi3FMUState()
                if call("fmi3GetFMUState", True, lambda s: s("fmi3GetFMUState", ctypes.byref(
                        pa if s is a else pb))) == OK:
                    took(pa)
                    saved.append((pa, pb, time, state, stop, doubt[0], origin))
        elif op == "serialize":
            what = rng.choice(["garbage", "small buffer", "null size", "null buffer"])
            if what == "garbage":
                data = byte_buffer(rng.choice([b"garbage", b"{}", b"x" * 64]))
                s = fmi3FMUState()
                call("fmi3DeserializeFMUState of garbage", False, lambda side: side(
                    "fmi3DeserializeFMUState", data, len(data), ctypes.byref(s)))
            elif saved:
                pa = rng.choice(saved)[0]
                buf = byte_buffer(n_serial)
                fn = {"small buffer": lambda s: s("fmi3SerializeFMUState", pa, buf,
                                                  rng.randrange(n_serial)),
                      "null size": lambda s: s("fmi3SerializedFMUStateSize", pa, None),
                      "null buffer": lambda s: s("fmi3SerializeFMUState", pa, None, n_serial)}
                call(f"fmi3{'SerializedFMUStateSize' if what == 'null size' else 'SerializeFMUState'}"
                     f" with a {what}", False, fn[what])
        elif op == "corrupt":
            good = fmi3FMUState()
            if a("fmi3GetFMUState", ctypes.byref(good)) != OK:
                continue
            took(good)
            data = a.serialized(good)
            address = good.value
            if a("fmi3FreeFMUState", ctypes.byref(good)) == OK:
                freed.append(address)
            if data is None:
                continue
            kind, bad = corrupted(rng, data)
            buf = byte_buffer(bad)
            pa, pb = fmi3FMUState(), fmi3FMUState()
            if call("fmi3DeserializeFMUState of a corrupted state", None, lambda s: s(
                    "fmi3DeserializeFMUState", buf, len(bad),
                    ctypes.byref(pa if s is a else pb)), fn_name="fmi3DeserializeFMUState") != OK:
                seen["corrupt_refused"] += 1
            if pa:
                took(pa)
                if call(f"fmi3SetFMUState of a corrupted state: {kind}", None,
                        lambda s: s("fmi3SetFMUState", pa if s is a else pb),
                        fn_name="fmi3SetFMUState") == OK:
                    # Accepted (a flip the checksum missed): the state it restores is
                    # unknown to the oracle; the test expects none.
                    seen["corrupt_accepted"] += 1
                    doubt[0] = True
                else:
                    seen["corrupt_refused"] += 1
        elif op == "free":
            if saved:
                entry = saved.pop(rng.randrange(len(saved)))
                address = entry[0].value
                if call("fmi3FreeFMUState", True, lambda s: s("fmi3FreeFMUState", ctypes.byref(
                        entry[0] if s is a else entry[1]))) == OK:
                    seen["states_freed"] += 1
                    freed.append(address)
                    if entry[0].value is not None:
                        seen["illegal_accepted"].append("fmi3FreeFMUState left the pointer set")
        elif op == "misuse":
            kind = rng.choice(["freed", "freed", "of another instance", "no state"])
            if kind == "freed" and not freed:
                continue
            address = (rng.choice(freed) if kind == "freed" else foreign.value
                       if kind == "of another instance" else ctypes.addressof(not_a_state))
            what = rng.choice(["free", "set", "size", "serialize", "get", "deserialize"])
            given, size = fmi3FMUState(address), ctypes.c_size_t()
            buf = byte_buffer(n_serial)
            fn = {"free": lambda s: s("fmi3FreeFMUState", ctypes.byref(given)),
                  "set": lambda s: s("fmi3SetFMUState", given),
                  "size": lambda s: s("fmi3SerializedFMUStateSize", given, ctypes.byref(size)),
                  "serialize": lambda s: s("fmi3SerializeFMUState", given, buf, n_serial),
                  "get": lambda s: s("fmi3GetFMUState", ctypes.byref(given)),
                  "deserialize": lambda s: s("fmi3DeserializeFMUState", buf, n_serial,
                                             ctypes.byref(given))}[what]
            fn_name = {"free": "fmi3FreeFMUState", "set": "fmi3SetFMUState",
                       "size": "fmi3SerializedFMUStateSize", "serialize": "fmi3SerializeFMUState",
                       "get": "fmi3GetFMUState",
                       "deserialize": "fmi3DeserializeFMUState"}[what]
            key = f"{what} a state {kind}"
            seen["state_misuse"][key] = seen["state_misuse"].get(key, 0) + 1
            was, doubt[0] = doubt[0], False
            # A zeroed buffer deserialized: illegal too (no header, no checksum).
            call(f"{key} in {state}", False, fn, fn_name=fn_name)
            doubt[0] = was
            if given.value != address:
                seen["illegal_accepted"].append(f"{key}: the host's pointer was changed")
        elif op == "clock":
            # No Event Mode in either interface (eventModeUsed = false, hasEventMode =
            # false): every one is refused, on a clock or not, in every state, but the
            # interval and shift getters of a declared clock (from Initialization Mode on).
            vrs = [clock_vr if clocks and rng.random() < 0.5 else
                   rng.choice([v.valueReference for v in variables] + unknown + old_elements)
                   for _ in range(2)]
            n = rng.choice([0, 1, 2])
            arr = (ctypes.c_uint32 * 2)(*vrs)
            ticks = (ctypes.c_bool * 2)(True, True)
            flags = [ctypes.c_bool() for _ in range(5)] + [ctypes.c_double()]
            interval = (ctypes.c_double * 2)(-7.0, -7.0)
            qualifier = (ctypes.c_int * 2)()
            at = rng.choice([time, time + 0.02, time + 0.013, -1.0, float("nan")])
            # A Scheduled Execution instance's activations are the "activate" calls.
            what = rng.choice(["fmi3GetClock", "fmi3SetClock", "fmi3UpdateDiscreteStates",
                               "fmi3EnterEventMode", "fmi3EnterStepMode",
                               "fmi3GetIntervalDecimal", "fmi3GetIntervalDecimal",
                               "fmi3GetShiftDecimal", "fmi3SetIntervalDecimal"]
                              + ([] if scheduled else ["fmi3ActivateModelPartition"]))
            fn = {"fmi3GetClock": lambda s: s(what, arr, n, ticks),
                  "fmi3SetClock": lambda s: s(what, arr, n, ticks),
                  "fmi3ActivateModelPartition": lambda s: s(what, vrs[0], at),
                  "fmi3UpdateDiscreteStates": lambda s: s(what, *[ctypes.byref(f)
                                                                  for f in flags]),
                  "fmi3EnterEventMode": lambda s: s(what),
                  "fmi3EnterStepMode": lambda s: s(what),
                  "fmi3GetIntervalDecimal": lambda s: s(what, arr, n, interval, qualifier),
                  "fmi3GetShiftDecimal": lambda s: s(what, arr, n, interval),
                  "fmi3SetIntervalDecimal": lambda s: s(what, arr, n, interval)}[what]
            getter = what in ("fmi3GetIntervalDecimal", "fmi3GetShiftDecimal")
            # n = 0 value references is a call that does nothing: allowed or refused.
            legal = None if n == 0 and what in ("fmi3GetClock", "fmi3SetClock",
                                                "fmi3SetIntervalDecimal") else False
            if getter and clocks and state != INSTANTIATED:
                legal = None if n == 0 else all(vr == clock_vr for vr in vrs[:n])
            seen["clock_calls"][what] = seen["clock_calls"].get(what, 0) + 1
            if call(f"{what} {vrs[:n]} at {at} in {state}", legal, fn) == OK and getter and n:
                seen["interval_calls_ok"] += 1
                # The interval: the parameter's value (fixed: unchanged after
                # Initialization Mode); the shift: 0.
                want = ((0.0, None) if what == "fmi3GetShiftDecimal" else
                        (None, CHANGED) if state == INIT else (period(), UNCHANGED))
                for i in range(n):
                    got = (interval[i], qualifier[i] if want[1] is not None else None)
                    if got != (want[0] if want[0] is not None else interval[i], want[1]):
                        seen["clock_values_wrong"].append(f"{what} in {state}: {got}, not "
                                                          f"{want}")
        else:
            action = rng.choice(["reset", "enter", "enter", "exit", "exit", "terminate",
                                 "restart"])
            if action in ("reset", "restart"):
                if call("fmi3Reset", True, lambda s: s("fmi3Reset")) != OK:
                    continue
                state, time, stop, doubt[0], origin = INSTANTIATED, 0.0, None, False, 0.0
                if action == "reset":
                    continue
                # Now and then with a stop time three ticks of the clock (and 12 steps of
                # 5 ms) on: the steps and activations that would pass it.
                r_stop = rng.choice([None, None, 0.06])
                for name, fn in (("fmi3EnterInitializationMode", lambda s: s(
                                      "fmi3EnterInitializationMode", False, 0.0, 0.0,
                                      r_stop is not None, r_stop or 0.0)),
                                 ("fmi3ExitInitializationMode",
                                  lambda s: s("fmi3ExitInitializationMode"))):
                    if call(f"{name} after reset", True, fn) != OK:
                        break
                    state, stop = INIT, r_stop
                else:
                    state = STEP
            elif action == "enter":
                start = rng.choice([0.0, 0.0, 0.0, 1.5, 0.013, float("nan"), float("inf")])
                s_stop = rng.choice([None, None, start + 1.0, start + 0.04, start - 1.0,
                                     float("nan")])
                ok = (state == INSTANTIATED and math.isfinite(start)
                      and (s_stop is None or s_stop >= start))
                if call(f"fmi3EnterInitializationMode(start={start}, stop={s_stop}) in {state}",
                        ok, lambda s: s("fmi3EnterInitializationMode", False, 0.0, start,
                                        s_stop is not None,
                                        0.0 if s_stop is None else s_stop)) == OK:
                    state, time, stop, origin = INIT, start, s_stop, start
            elif action == "exit":
                # Legal in Initialization Mode unless a random parameter made the design
                # impossible.
                if call(f"fmi3ExitInitializationMode in {state}",
                        None if state == INIT else False,
                        lambda s: s("fmi3ExitInitializationMode")) == OK:
                    state = STEP
            else:
                if call(f"fmi3Terminate in {state}", state in (STEP, FAILED),
                        lambda s: s("fmi3Terminate")) == OK:
                    state = TERMINATED
    # Whatever happened, the instance still answers, can start again, and can be freed.
    float_vr = next(v.valueReference for v in variables if v.type == "Float64")
    final = max(a("fmi3Reset"), a("fmi3EnterInitializationMode", False, 0.0, 0.0, False, 0.0),
                a("fmi3ExitInitializationMode"),
                a("fmi3GetFloat64", (ctypes.c_uint32 * 1)(float_vr), 1, (ctypes.c_double * 1)(),
                  1))
    for side in (other, b, a):
        side.inst.free()
    fmu.cleanup()
    seen["final_get_status"] = final
    print(json.dumps(seen))


if __name__ == "__main__":
    if os.environ.get("PYTHONHASHSEED") != "0":
        # Python's hashes decide the sizes of its own allocations, and so which address
        # the FMU's next saved state gets: which freed address is live again. With a
        # fixed hash seed a seed gives the same run every time.
        os.execve(sys.executable, [sys.executable, *sys.argv],
                  {**os.environ, "PYTHONHASHSEED": "0"})
    if sys.argv[4:] not in ([], ["scheduled"]):
        raise SystemExit(f"usage: {sys.argv[0]} FMU SEED CALLS [scheduled]")
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]),
         scheduled=sys.argv[4:] == ["scheduled"])
