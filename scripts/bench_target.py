"""The controller's cost on a microcontroller, measured on an emulated Cortex-M7 (and M4F).

For each method (conventional, gradient MPC, exact MPC over 3^4 sequences; with and
without the Kalman filter; gradient MPC with the filter and the settling mode) the
controller library runs under ``qemu-system-arm -icount shift=0`` fed the host's
measurements of the impulse and the experiment scenarios and a random sweep
(cosim/export/target.py), and this script prints:

- instructions per decision, median and worst: QEMU's -icount counts one nanosecond of
  virtual time per instruction executed, the board's SysTick runs at 25 MHz of that
  time, so a SysTick tick is 40 instructions (the harness calibrates it against a loop
  of known length); DWT->CYCCNT reads 0 under QEMU 7.2 (not emulated);
- the stack of a decision and of the initialization: measured (the stack painted,
  the deepest word touched) and the worst path through the call graph of gcc's
  -fstack-usage/-fcallgraph-info (the library's functions; newlib's are not counted);
- flash and RAM of the least firmware that runs the library (target/harness/footprint.c:
  arm-none-eabi-size, the heap and the stack it was measured to use);
- the time that implies at a stated clock and IPC (default 600 MHz, 1 instruction per
  cycle: an assumption, not a measurement) against the 20 ms period;
- what -ffp-contract=fast (fused multiply-add, vfma.f64) changes against the host.

A benchmark, never a test: it prints the table (Markdown) and exits 0 if every ELF
ran and compared equal. docs/embedded.md has the figures it printed.
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

from cosim.export import target
from fmu_build.catalogue import build_folder

PAPER = "gradient_kalman"          # the paper's method: gradient MPC, Kalman filter, N = 4
TARGETS = {"instructions": 100_000, "stack": 8 * 1024, "ram": 64 * 1024, "flash": 128 * 1024}
LABELS = {
    "conventional": "conventional (Eq. 19-20)",
    "conventional_kalman": "conventional + Kalman",
    "gradient": "gradient MPC, n = 4",
    "gradient_kalman": "gradient MPC + Kalman (the paper's)",
    "exact": "exact MPC, n = 4 (81 sequences)",
    "exact_kalman": "exact MPC + Kalman",
    "gradient_kalman_settling": "gradient MPC + Kalman + settling mode",
}


def parse_controller(stdout):
    out = {"segments": {}}
    for line in stdout.splitlines():
        words = line.split()
        if line.startswith("segment "):
            out["segments"][words[1]] = {k: float(v) for k, v in zip(words[2::2], words[3::2])}
        elif line.startswith("all decisions"):
            out["all"] = {k: float(v) for k, v in zip(words[3::2], words[4::2])}
        elif line.startswith("instructions_per_tick"):
            out["totals"] = {k: float(v) for k, v in zip(words[::2], words[1::2])}
        elif line.startswith("calibration"):
            out["calibration"] = float(words[2])
    return out


# -- the call graph ------------------------------------------------------------------------

def call_graph(folder):
    """``(stack, edges)`` of the .ci files in ``folder``: bytes per function, callees."""
    stack, edges = {}, defaultdict(set)
    node = re.compile(r'node: \{ title: "([^"]+)" label: "[^"]*?(?:\\n(\d+) bytes \(([^)]*)\))?" ')
    edge = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
    for ci in Path(folder).glob("*.ci"):
        for line in ci.read_text(encoding="utf-8").splitlines():
            m = node.match(line)
            if m and m[2] is not None:
                stack[m[1]] = (int(m[2]), m[3])
            m = edge.match(line)
            if m:
                edges[m[1]].add(m[2])
    return stack, edges


def worst_path(stack, edges, root):
    """``(bytes, path, external callees, notes)``: the deepest chain of frames from root."""
    memo, externals, notes = {}, set(), set()

    def visit(fn, active):
        if fn in memo:
            return memo[fn]
        if fn == "__indirect_call":
            notes.add("an indirect call")
            return 0, []
        if fn not in stack:
            externals.add(fn)
            return 0, []
        if fn in active:
            notes.add(f"recursion through {fn}")
            return 0, []
        own, kind = stack[fn]
        if kind != "static":
            notes.add(f"{fn}: {kind}")
        best = (0, [])
        for callee in edges.get(fn, ()):
            depth, path = visit(callee, active | {fn})
            if depth > best[0]:
                best = (depth, path)
        memo[fn] = (own + best[0], [fn] + best[1])
        return memo[fn]

    depth, path = visit(root, frozenset())
    return depth, [p.rsplit(":", 1)[-1] for p in path], sorted(externals), sorted(notes)


# -- sizes ---------------------------------------------------------------------------------

def sections(elf):
    proc = subprocess.run(["arm-none-eabi-size", "-A", str(elf)], capture_output=True,
                          text=True, check=True)
    out = {}
    for line in proc.stdout.splitlines():
        words = line.split()
        if len(words) >= 3 and words[0].startswith("."):
            out[words[0]] = int(words[1])
    return out


def footprint(elf, cpu):
    sec = sections(elf)
    flash = sum(sec.get(s, 0) for s in (".text", ".ARM.exidx", ".init_array", ".data"))
    static_ram = sec.get(".data", 0) + sec.get(".bss", 0)
    proc = target.run_qemu(elf, cpu)
    line = next((x for x in proc.stdout.splitlines() if x.startswith("footprint")), None)
    if proc.returncode != 0 or line is None:
        raise RuntimeError(f"{elf}: {proc.stdout[-2000:]}")
    words = line.split()
    got = {k: int(v) for k, v in zip(words[1::2], words[2::2])}
    return {"flash": flash, "static_ram": static_ram, **got,
            "ram": static_ram + got["heap_used"] + max(got["stack_initialize"],
                                                       got["stack_decide"])}


# -- the report ----------------------------------------------------------------------------

def fmt(n):
    return f"{n:,.0f}"


def run_cpu(cpu, built, args, failures):
    per_tick = None
    rows = []
    for name in target.CONTROLLER_CASES:
        proc = target.run_qemu(built[(cpu, f"controller_{name}")], cpu)
        res = parse_controller(proc.stdout)
        ok = proc.returncode == 0 and proc.stdout.rstrip().endswith("RESULT PASS")
        if not ok:
            failures.append(f"{cpu} controller_{name}: exit {proc.returncode}")
        per_tick = res["totals"]["instructions_per_tick"]
        cal = res["calibration"] * per_tick
        if abs(cal - 200_000) > per_tick:
            failures.append(f"{cpu}: the calibration loop counted {cal:.0f} instructions, "
                            f"not 200000")
        seg = res["segments"]
        scen = [seg["impulse"], seg["experiment"]]
        rows.append({
            "name": name, "ok": ok,
            "median_scen": statistics.median([s["ticks_median"] for s in scen]) * per_tick,
            "worst_scen": max(s["ticks_worst"] for s in scen) * per_tick,
            "median_sweep": seg["sweep"]["ticks_median"] * per_tick,
            "worst_sweep": seg["sweep"]["ticks_worst"] * per_tick,
            "median_all": res["all"]["ticks_median"] * per_tick,
            "worst_all": res["all"]["ticks_worst"] * per_tick,
            "init": max(s["ticks_initialize"] for s in seg.values()) * per_tick,
            "stack_decide": res["totals"]["stack_decide"],
            "stack_init": res["totals"]["stack_initialize"],
            "mismatches": sum(s["mismatches"] for s in seg.values()),
            "allocations": sum(s["allocations_in_decisions"] for s in seg.values()),
        })
    return rows


def print_table(cpu, rows, static, foot, args):
    mhz, ipc = args.mhz[cpu], args.ipc
    print(f"\n### {target.CPUS[cpu].name} ({target.CPUS[cpu].machine}"
          f"{', -Os' if args.os else ''}; time at {mhz:g} MHz, IPC {ipc:g} assumed)\n")
    print("| method | instructions per decision: median | worst (scenarios) | worst (sweep) "
          "| time of the worst | of 20 ms | initialization | stack of a decision "
          "(measured / worst path) | equal to the host | allocations in decisions |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---|---:|")
    for r in rows:
        worst = r["worst_all"]
        t = worst / (mhz * 1e6 * ipc)
        print(f"| {LABELS[r['name']]} | {fmt(r['median_all'])} | {fmt(r['worst_scen'])} | "
              f"{fmt(r['worst_sweep'])} | {t * 1e6:.1f} us | {100 * t / 0.020:.3f} % | "
              f"{fmt(r['init'])} | {fmt(r['stack_decide'])} / {fmt(static['decide'][0])} B | "
              f"{'yes' if r['mismatches'] == 0 else 'NO: %d' % r['mismatches']} | "
              f"{r['allocations']:.0f} |")
    print(f"\nInitialization (the design): stack {fmt(max(r['stack_init'] for r in rows))} B "
          f"measured, {fmt(static['initialize'][0])} B on the worst path; "
          f"{fmt(max(r['init'] for r in rows))} instructions at most "
          f"({max(r['init'] for r in rows) / (mhz * 1e6 * ipc) * 1e3:.1f} ms).")
    for key in ("decide", "initialize"):
        depth, path, externals, notes = static[key]
        print(f"Worst path of mpc_{key} ({fmt(depth)} B): {' > '.join(path)}"
              + (f"; not counted: {', '.join(externals)}" if externals else "")
              + (f"; {'; '.join(notes)}" if notes else ""))
    print(f"\nFootprint (target/harness/footprint.c, the paper's method): flash "
          f"{fmt(foot['flash'])} B, RAM {fmt(foot['ram'])} B = static {fmt(foot['static_ram'])} "
          f"+ heap {fmt(foot['heap_used'])} (the controller's block: {fmt(foot['controller'])}) "
          f"+ stack {fmt(max(foot['stack_initialize'], foot['stack_decide']))} (the "
          f"initialization's; a decision's {fmt(foot['stack_decide'])}).")
    paper = next(r for r in rows if r["name"] == PAPER)
    checks = [("worst instructions per decision of the paper's method", paper["worst_all"],
               TARGETS["instructions"]),
              ("stack of a decision (measured)", paper["stack_decide"], TARGETS["stack"]),
              ("stack of the initialization (measured)", paper["stack_init"], TARGETS["stack"]),
              ("RAM", foot["ram"], TARGETS["ram"]),
              ("flash", foot["flash"], TARGETS["flash"])]
    print("\nAgainst the targets:")
    for what, got, limit in checks:
        print(f"- {what}: {fmt(got)} {'<=' if got <= limit else '>'} {fmt(limit)}"
              f" ({'met' if got <= limit else 'NOT met'})")


def loop_result(stdout):
    m = re.search(r"mismatches (\d+), .*ticks_worst_step (\d+)", stdout)
    rel = re.search(r"largest relative difference (\S+), in the commands (\d+)", stdout)
    first = next((x for x in stdout.splitlines() if x.startswith("MISMATCH")), "")
    return {"mismatches": int(m[1]) if m else -1, "ticks": int(m[2]) if m else 0,
            "relative": rel[1] if rel else "?", "commands": rel[2] if rel else "?",
            "first": first.split(": ")[0][len("MISMATCH "):] if first else ""}


def loops_table(cpu, built, failures):
    """The closed loop on the target against the host, and its worst 5 ms step."""
    print(f"\nThe closed loop on the {target.CPUS[cpu].name} against the host's closed-loop "
          f"FMU (1001 samples x 26 outputs each):\n")
    print("| case | differing values (in the commands) | largest relative difference "
          "| worst step (plant + controller), instructions |")
    print("|---|---:|---:|---:|")
    for (c, program), elf in sorted(built.items()):
        if not program.startswith("loop_"):
            continue
        proc = target.run_qemu(elf, c)
        r = loop_result(proc.stdout)
        # on the M7 every sample must be the host's; the M4F's newlib differs (libm_check)
        if cpu == "m7" and proc.returncode != 0:
            failures.append(f"{c} {program}: exit {proc.returncode}")
        ticks = r["ticks"] * 40
        print(f"| {program[5:]} | {r['mismatches']} ({r['commands']}) | {r['relative']}"
              + (f" (first: {r['first']})" if r["first"] else "") + f" | {fmt(ticks)} |")
    libm = target.run_qemu(built[(cpu, "libm_check")], cpu)
    print("\nnewlib's libm against glibc's (2000 inputs each):\n")
    for line in libm.stdout.splitlines():
        if line.startswith("libm "):
            w = line.split()
            print(f"- {w[1]}: {w[5]} differ, by at most {w[7]} ulp")


def contraction(out, fmus, data, args):
    """What -ffp-contract=fast changes on the Cortex-M7: decisions and loop samples."""
    built = target.build(out / "fma", fmus, cpus=("m7",), host=False, data=data,
                         target_flags=("-ffp-contract=fast",), log=lambda *_: None)
    print("\n### -ffp-contract=fast on the Cortex-M7 (fused multiply-add) against the host\n")
    print("| program | differing values | largest difference (relative to max(1, |value|)) |")
    print("|---|---:|---:|")
    for (cpu, program), elf in sorted(built.items()):
        if not (program.startswith("controller_") or program.startswith("loop_")):
            continue
        proc = target.run_qemu(elf, cpu)
        if program.startswith("controller_"):
            seg = parse_controller(proc.stdout)["segments"]
            diff = sum(s["mismatches"] for s in seg.values())
            worst = max(s["max_ulps"] for s in seg.values())
            print(f"| {program} | {diff:.0f} commands | {worst:.0f} ulps |")
        else:
            r = loop_result(proc.stdout)
            print(f"| {program} | {r['mismatches']} samples x outputs ({r['commands']} in "
                  f"the commands) | {r['relative']} relative"
                  + (f" (first: {r['first']})" if r["first"] else "") + " |")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(build_folder("python").parent / "target-bench"))
    parser.add_argument("--fmus", default=str(build_folder("native")))
    parser.add_argument("--cpu", default="m7", help="comma-separated, of m7, m4")
    parser.add_argument("--mhz-m7", type=float, default=600.0, help="the M7's clock [MHz]")
    parser.add_argument("--mhz-m4", type=float, default=168.0, help="the M4F's clock [MHz]")
    parser.add_argument("--ipc", type=float, default=1.0,
                        help="instructions per cycle assumed (default 1)")
    parser.add_argument("--no-fma", action="store_true",
                        help="skip the -ffp-contract=fast comparison")
    parser.add_argument("--os", action="store_true",
                        help="compile the target with -Os instead of -O2 (the host stays -O2)")
    args = parser.parse_args(argv)
    args.mhz = {"m7": args.mhz_m7, "m4": args.mhz_m4}
    cpus = [c for c in args.cpu.split(",") if c]
    if any(c not in target.CPUS for c in cpus):
        parser.error(f"--cpu: of {', '.join(target.CPUS)}")
    out = Path(args.out)
    fmus = target.host_fmus(args.fmus)
    data = out / "data"
    target.write_data(data, fmus, target.CONTROLLER_CASES, target.LOOP_CASES,
                      log=lambda *_: None)
    failures = []
    for cpu in cpus:
        built = target.build(out, fmus, cpus=(cpu,), host=False, data=data,
                             target_flags=("-Os",) if args.os else (), log=lambda *_: None)
        rows = run_cpu(cpu, built, args, failures)
        objs = out / cpu / "obj" / "controller"
        graph = call_graph(objs)
        static = {k: worst_path(*graph, f"mpc_{k}") for k in ("decide", "initialize")}
        foot = footprint(built[(cpu, "footprint")], cpu)
        print_table(cpu, rows, static, foot, args)
        loops_table(cpu, built, failures)
    if "m7" in cpus and not args.no_fma:
        contraction(out, fmus, data, args)
    if failures:
        print("\nFAILED: " + "; ".join(failures))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
