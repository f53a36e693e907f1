"""Run an OspSystemStructure.xml in libcosim (the Open Simulation Platform's engine).

Needs ``libcosimpy`` (on PyPI; Linux x86_64 and Windows wheels). The
execution is stepped one base step at a time and the plant's outputs are
recorded after every step, like :func:`cosim.host.fmus.run_cosim` records them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cosim.host.interface import PLANT_OUTPUTS

__all__ = ["run_libcosim"]


def _text(value):
    return value.decode() if isinstance(value, bytes) else value


def run_libcosim(config, stop_time, base_step=0.005, record=PLANT_OUTPUTS):
    """Simulate an OSP system structure in libcosim and record the plant.

    Parameters
    ----------
    config : path-like
        An ``OspSystemStructure.xml`` or the folder holding it.
    stop_time : float
        End of the run [s] (the run starts at the file's StartTime, 0 here).
    base_step : float
        The file's BaseStepSize [s].
    record : sequence of str
        Real outputs of the simulator named ``plant`` to record.

    Returns
    -------
    dict of ndarray
        ``time`` and each recorded variable, after every base step.
    """
    try:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
    except ImportError as exc:
        raise ImportError(f"running OSP files needs libcosimpy (pip install libcosimpy): {exc}") from exc
    log_output_level(CosimLogLevel.WARNING)
    config = Path(config)
    folder = config if config.is_dir() else config.parent
    execution = CosimExecution.from_osp_config_file(str(folder))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    index = {_text(s.name): s.index for s in execution.slave_infos()}
    if "plant" not in index:
        raise ValueError(f"{folder}: the system has no simulator named 'plant'")
    refs = {_text(v.name): v.reference for v in execution.slave_variables(index["plant"])}
    vrs = [refs[name] for name in record]
    steps = int(round(stop_time / base_step))
    rows = []
    for k in range(steps):
        execution.step()
        rows.append([(k + 1) * base_step] + list(observer.last_real_values(index["plant"], vrs)))
    data = np.array(rows)
    return {name: data[:, i] for i, name in enumerate(("time",) + tuple(record))}
