"""The FMI 3.0 FMUs in the other masters installed here: what each one does with them, measured.

docs/importing.md's table "FMI 2 or FMI 3, per tool" says it; these tests keep it true.
Each master runs in a process of its own (a master that cannot load an FMU may crash).
"""

import numpy as np
import pytest

from warm_python import run_warm

pytestmark = [pytest.mark.native, pytest.mark.slow]

LOOP = "PneumaticIsolationTableMPC"
STEPS = 1000        # 5 s at 5 ms: the impulse at 1 s and the settling after it

ECOS_RUN = """
import numpy as np
from ecospy import EcosSimulation, EcosSimulationStructure
structure = EcosSimulationStructure()
structure.add_model("mpc", {fmu!r})
rows = []
with EcosSimulation(structure=structure, step_size=0.005) as sim:
    sim.init()
    for _ in range({steps}):
        sim.step()
        rows.append([sim.get_time(), sim.get_real("mpc::z"), sim.get_real("mpc::u_act")])
    sim.terminate()
np.save({out!r}, np.array(rows))
"""


def ecos(fmu, out):
    proc = run_warm(ECOS_RUN.format(fmu=str(fmu), steps=STEPS, out=str(out)), timeout=300)
    assert proc.returncode == 0, (proc.stdout[-2000:], proc.stderr[-2000:])
    return np.load(out), proc.stdout + proc.stderr


def test_ecos_runs_the_fmi3_closed_loop_as_the_fmi2_one_to_the_bit(native_fmus, fmi3_fmus,
                                                                   tmp_path):
    fmi2, _ = ecos(native_fmus[LOOP], tmp_path / "fmi2.npy")
    fmi3, log = ecos(fmi3_fmus[LOOP], tmp_path / "fmi3.npy")
    assert "Loading FMI version 3" in log
    assert fmi3.shape == (STEPS, 3)
    assert np.abs(fmi3[:, 1]).max() > 1e-3        # the impulse moved the table
    assert np.array_equal(fmi2, fmi3)


def test_libcosim_cannot_load_an_fmi3_fmu(native_fmus, fmi3_fmus):
    """libcosimpy 0.0.6 (libcosim) loads FMI 1.0 and 2.0 only: the FMI 3.0 closed loop ends
    the process in add_local_slave, while the FMI 2.0 one runs."""
    code = """
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimSlave import CosimLocalSlave
execution = CosimExecution.from_step_size(step_size=5_000_000)
execution.add_local_slave(local_slave=CosimLocalSlave(fmu_path={fmu!r}, instance_name="mpc"))
print("simulated:", execution.simulate_until(target_time=1_000_000_000))
"""
    fmi2 = run_warm(code.format(fmu=str(native_fmus[LOOP])), timeout=120)
    assert fmi2.returncode == 0 and "simulated: True" in fmi2.stdout, fmi2.stderr[-2000:]
    fmi3 = run_warm(code.format(fmu=str(fmi3_fmus[LOOP])), timeout=120)
    assert fmi3.returncode != 0 and "simulated" not in fmi3.stdout
