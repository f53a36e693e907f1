"""The reference results of the FMUs: which runs, where their files live, how a run is judged.

Each FMU of the catalogue has a reference result ``<Model>_ref.csv`` beside its
readme (the convention of the Modelica Association's Reference-FMUs): the
outputs of the paper's impulse scenario (Fig. 13, the proposed multirate MPC,
which is every FMU's default parameters) as that FMU alone sees them, and for
the plants also the open-loop pulses of Fig. 6 and 7
(``<Model>_pulse_5ms_ref.csv``, ``<Model>_pulse_20ms_ref.csv``). An FMU that
has inputs gets them from ``<Model>[_<case>]_in.csv`` beside the reference, in
fmpy's input format. ``scripts/reference_results.py`` writes the files from the
plain-Python cores, not from the FMUs; both builds ship them in their
``documentation/`` folder; ``tests/test_reference_results.py`` simulates every
build with fmpy and judges it by :func:`deviations`.

Plain data and numpy: nothing here imports the cores or fmpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .catalogue import CATALOGUE, REPO

__all__ = ["Reference", "REFERENCES", "BAND", "references_of", "reference_files",
           "deviations", "fmpy_command"]

#: Half-width of the band around a reference signal, as a fraction of the signal's range
#: (fmpy's ``validate_signal`` rule with ``dy = 1e-6`` instead of 0.1, and no widening in
#: time: both runs have the same communication points). The builds differ from the cores
#: by round-off only (the largest deviation, in the readmes: 6.8e-14 of the range); a model
#: coefficient 0.1 % off moves the outputs by 2e-4 to 1e-3 of their range (b_u, the
#: plant's test), which fmpy's default band of 10 % of the range does not see.
BAND = 1e-6


@dataclass(frozen=True)
class Reference:
    """One reference run of one FMU.

    Attributes
    ----------
    model : str
        The FMU (a model name of the catalogue).
    case : str
        ``""`` for the impulse scenario (file ``<model>_ref.csv``), else the pulse
        case's key (file ``<model>_<case>_ref.csv``).
    scenario : str
        The scenario of :data:`cosim.paper.scenarios.SCENARIOS` the run comes from.
    scenario_case : str
        Its case key there.
    stop_time : float
        Stop time of the run [s] (the start time is 0).
    output_interval : float
        Communication step of the run [s], the FMU's default experiment's step size.
    inputs : tuple of str
        The FMU's inputs, the columns of the input file after ``time``; () for none.
    start_values : tuple of (str, value)
        The parameters the run sets beside the FMU's defaults.
    """

    model: str
    case: str
    scenario: str
    scenario_case: str
    stop_time: float
    output_interval: float
    inputs: tuple = ()
    start_values: tuple = ()

    @property
    def stem(self):
        """``<model>`` or ``<model>_<case>``."""
        return f"{self.model}_{self.case}" if self.case else self.model

    @property
    def folder(self):
        """The folder of the FMU's readme (relative to the repository), which holds the files."""
        return CATALOGUE[self.model].readme.rsplit("/", 1)[0]

    @property
    def result_file(self):
        """Path of the reference result (relative to the repository)."""
        return f"{self.folder}/{self.stem}_ref.csv"

    @property
    def input_file(self):
        """Path of the input file (relative to the repository), or None without inputs."""
        return f"{self.folder}/{self.stem}_in.csv" if self.inputs else None

    @property
    def files(self):
        """The run's files (relative to the repository): the reference, then the input file."""
        return (self.result_file,) + ((self.input_file,) if self.inputs else ())


_PLANT_INPUTS = ("u", "f_d")
_MEASUREMENTS = ("z_meas", "dz_meas", "p_a_meas", "p_b_meas")
_NO_BALL = (("impulse", 0.0),)


def _plant_references(model):
    return (Reference(model, "", "impulse", "proposed", 5.0, 0.005, _PLANT_INPUTS),
            Reference(model, "pulse_5ms", "pulse", "pulse_5ms", 6.0, 0.005, _PLANT_INPUTS,
                      _NO_BALL),
            Reference(model, "pulse_20ms", "pulse", "pulse_20ms", 6.0, 0.005, _PLANT_INPUTS,
                      _NO_BALL))


#: Every reference run, in catalogue order.
REFERENCES = (
    *_plant_references("PneumaticIsolationTable"),
    *_plant_references("PneumaticIsolationTableNonlinear"),
    Reference("MultirateMPCController", "", "impulse", "proposed", 5.0, 0.02, _MEASUREMENTS),
    Reference("RateTransition", "", "impulse", "proposed", 5.0, 0.005,
              tuple(f"U[{j}]" for j in range(1, 5))),
    Reference("PneumaticIsolationTableMPC", "", "impulse", "proposed", 5.0, 0.005),
)


def references_of(model):
    """The reference runs of one FMU, the impulse scenario's first."""
    return [r for r in REFERENCES if r.model == model]


def reference_files(model):
    """``[(repository path, file name)]`` of every file of the FMU's references."""
    return [(REPO / f, f.rsplit("/", 1)[1]) for r in references_of(model) for f in r.files]


def fmpy_command(reference, fmu="{model}.fmu"):
    """The ``fmpy simulate`` command line that reproduces a reference (file names as shipped).

    Run in the folder that holds the reference's files (the FMU's ``documentation/``);
    the FMU's default experiment gives the start time, and, for the impulse runs, the
    stop time and step size; the options given are those that differ.
    """
    args = ["fmpy", "simulate", fmu.format(model=reference.model)]
    if reference.inputs:
        args += ["--input-file", reference.input_file.rsplit("/", 1)[1]]
    if reference.stop_time != 5.0:
        args += ["--stop-time", repr(reference.stop_time)]
    if reference.start_values:
        args += ["--start-values"] + [str(x) for pair in reference.start_values for x in pair]
    args += ["--output-file", f"{reference.stem}_out.csv"]
    return " ".join(args)


def _band(y_ref):
    lo, hi = float(np.min(y_ref)), float(np.max(y_ref))
    if hi > lo:
        return BAND * (hi - lo)
    return BAND * abs(lo) if lo != 0.0 else BAND


def deviations(result, reference, names=None):
    """Largest deviation of each output from its reference, in band half-widths.

    Parameters
    ----------
    result, reference : numpy structured arrays
        ``time`` first, as ``fmpy.simulate_fmu`` returns and ``fmpy.util.read_csv``
        reads; Booleans count as 0 and 1.
    names : sequence of str, optional
        The signals to compare (default: every column of ``reference`` but ``time``).

    Returns
    -------
    dict of str to float
        ``max |y - y_ref| / w`` per signal, ``w`` = :data:`BAND` times the range of
        ``y_ref`` (times ``|y_ref|`` for a constant signal, 1 for a constant 0, in the
        signal's unit). A run passes when every value is at most 1.

    Raises
    ------
    ValueError
        The two have other communication points (a run that stopped early, another
        step size), or ``result`` lacks a signal of the reference.
    """
    t, t_ref = np.asarray(result["time"], float), np.asarray(reference["time"], float)
    if t.shape != t_ref.shape or np.max(np.abs(t - t_ref)) > 1e-9 * max(1.0, abs(t_ref[-1])):
        raise ValueError(f"the run has {len(t)} communication points from {t[0]:g} to "
                         f"{t[-1]:g} s, the reference {len(t_ref)} from {t_ref[0]:g} to "
                         f"{t_ref[-1]:g} s")
    names = [n for n in reference.dtype.names if n != "time"] if names is None else names
    missing = [n for n in names if n not in result.dtype.names]
    if missing:
        raise ValueError(f"the run lacks {', '.join(missing)}")
    out = {}
    for name in names:
        y = np.asarray(result[name], float)
        y_ref = np.asarray(reference[name], float)
        out[name] = float(np.max(np.abs(y - y_ref))) / _band(y_ref)
    return out
