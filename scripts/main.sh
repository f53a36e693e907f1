#!/usr/bin/env bash
# The main job: set up .venv, build the FMUs (pythonfmu into build/fmus/, native C into
# build/fmus/native/), check that both builds give the same results in every scenario, run
# every scenario of the paper through them into out/ (CSV, figures, out/report.md), and
# refresh the README's copy of the report table; run the reduced robustness study into
# out/studies/robustness_reduced/, Tab. 1, 2 over the disturbance into out/studies/disturbance/
# and the lottery into out/lottery/; the same scenarios on the nonlinear (physical) plant into
# out/nonlinear/, its large-signal departure from the linear plant and the nonlinear study
# into out/studies/nonlinear/; the settling mode (beyond the paper) against each law without
# it: its studies into out/studies/settling_reduced/ and out/studies/disturbance_settling/,
# the scenarios with it into out/settling/; also write the closed loop as SSP and OSP system
# files (build/system/, build/system/native/ with the native FMUs, build/system/nonlinear/
# with the nonlinear plant).
source "$(dirname "$0")/_env.sh"
python scripts/build_fmus.py
python scripts/compare_builds.py
python -m cosim export --out build/system
python -m cosim export --fmus native
python -m cosim export --plant nonlinear
# The robustness study, reduced (1920 runs on a local Dask cluster, native FMUs: the fastest;
# byte-reproducible, so a rerun computes only what the store lacks).
python -m cosim sweep studies/robustness_reduced.toml --fmus native
# Tab. 1, 2 over the disturbance: the experiment with the fixed and with the drawn impulse,
# 100 seeds each (400 runs, native FMUs).
python -m cosim sweep studies/disturbance.toml --fmus native
# The lottery: both laws against the impulse's size, noise-free (131 impulses x 4 delays x 2
# laws per scenario: the experiment's settings and Fig. 13's).
python -m cosim lottery --fmus native --scenario experiment
python -m cosim lottery --fmus native --scenario impulse
# The nonlinear plant: the scenarios (pythonfmu FMUs, the reference build), the large signals,
# the study (420 runs, native FMUs: studies/nonlinear.toml).
python -m cosim run all --plant nonlinear
python scripts/compare_plants.py
python -m cosim sweep studies/nonlinear.toml
# The settling mode (controller.settle = true): the twins of the reduced robustness study and
# of the disturbance study (every run paired with the run without the mode: same seed, noise
# and impulse; 1920 + 400 runs, native FMUs), and every scenario with the mode (the cases with
# a continuous actuator, where it has no meaning, run without it).
python -m cosim sweep studies/settling_reduced.toml --fmus native
python -m cosim sweep studies/disturbance_settling.toml --fmus native
python -m cosim run all --set settle=true --out out/settling
# Last: the report gets its Robustness section from out/studies/*/summary.json, its
# Nonlinear plant section from out/nonlinear/ and its settling-mode section from
# out/settling/ and the studies' runs.csv.
python -m cosim run all --out out --readme README.md
