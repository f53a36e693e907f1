"""Drive one FMU through a long random sequence of legal and illegal FMI calls.

Usage: python tests/fuzz_fmi.py FMU SEED CALLS

Run as a child process by test_robustness.py, so that a crash or a hang shows
up as a failed test. Prints one JSON line with what it saw. The oracle of what
is illegal is independent of the FMU's code: the FMI 2.0 state machine (the
allowed-state masks of the standard), value references, types and causality
(from modelDescription.xml) and non-finite values. Besides numeric calls it
makes fmi2GetString/fmi2SetString calls (the models have no String variable)
and feeds fmi2SetFMUstate corrupted serialized states: random bytes,
truncated serializations, valid JSON whose fields have the wrong type, and
states with one number of a state vector replaced (non-finite, huge, negative:
e.g. the nonlinear plant's air mass, valve opening or integrator step).

On a native FMU (one with the C layer's sources) it also frees saved states and
then uses them again: freed a second time, set, sized, serialized, reused by
fmi2GetFMUstate and fmi2DeSerializeFMUstate; and it passes a live state of a
second instance of the FMU, and a pointer to no state, to the same calls. Each
of those is illegal (the instance did not hand out that state, or freed it) and
must be refused, with a message. (pythonfmu 0.7.0's C layer would crash on
them: a documented limit of that build, docs/importing.md.)
"""

import copy
import ctypes
import json
import math
import random
import sys
import zipfile

from fmpy import read_model_description
from fmpy.fmi2 import fmi2FMUstate, fmi2True

from cosim.host.fmi import ExtractedFmu, FmuInstance

OK = 0
INSTANTIATED, INIT, STEP, TERMINATED = "instantiated", "init", "step", "terminated"

FLOATS = [0.0, 1.0, -1.0, 1e-3, 2.7e-4, -2.57e-4, 0.02, 0.005, 1e300, -1e300, 5e-324,
          float("nan"), float("inf"), float("-inf")]
#: Replacements for one number of a saved state's vector.
ELEMENTS = [float("nan"), float("inf"), float("-inf"), 1e300, -1e300, -1.0, 0.0, 5.0, -1e-3]


def _numbers(value):
    """Whether ``value`` is a non-empty list of plain numbers (a state vector)."""
    return (isinstance(value, list) and bool(value)
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value))


#: Wrong values for the fields of a saved state (the header's and the core's).
WRONG = ["x", None, [], {}, True, -1, 1e308, float("nan"), [1, "a"], {"a": 1}, "0.1"]


def new_tally():
    """The counters a fuzzer reports (one JSON line at the end)."""
    return {"calls": 0, "illegal": 0, "refused": 0, "silent_refusals": 0,
            "illegal_accepted": [], "legal_refused": [], "corrupt_refused": 0,
            "corrupt_accepted": 0, "fatal": 0, "statuses": {}, "steps_ok": 0, "in_doubt": 0,
            "states_freed": 0, "state_misuse": {}}


def record(seen, name, legal, status, messages, fatal):
    """Count one call of ``name`` that returned ``status`` and logged ``messages``.

    ``legal`` is what the oracle says of the call: True (must succeed), False
    (must be refused) or None (cannot tell); ``fatal`` is the FMI version's
    Fatal status. A refusal without a message is counted as silent.
    """
    seen["calls"] += 1
    seen["fatal"] += status == fatal          # a native FMU never returns it
    seen["statuses"][str(status)] = seen["statuses"].get(str(status), 0) + 1
    if status != OK:
        seen["refused"] += 1
        if not messages:
            seen["silent_refusals"] += 1
    if legal is False:
        seen["illegal"] += 1
        if status == OK:
            seen["illegal_accepted"].append(name)
    elif legal is True and status != OK:
        seen["legal_refused"].append(f"{name}: {messages[-1] if messages else ''}")


def corrupted(rng, data):
    """``(kind, bytes)``: a serialized state ``data`` corrupted at random by ``rng``.

    A native FMU's binary state (header, checksum, payload) gets random bytes, a
    truncation or one flipped bit; a pythonfmu JSON state also valid JSON whose
    fields, core values or state-vector numbers have the wrong type or value.
    """
    if not data.startswith(b"{"):
        # A native FMU's binary state (header, checksum, payload): corrupt its bytes.
        kind = rng.choice(["random", "truncated", "flip"])
        if kind == "flip":
            flipped = bytearray(data)
            flipped[rng.randrange(len(flipped))] ^= 1 << rng.randrange(8)
            return kind, bytes(flipped)
        if kind == "truncated":
            return kind, data[:rng.randrange(1, len(data))]
        return kind, bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
    kind = rng.choice(["random", "truncated", "field", "core", "element", "value", "list"])
    if kind == "random":
        return kind, bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
    if kind == "truncated":
        return kind, data[:rng.randrange(1, len(data))]
    if kind == "list":
        return kind, b"[1, 2, 3]"
    bad = copy.deepcopy(json.loads(data))
    if kind == "field":
        key = rng.choice(sorted(k for k in bad if k not in ("format", "model")))
        bad[key] = rng.choice([w for w in WRONG if w != bad[key]])
    elif kind == "core" and isinstance(bad.get("core"), dict) and bad["core"]:
        key = "core." + rng.choice(sorted(bad["core"]))
        bad["core"][key[5:]] = rng.choice([w for w in WRONG if w != bad["core"][key[5:]]])
    elif kind == "element" and isinstance(bad.get("core"), dict) and any(
            _numbers(v) for v in bad["core"].values()):
        # One number of a state vector: out of its domain, non-finite, or maybe legal
        # (the nonlinear plant's air masses, valve openings, integrator step).
        name = rng.choice(sorted(k for k, v in bad["core"].items() if _numbers(v)))
        i = rng.randrange(len(bad["core"][name]))
        bad["core"][name][i] = rng.choice(ELEMENTS)
        key = f"core.{name}[{i}]"
    else:
        kind, key = "value", rng.randrange(len(bad["values"]))
        bad["values"][key] = rng.choice(["x", None, [1.0], {"v": 1}])
    return f"{kind} {key}", json.dumps(bad, allow_nan=True).encode()


def main(path, seed, calls):
    rng = random.Random(seed)
    md = read_model_description(path)
    variables = md.modelVariables
    fmu = ExtractedFmu(path)
    inst = FmuInstance(fmu, "fuzz")
    inst.instantiate(logging_on=True)          # then drive it by the raw C functions
    raw, comp = inst._slave._functions, inst._slave.component
    with zipfile.ZipFile(path) as z:
        native = "sources/cosimulation.c" in z.namelist()
    # Native only: a second instance whose live state the first must refuse, a pointer to
    # no state, and the addresses of the first's states it freed (until a new state of
    # its own takes one again: the allocator may hand an address out twice).
    other = foreign = None
    freed = set()
    not_a_state = ctypes.create_string_buffer(b"\xff" * 1024)
    if native:
        other = FmuInstance(fmu, "fuzz-other")
        other.instantiate(logging_on=True)
        foreign = fmi2FMUstate()
        if other._slave._functions["fmi2GetFMUstate"](other._slave.component,
                                                      ctypes.byref(foreign)) != OK:
            raise RuntimeError("the second instance gave no state")
        n_serial = ctypes.c_size_t()
        other._slave._functions["fmi2SerializedFMUstateSize"](other._slave.component, foreign,
                                                              ctypes.byref(n_serial))
        n_serial = n_serial.value             # the calls below get buffers of the right size
    state = STEP
    time = 0.0
    saved = []
    # After a corrupted state was accepted the instance may hold values no run could reach
    # (e.g. a command far beyond the valves' flows): the oracle then cannot call any later
    # refusal wrong, until a reset or the restore of a state saved before it.
    doubt = [False]
    seen = new_tally()

    def took(s):
        # A state pointer the instance returned is live, whatever address it has.
        freed.discard(s.value)

    def call(name, legal, fn):
        if doubt[0]:
            seen["in_doubt"] += 1
            legal = None if legal is True else legal
        before = len(inst.log)
        status = fn()
        record(seen, name, legal, status, inst.log[before:], 4)
        return status

    def set_one(var, value):
        vr = (ctypes.c_uint * 1)(var.valueReference)
        if var.type == "Real":
            buf = (ctypes.c_double * 1)(value)
        else:
            buf = (ctypes.c_int * 1)(int(value) if math.isfinite(value) else 0)
        return raw[f"fmi2Set{var.type}"](comp, vr, 1, buf)

    def get_vr(type_name, vr):
        v = (ctypes.c_uint * 1)(vr)
        buf = (ctypes.c_double * 1)() if type_name == "Real" else (ctypes.c_int * 1)()
        return raw[f"fmi2Get{type_name}"](comp, v, 1, buf)

    def serialized(s):
        size = ctypes.c_size_t()
        if raw["fmi2SerializedFMUstateSize"](comp, s, ctypes.byref(size)) != OK:
            return None
        buf = ctypes.create_string_buffer(size.value)
        if raw["fmi2SerializeFMUstate"](comp, s, buf, size) != OK:
            return None
        return buf.raw

    for _ in range(calls):
        op = rng.choice(["set", "set", "set", "get", "get", "step", "step", "step", "state",
                         "serialize", "corrupt", "string", "lifecycle"]
                        + (["free", "misuse"] if native else []))
        if op == "set":
            var = rng.choice(variables)
            value = rng.choice(FLOATS) if var.type == "Real" else rng.choice([0, 1, -5, 7, 2**30])
            if var.type == "Real" and var.start is not None and rng.random() < 0.3:
                # Near the start value: mostly legal, so that a model with many physical
                # parameters (the nonlinear plant's) still gets initialized and stepped.
                value = float(var.start) * rng.choice([1.0, 0.9, 1.1])
            elif var.type in ("Integer", "Boolean") and var.start is not None \
                    and rng.random() < 0.3:
                # The start value, for the same reason (a switch such as the controller's
                # settle turns on parameters that a random set then makes impossible).
                value = int(var.start in ("true", "1") if var.type == "Boolean" else var.start)
            settable = var.causality in ("parameter", "input")
            if state == STEP:
                settable = var.causality == "input" or var.variability == "tunable"
            if state == TERMINATED:
                settable = False
            finite_ok = isinstance(value, int) or math.isfinite(value) or var.causality == "input"
            legal = False if not settable or (var.type == "Real" and not finite_ok
                                              and "meas" not in var.name) else None
            if var.type == "Real" and rng.random() < 0.1:
                # An Integer or Boolean set on a Real is illegal in any state.
                t = rng.choice(["Integer", "Boolean"])
                vr = (ctypes.c_uint * 1)(var.valueReference)
                call(f"set{t} {var.name} in {state}", False,
                     lambda: raw[f"fmi2Set{t}"](comp, vr, 1, (ctypes.c_int * 1)(1)))
                continue
            call(f"set {var.name}={value!r} in {state}", legal, lambda: set_one(var, value))
        elif op == "get":
            if rng.random() < 0.2:
                vr = rng.choice([len(variables), 10**6])
                call(f"get vr {vr}", False, lambda: get_vr("Real", vr))
            else:
                var = rng.choice([v for v in variables if v.type in ("Real", "Integer", "Boolean")])
                # Not before initialization; in it the outputs are computed from the
                # parameters, which a random set may have made impossible.
                legal = False if state == INSTANTIATED else None if state == INIT else True
                call(f"get {var.name} in {state}", legal,
                     lambda: get_vr(var.type, var.valueReference))
        elif op == "step":
            h = rng.choice([0.005, 0.005, 0.02, 0.02, 0.001, 0.0, -0.005, float("nan"), 30.0, 1e9])
            t = time if rng.random() < 0.8 else rng.choice([time + 0.5, -1.0, float("nan")])
            bad = not (h > 0 and math.isfinite(h) and t == time) or state != STEP
            status = call(f"doStep({t}, {h}) in {state}", False if bad else None,
                          lambda: raw["fmi2DoStep"](comp, t, h, fmi2True))
            if status == OK:
                time = t + h
                seen["steps_ok"] += 1
        elif op == "state":
            if saved and rng.random() < 0.5:
                s, s_time, s_state, s_doubt = rng.choice(saved)
                # A state saved in doubt may hold values no run reaches: it may be refused.
                if call("setFMUstate", None if s_doubt else True,
                        lambda: raw["fmi2SetFMUstate"](comp, s)) == OK:
                    time, state, doubt[0] = s_time, s_state, s_doubt
            else:
                s = fmi2FMUstate()
                if call("getFMUstate", True, lambda: raw["fmi2GetFMUstate"](comp, ctypes.byref(s))) == OK:
                    took(s)
                    saved.append((s, time, state, doubt[0]))
        elif op == "serialize":
            data = ctypes.create_string_buffer(rng.choice([b"garbage", b"{}", b"[1, 2]", b""]) or b"x")
            s = fmi2FMUstate()
            call("deserialize", None, lambda: raw["fmi2DeSerializeFMUstate"](
                comp, data, len(data), ctypes.byref(s)))
            if s:
                took(s)
                call("set deserialized garbage", False, lambda: raw["fmi2SetFMUstate"](comp, s))
        elif op == "corrupt":
            good = fmi2FMUstate()
            if raw["fmi2GetFMUstate"](comp, ctypes.byref(good)) != OK:
                continue
            took(good)
            data = serialized(good)
            address = good.value
            if raw["fmi2FreeFMUstate"](comp, ctypes.byref(good)) == OK and native:
                freed.add(address)
            if data is None:
                continue
            kind, bad = corrupted(rng, data)
            buf = ctypes.create_string_buffer(bad, len(bad))
            s = fmi2FMUstate()
            if call("deserialize corrupted", None, lambda: raw["fmi2DeSerializeFMUstate"](
                    comp, buf, len(bad), ctypes.byref(s))) != OK:
                seen["corrupt_refused"] += 1      # refused already (native: size, checksum)
            if s:
                took(s)
                # A wrong value of a variable is always illegal; some replaced fields
                # can still be valid (stop_time None, core None before initialization).
                legal = None if kind.startswith(("field", "core", "element")) else False
                if call(f"set corrupted state: {kind}", legal,
                        lambda: raw["fmi2SetFMUstate"](comp, s)) == OK and legal is None:
                    seen["corrupt_accepted"] += 1
                    doubt[0] = True
                else:
                    seen["corrupt_refused"] += 1
        elif op == "free":
            # A state of the instance freed (legal); its address is then a freed one.
            if saved:
                entry = saved.pop(rng.randrange(len(saved)))
                address = entry[0].value
                if call("freeFMUstate", True,
                        lambda: raw["fmi2FreeFMUstate"](comp, ctypes.byref(entry[0]))) == OK:
                    seen["states_freed"] += 1
                    freed.add(address)
        elif op == "misuse":
            # A state the instance did not hand out or freed: every call refuses it.
            kind = rng.choice(["freed", "freed", "of another instance", "no state"])
            if kind == "freed" and not freed:
                continue
            address = (rng.choice(sorted(freed)) if kind == "freed" else foreign.value
                       if kind == "of another instance" else ctypes.addressof(not_a_state))
            what = rng.choice(["free", "set", "size", "serialize", "get", "deserialize"])
            given, size = fmi2FMUstate(address), ctypes.c_size_t()
            buf = ctypes.create_string_buffer(n_serial)
            fn = {"free": lambda: raw["fmi2FreeFMUstate"](comp, ctypes.byref(given)),
                  "set": lambda: raw["fmi2SetFMUstate"](comp, given),
                  "size": lambda: raw["fmi2SerializedFMUstateSize"](comp, given,
                                                                      ctypes.byref(size)),
                  "serialize": lambda: raw["fmi2SerializeFMUstate"](comp, given, buf, n_serial),
                  "get": lambda: raw["fmi2GetFMUstate"](comp, ctypes.byref(given)),
                  "deserialize": lambda: raw["fmi2DeSerializeFMUstate"](
                      comp, buf, n_serial, ctypes.byref(given))}[what]
            key = f"{what} a state {kind}"
            seen["state_misuse"][key] = seen["state_misuse"].get(key, 0) + 1
            # Legal or not does not depend on the instance's state or doubt: always illegal.
            was, doubt[0] = doubt[0], False
            call(f"{key} in {state}", False, fn)
            doubt[0] = was
            if given.value != address:
                seen["illegal_accepted"].append(f"{key}: the host's pointer was changed")
        elif op == "string":
            n = rng.choice([0, 1, 2])
            vr = (ctypes.c_uint * 2)(*[rng.choice([0, 1, 10**6]) for _ in range(2)])
            allowed_get = state != INSTANTIATED
            if rng.random() < 0.5:
                out = (ctypes.c_char_p * 2)()
                call(f"getString({n}) in {state}", n == 0 and allowed_get,
                     lambda: raw["fmi2GetString"](comp, vr, n, out))
            else:
                vals = (ctypes.c_char_p * 2)(b"a", b"%s%n")
                call(f"setString({n}) in {state}", n == 0 and state != TERMINATED,
                     lambda: raw["fmi2SetString"](comp, vr, n, vals))
        else:
            action = rng.choice(["reset", "setup", "enter", "exit", "terminate", "restart"])
            if action == "restart":
                # A host reusing the instance: reset, then the legal way to step mode with
                # the start values (random sets rarely leave every parameter compatible).
                if call("reset", True, lambda: raw["fmi2Reset"](comp)) == OK:
                    state, time, doubt[0] = INSTANTIATED, 0.0, False
                    for name, fn in (("setupExperiment", lambda: raw["fmi2SetupExperiment"](
                                         comp, 0, 0.0, 0.0, 0, 0.0)),
                                     ("enterInit", lambda: raw["fmi2EnterInitializationMode"](comp)),
                                     ("exitInit", lambda: raw["fmi2ExitInitializationMode"](comp))):
                        if call(f"{name} after reset", True, fn) != OK:
                            break
                    else:
                        state = STEP
            elif action == "reset":
                if call("reset", True, lambda: raw["fmi2Reset"](comp)) == OK:
                    state, time, doubt[0] = INSTANTIATED, 0.0, False
            elif action == "setup":
                status = call(f"setupExperiment in {state}", False if state != INSTANTIATED else True,
                              lambda: raw["fmi2SetupExperiment"](comp, 0, 0.0, 0.0, 0, 0.0))
                if status == OK:
                    time = 0.0
            elif action == "enter":
                if call(f"enterInit in {state}", state == INSTANTIATED or False,
                        lambda: raw["fmi2EnterInitializationMode"](comp)) == OK:
                    state = INIT
            elif action == "exit":
                # Legal in init mode unless a random parameter made the design impossible.
                if call(f"exitInit in {state}", None if state == INIT else False,
                        lambda: raw["fmi2ExitInitializationMode"](comp)) == OK:
                    state = STEP
            else:
                # FMI 2.0: fmi2Terminate only after initialization (step mode).
                if call(f"terminate in {state}", state == STEP,
                        lambda: raw["fmi2Terminate"](comp)) == OK:
                    state = TERMINATED
    # Whatever happened, the instance still answers, can start again, and can be freed.
    final = max(raw["fmi2Reset"](comp),
                raw["fmi2SetupExperiment"](comp, 0, 0.0, 0.0, 0, 0.0),
                raw["fmi2EnterInitializationMode"](comp),
                raw["fmi2ExitInitializationMode"](comp),
                get_vr("Real", next(v.valueReference for v in variables if v.type == "Real")))
    if other is not None:
        other.free()
    inst.free()
    fmu.cleanup()
    seen["final_get_status"] = final
    print(json.dumps(seen))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
