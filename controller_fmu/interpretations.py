"""The points the paper leaves open, each a controller parameter with two readings.

:data:`INTERPRETATIONS` maps a parameter name to ``(question, {value: meaning})``;
value 1 is the project's reading and the default, value 2 the alternative.
The FMU's variable of each (:mod:`controller_fmu.variables`) refuses any
other value with a text naming both readings, in both builds.
``docs/interpretations.md`` gives the paper's text and the measured effect of
each choice. The report renders this table with the values a run used.
"""

from __future__ import annotations

__all__ = ["INTERPRETATIONS", "STEP4_ALL", "STEP4_PAPER", "GAIN_LIFTED", "GAIN_EQ24",
           "INIT_ZERO", "INIT_MEASUREMENT", "DEFAULT_INTERPRETATIONS"]

#: step4_range: every element of U may shift in Step 4 / only u[k'+1] .. u[k'+n-1].
STEP4_ALL, STEP4_PAPER = 1, 2
#: kalman_gain: Riccati equation of the T_y-periodic (lifted) filter / Eq. 24 with A_2.
GAIN_LIFTED, GAIN_EQ24 = 1, 2
#: kalman_init: the filter's prior is the equilibrium x = 0 / the first measurement.
INIT_ZERO, INIT_MEASUREMENT = 1, 2

INTERPRETATIONS = {
    "step4_range": (
        "Step 4: which elements of U may shift",
        {STEP4_ALL: "every element u[k'] .. u[k'+n-1] of U (the paper's j = 1..n-1 read as "
                    "a typo)",
         STEP4_PAPER: "only u[k'+1] .. u[k'+n-1], the paper's j = 1..n-1 literally: the "
                      "first command u[k'] keeps the value Steps 2-3 gave it"}),
    "kalman_gain": (
        "Kalman filter: which Riccati equation gives the gain used at each T_y correction",
        {GAIN_LIFTED: "the measurement-period (T_y-periodic, lifted) equation: A_2^n and the "
                      "process noise summed over the n input periods between corrections",
         GAIN_EQ24: "Eq. 24 as written, with A = A_2 (the T_u model) and R_v once, although "
                    "the filter corrects only every n = T_y / T_u model steps"}),
    "kalman_init": (
        "Kalman filter: what the estimate starts from",
        {INIT_ZERO: "the equilibrium x = 0 as prior before the first measurement (the "
                    "table is assumed at rest)",
         INIT_MEASUREMENT: "no prior: the first finite measurement is taken as the estimate; "
                           "the filter runs from there"}),
}

#: The default (value 1) of every interpretation parameter.
DEFAULT_INTERPRETATIONS = {name: 1 for name in INTERPRETATIONS}
