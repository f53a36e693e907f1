"""The min and max each FMU declares are what it accepts, in both builds.

For every parameter and input with a declared ``min`` or ``max`` in the
modelDescription.xml of every FMU of the catalogue, the real FMU (pythonfmu and
native, loaded by fmpy, raw FMI calls in a process of its own) is given:

- a value just inside each declared bound (the bound itself where the variable's
  check includes it, else the next float inward, ``numpy.nextafter``): accepted at
  fmi2SetReal/fmi2SetInteger, and at fmi2ExitInitializationMode, unless a rule
  relating several values refuses it there and names the variable in its message;
- a value just outside (the next float outward; the bound itself where the check
  excludes it): refused at the set, the instance unchanged.

Which bound a check excludes comes from the variable's Check in the Python
table (the one definition of both builds' checks); what is declared and what is
accepted come from the built FMUs.
"""

import importlib
import math
import re

import numpy as np
import pytest
from fmpy import read_model_description

from fmu_build.catalogue import CATALOGUE
from test_fmi_conformance import drive

#: An FMU driven in a process of its own per build: the full tier (the marker's rule).
pytestmark = pytest.mark.slow
#: (build, model) of every FMU; the native ones marked (the fixture is asked for by name).
CASES = [pytest.param(build, model, id=f"{build}-{model}",
                      marks=[pytest.mark.native] if build == "native" else [])
         for model, spec in CATALOGUE.items() for build in spec.builds]
INT_MAX, INT_MIN = 2 ** 31 - 1, -2 ** 31


def _table(model):
    spec = CATALOGUE[model]
    return {v.name: v for v in getattr(importlib.import_module(spec.module), model).VARIABLES}


def _excluded(var, side, bound):
    """Whether the variable's check excludes the declared bound ``bound`` on ``side``."""
    c = var.check
    if c is None or c.kind != "range":
        return False
    return (c.lo_open and c.lo == bound) if side == "min" else (c.hi_open and c.hi == bound)


def probes(path, model):
    """``[(name, type, side, value, inside)]`` of every declared bound of the FMU."""
    table = _table(model)
    out = []
    for sv in read_model_description(str(path)).modelVariables:
        if sv.causality not in ("parameter", "input"):
            continue
        for side, text, outward in (("min", sv.min, -math.inf), ("max", sv.max, math.inf)):
            if text is None:
                continue
            inward = -outward
            if sv.type == "Integer":
                bound = int(text)
                inside = bound + (1 if side == "min" else -1) if _excluded(
                    table[sv.name], side, bound) else bound
                outside = bound + (-1 if side == "min" else 1)
                out.append((sv.name, "Integer", side, inside, True))
                if INT_MIN <= outside <= INT_MAX:             # one fmi2SetInteger can carry
                    out.append((sv.name, "Integer", side, outside, False))
                continue
            bound = float(text)
            if _excluded(table[sv.name], side, bound):
                out.append((sv.name, "Real", side, float(np.nextafter(bound, inward)), True))
                out.append((sv.name, "Real", side, bound, False))
            else:
                out.append((sv.name, "Real", side, bound, True))
            out.append((sv.name, "Real", side, float(np.nextafter(bound, outward)), False))
    return out


#: Bounds refused at fmi2ExitInitializationMode without naming the variable, tolerated
#: (not required to fail): ``(build, model, variable, side): why``. None now: every other
#: declared bound must pass.
KNOWN = {}

RUN = """
results = []
unzipped = extract(PATH)                 # once: each probe is a new instance of the same files
for name, type_name, side, value, inside in PROBES:
    d = Dut(PATH, unzipdir=unzipped)
    assert d.setup() == 0 and d.call("fmi2EnterInitializationMode") == 0, LOG[-3:]
    k = len(LOG)
    set_status = d.set(name, value)
    set_log = [m[2] for m in since(k)]
    exit_status, exit_log = None, []
    if inside and set_status == 0:
        k = len(LOG)
        exit_status = d.call("fmi2ExitInitializationMode")
        exit_log = [m[2] for m in since(k)]
    else:
        # refused: nothing was taken, the start value stays and initializes
        exit_status = d.call("fmi2ExitInitializationMode")
        exit_log = [m[2] for m in LOG[-3:]] if exit_status != 0 else []
    d.free()
    results.append([name, side, value, inside, set_status, set_log, exit_status, exit_log])
report(results=results)
"""


def _names(message, name):
    """Whether ``message`` names the variable ``name`` as a word.

    A part's variable of the closed loop (``controller.L``) is named by the part's own
    name for it (``controller: ... L + extra_delay ...``) too.
    """
    short = name.rsplit(".", 1)[-1]
    return any(re.search(rf"(?<![\w.\[]){re.escape(n)}(?![\w\[])", message) is not None
               for n in {name, short})


@pytest.mark.parametrize("build, model", CASES)
def test_declared_ranges_are_what_the_fmu_accepts(build_fmus, build, model):
    path = build_fmus(build)[model]
    cases = probes(path, model)
    assert len(cases) >= 8, cases
    r = drive(f"PATH = {str(path)!r}\nPROBES = {cases!r}\n" + RUN, timeout=600)
    joint, wrong = [], []
    for name, side, value, inside, set_status, set_log, exit_status, exit_log in r["results"]:
        where = (name, side, value)
        if not inside:
            if set_status == 0 or not any(_names(m, name) for m in set_log):
                wrong.append(("outside, not refused by name at the set", where, set_log))
            elif exit_status != 0:       # the refused value was not taken
                wrong.append(("outside: the start values no longer initialize", where, exit_log))
        elif set_status != 0:
            wrong.append(("inside, refused at the set", where, set_log))
        elif exit_status != 0:
            # Only a rule relating several values may refuse it, and it names the variable.
            if any(_names(m, name) for m in exit_log):
                joint.append(where)
            elif (build, model, name, side) not in KNOWN:
                wrong.append(("inside, refused at exit without naming it", where, exit_log))
    assert wrong == [], "\n".join(map(repr, wrong))
    inside = [c for c in cases if c[4]]
    # The joint refusals are the exception: most bounds initialize as they are.
    assert len(joint) <= len(inside) // 4, joint
