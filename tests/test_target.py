"""The controller as a library, on the host and on an emulated Cortex-M7 (processor in the loop).

The library (controller_fmu/native/mpc_embedded.h over the controller FMU's model.c
and the FMI-free layer fmu_support/native/fmu_embedded.c) and the harness programs
of target/harness/ are built by :mod:`cosim.export.target` from the host's native FMUs'
runs (the paper's scenarios, a random sweep of measurements):

- on the host (``native``: a C compiler): under AddressSanitizer and UBSan, every
  decision equals the controller FMU's bit for bit; with counting replacements of
  malloc/calloc/realloc, no allocation by anyone (the library, libc, libm) inside a
  decision; every refusal and warning in the controller FMU's words, the state as
  it was;
- on the target (``target``: arm-none-eabi-gcc and qemu-system-arm, Cortex-M7 of
  mps2-an500): the same programs, -Wall -Wextra -Werror, every decision and every
  5 ms sample of the closed loop equal to the host's bit for bit, no allocation in
  a decision, the refusals' lines equal to the host's, the fault handlers proven to
  report and fail (and never run elsewhere: a fault exits 3).
No timed assertion: the instruction counts are printed by scripts/bench_target.py.
"""

import re
import subprocess

import pytest

from cosim.host.fmi import ExtractedFmu, FmuInstance
from cosim.export import target
from helpers import CONTROLLER, SANITIZE, refusal_at_instantiation

# One worker runs the module: its fixtures (the host runs as C data, the harness built twice
# for the host and once for the target) are the module's cost, made once.
pytestmark = [pytest.mark.native, pytest.mark.xdist_group("target")]

COUNT = ("-DPLAT_COUNT_ALLOCATIONS",)
#: The closed-loop cases on the target (every one: a few seconds each under QEMU).
LOOP_CASES = sorted(target.LOOP_CASES)
CONTROLLER_CASES = sorted(target.CONTROLLER_CASES)


def segments(stdout):
    """``{segment: {field: value}}`` of run_controller's "segment ..." lines."""
    out = {}
    for line in stdout.splitlines():
        if line.startswith("segment "):
            words = line.split()
            out[words[1]] = {k: float(v) for k, v in zip(words[2::2], words[3::2])}
    return out


def fields(stdout, prefix):
    line = next(x for x in stdout.splitlines() if x.startswith(prefix))
    words = line.split()
    return {k: float(v) for k, v in zip(words[::2], words[1::2])}


@pytest.fixture(scope="module")
def data(native_fmus, tmp_path_factory):
    """The host FMUs' runs of every case as C data (cosim.export.target.write_data)."""
    folder = tmp_path_factory.mktemp("data")
    target.write_data(folder, native_fmus, CONTROLLER_CASES, LOOP_CASES, log=lambda *_: None)
    return folder


@pytest.fixture(scope="module")
def host_programs(native_fmus, data, tmp_path_factory):
    """The harness built for the host twice: under the sanitizers, and counting allocations."""
    out = {}
    for key, flags in (("sanitized", SANITIZE), ("counting", COUNT)):
        built = target.build(tmp_path_factory.mktemp(key), native_fmus, cpus=(),
                             host_flags=flags, data=data, log=lambda *_: None)
        out[key] = {program: path for (_, program), path in built.items()}
    return out


def run(path):
    return subprocess.run([str(path)], capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("case", CONTROLLER_CASES)
def test_the_library_decides_as_the_controller_fmu_bit_for_bit(host_programs, case):
    proc = run(host_programs["sanitized"][f"controller_{case}"])
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    seg = segments(proc.stdout)
    assert set(seg) == {"impulse", "experiment", "sweep"}
    assert seg["sweep"]["decisions"] == target.SWEEP_DECISIONS
    assert all(s["mismatches"] == 0 for s in seg.values())
    assert proc.stdout.rstrip().endswith("RESULT PASS")


@pytest.mark.parametrize("case", ["gradient_kalman", "exact_kalman", "gradient_kalman_settling"])
def test_a_decision_allocates_nothing(host_programs, case):
    proc = run(host_programs["counting"][f"controller_{case}"])
    assert proc.returncode == 0, proc.stdout[-3000:]
    totals = fields(proc.stdout, "instructions_per_tick")
    # the counter counts: the block and the design's workspace (given back at the end of
    # mpc_initialize) of each of the three controllers
    assert totals["allocator_calls"] == 6 and totals["allocations_total"] >= 6
    assert all(s["allocations_in_decisions"] == 0 for s in segments(proc.stdout).values())


def test_the_closed_loop_without_fmi_is_the_closed_loop_fmu(host_programs):
    # the host's side of the target's comparison: the FMI-free layer changes nothing
    for case in LOOP_CASES:
        proc = run(host_programs["sanitized"][f"loop_{case}"])
        assert proc.returncode == 0 and "mismatches 0" in proc.stdout, proc.stdout[-3000:]


def library_messages(stdout):
    """``{label: (status, message, unchanged)}`` of bad_input's lines."""
    out = {}
    for line in stdout.splitlines():
        m = re.match(r'(.+): status (\d) message "(.*)"( unchanged| CHANGED)?$', line)
        if m:
            out[m[1]] = (int(m[2]), m[3], m[4])
    return out


def test_bad_input_is_refused_in_the_fmus_words(host_programs, native_fmus):
    proc = run(host_programs["sanitized"]["bad_input"])
    assert proc.returncode == 0 and proc.stdout.rstrip().endswith("RESULT PASS"), proc.stdout
    lib = library_messages(proc.stdout)
    # every refusal left the state as it was (bad_input compares the bytes)
    assert all(m[2] == " unchanged" for m in lib.values() if m[0] == 2)
    fmu = ExtractedFmu(native_fmus[CONTROLLER])
    try:
        for label, parameters in {
                "method = 7": {"method": 7}, "q[1] = nan": {"q[1]": float("nan")},
                "T_u = -1": {"T_u": -1.0}, "G_minus = 1": {"G_minus": 1.0},
                "R = inf": {"R": float("inf")},
                "initialize with T_y / T_u not whole": {"T_u": 0.003}}.items():
            status, text, _ = lib[label]
            assert status == 2 and text
            assert text in refusal_at_instantiation(fmu, parameters).message, label
        # a block one double short of mpc_size() + mpc_workspace_size(): refused, saying
        # what the design needs (8 states, 15 x 8 x 8 doubles: ctl_design_work)
        status, text, _ = lib["initialize in a block short of its workspace"]
        assert status == 2 and "design of 8 states needs 7680 bytes of workspace" in text
        assert lib["initialize in mpc_size() + mpc_workspace_size() bytes"][0] == 0
        # the measurements: the FMU's warnings at the same instants
        inst = FmuInstance(fmu, "warnings")
        try:
            inst.instantiate(parameters={"kalman": True})
            y = {"z_meas": 1e-4, "dz_meas": 0.0, "p_a_meas": 0.0, "p_b_meas": 0.0}
            for k, change in enumerate([{}, {"z_meas": float("nan")},
                                        {"p_a_meas": float("inf")}, {"dz_meas": -1e6}]):
                inst.set({**y, **change})
                inst.do_step(0.02 * k, 0.02)
        finally:
            inst.free()
        warnings = [line.split("] ", 1)[1] for line in inst.log if line.startswith("[Warning]")]
        assert warnings == [lib[label][1] for label in ("decide z_meas = nan",
                                                        "decide p_a_meas = inf",
                                                        "decide dz_meas = -1e6")]
    finally:
        fmu.cleanup()


# -- on the emulated Cortex-M7 -------------------------------------------------------------

needs_target = pytest.mark.target


@pytest.fixture(scope="module")
def m7(native_fmus, data, tmp_path_factory):
    gcc, qemu = target.toolchain()
    if gcc is None or qemu is None:
        pytest.fail("the target tests need gcc-arm-none-eabi, libnewlib-arm-none-eabi and "
                    "qemu-system-arm (scripts/system_packages.sh)")
    built = target.build(tmp_path_factory.mktemp("target"), native_fmus, cpus=("m7",),
                         host=False, data=data, log=lambda *_: None)
    return {(cpu, program): path for (cpu, program), path in built.items()}


@needs_target
@pytest.mark.parametrize("case", CONTROLLER_CASES)
def test_on_the_cortex_m7_the_decisions_are_the_hosts(m7, case):
    proc = target.run_qemu(m7[("m7", f"controller_{case}")])
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "FAULT" not in proc.stdout and proc.stdout.rstrip().endswith("RESULT PASS")
    seg = segments(proc.stdout)
    assert set(seg) == {"impulse", "experiment", "sweep"}
    assert all(s["mismatches"] == 0 and s["allocations_in_decisions"] == 0
               for s in seg.values())
    # the timer ran (-icount): a decision is some instructions, not none
    assert all(s["ticks_median"] > 0 for s in seg.values())


@needs_target
@pytest.mark.parametrize("case", LOOP_CASES)
def test_on_the_cortex_m7_the_closed_loop_is_the_hosts_to_the_bit(m7, case):
    proc = target.run_qemu(m7[("m7", f"loop_{case}")])
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert f"{round(target.STOP_TIME / target.LOOP_STEP) + 1} samples" in proc.stdout
    assert "mismatches 0" in proc.stdout and proc.stdout.rstrip().endswith("RESULT PASS")


@needs_target
def test_on_the_cortex_m7_bad_input_is_refused_as_on_the_host(m7, host_programs):
    on_target = target.run_qemu(m7[("m7", "bad_input")])
    on_host = run(host_programs["sanitized"]["bad_input"])
    assert on_target.returncode == 0, on_target.stdout

    def lines(stdout):      # the allocation count is the target's (the host does not count)
        return [x for x in stdout.splitlines() if not x.startswith("allocations in")]
    assert lines(on_target.stdout) == lines(on_host.stdout)
    assert len(lines(on_host.stdout)) >= 20


@needs_target
def test_the_fault_handlers_report_and_fail(m7):
    proc = target.run_qemu(m7[("m7", "fault_check")])
    assert proc.returncode == 3
    assert "FAULT: UsageFault" in proc.stdout and "RESULT" not in proc.stdout


@needs_target
def test_a_stack_overflow_faults_in_the_guard(m7):
    proc = target.run_qemu(m7[("m7", "overflow_check")])
    assert proc.returncode == 3
    assert "FAULT: MemManage" in proc.stdout and "(the stack overflowed)" in proc.stdout
    assert "RESULT" not in proc.stdout


@needs_target
def test_newlib_against_glibc_is_measured(m7, host_programs):
    on_host = run(host_programs["sanitized"]["libm_check"])
    on_target = target.run_qemu(m7[("m7", "libm_check")])
    assert on_target.returncode == 0 and on_host.returncode == 0

    def table(stdout):
        return {line.split()[1]: line for line in stdout.splitlines() if line.startswith("libm")}
    # the data are glibc's: the host agrees with every value; the target's differences
    # are at most one unit in the last place (docs/embedded.md has the counts)
    host, tgt = table(on_host.stdout), table(on_target.stdout)
    assert set(host) == set(tgt) == set(target.LIBM_FUNCTIONS)
    assert all(" differing 0 " in line for line in host.values())
    assert all(int(line.split()[-1]) <= 1 for line in tgt.values())
