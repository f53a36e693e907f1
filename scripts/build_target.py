"""Build the processor-in-the-loop ELF files (Cortex-M7 under QEMU) into build/target/.

From the host's native FMUs (build/fmus/native/, built first if missing) it writes the
host's runs as C data (cosim/export/target.py), stages the C sources, and compiles, for
each CPU asked for (default: m7, the Cortex-M7 of mps2-an500):

    CPU/controller_METHOD.elf   the controller library fed the host's measurements
                                (impulse, experiment, random sweep), decisions compared
    CPU/loop_CASE.elf           the closed loop of the paper's scenarios, 5 ms samples compared
    CPU/bad_input.elf           refusals with the FMU's words, the controller unchanged
    CPU/libm_check.elf          newlib's exp/log/log2/pow/hypot against glibc's results
    CPU/fault_check.elf         the fault handlers' own check (must exit 3)
    CPU/overflow_check.elf      the stack guard's (a recursion past the stack: must exit 3)
    CPU/footprint.elf           the least firmware of the library (scripts/bench_target.py)
    host/...                    the same programs for the host (the host's side)

Each ELF runs with
    qemu-system-arm -M mps2-an500 -nographic -semihosting-config enable=on,target=native
                    [-icount shift=0] -kernel FILE
and exits 0 through semihosting if everything it compared was equal. --run runs them
and prints each one's last line. Needs gcc-arm-none-eabi, libnewlib-arm-none-eabi and
qemu-system-arm (scripts/system_packages.sh).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cosim.export import target
from fmu_build.catalogue import build_folder


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(target.DEFAULT_OUTPUT),
                        help="output folder (default: %(default)s)")
    parser.add_argument("--fmus", default=str(build_folder("native")),
                        help="the host's native FMUs (default: %(default)s)")
    parser.add_argument("--cpu", default="m7",
                        help="comma-separated, of " + ", ".join(target.CPUS)
                        + " (default: m7)")
    parser.add_argument("--run", action="store_true", help="run every ELF under QEMU")
    args = parser.parse_args(argv)
    cpus = [c for c in args.cpu.split(",") if c]
    unknown = [c for c in cpus if c not in target.CPUS]
    if unknown:
        parser.error(f"unknown CPU {unknown[0]!r}; known: {', '.join(target.CPUS)}")
    gcc, qemu = target.toolchain()
    if gcc is None or (args.run and qemu is None):
        print("error: needs arm-none-eabi-gcc and qemu-system-arm (apt-get install "
              "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)", file=sys.stderr)
        return 1
    built = target.build(args.out, target.host_fmus(args.fmus), cpus)
    failed = 0
    if args.run:
        for (cpu, program), elf in built.items():
            if cpu == "host":
                continue
            proc = target.run_qemu(elf, cpu)
            want = 3 if program in ("fault_check", "overflow_check") else 0
            last = (proc.stdout.strip().splitlines() or ["(no output)"])[-1]
            ok = proc.returncode == want
            failed += not ok
            print(f"{cpu} {program}: exit {proc.returncode} {'ok' if ok else 'FAILED'}: {last}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
