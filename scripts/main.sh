#!/usr/bin/env bash
# The main job: set up .venv, build the FMUs (pythonfmu into build/fmus/, native C into
# build/fmus/native/), check that both builds give the same results in every scenario, run
# every scenario of the paper through them (CSV, figures, the report), and refresh the
# README's copy of the report table and its Fig. 13 (docs/figures/fig13_impulse.png); run
# the reduced robustness study, Tab. 1, 2 over the disturbance and the lottery; the same
# scenarios on the nonlinear (physical) plant, its large-signal departure from the linear
# plant and the nonlinear study; the settling mode (beyond the paper) against each law
# without it: its studies and the scenarios with it; also write the closed loop as SSP and
# OSP system files (build/system/, build/system/native/ with the native FMUs,
# build/system/nonlinear/ with the nonlinear plant).
# Every result goes where the commands put it by default: the output folder out/, whose
# folders and files cosim/layout.py names (the studies, the lottery, the nonlinear plant,
# the settling mode, the report); this script names none of them.
# Each step's wall time is printed as it ends and once more, all together, at the end
# (main: where the time went); the set-up's line is the virtualenv's (made by uv on a fresh clone).
now() { echo "${EPOCHREALTIME/./}"; }     # microseconds (bash >= 5)
seconds() { printf '%d.%d' $(( $1 / 1000000 )) $(( $1 % 1000000 / 100000 )); }
start=$(now)
source "$(dirname "$0")/_env.sh"
times="$(mktemp)"
trap 'rm -f "$times"' EXIT
step() {                    # step CMD...: run it, note its wall time
    local t0 what="$*"
    t0=$(now)
    "$@"
    printf '%8s s  %s\n' "$(seconds $(( $(now) - t0 )))" "${what#python }" | tee -a "$times"
}
printf '%8s s  %s\n' "$(seconds $(( $(now) - start )))" "set-up (scripts/_env.sh)" \
    | tee -a "$times"
step python scripts/build_fmus.py
step python scripts/compare_builds.py
step python -m cosim export --out build/system
step python -m cosim export --fmus native
step python -m cosim export --plant nonlinear
# The robustness study, reduced (1920 runs on a local Dask cluster, native FMUs: the fastest;
# byte-reproducible, so a rerun computes only what the store lacks).
step python -m cosim sweep studies/robustness_reduced.toml --fmus native
# Tab. 1, 2 over the disturbance: the experiment with the fixed and with the drawn impulse,
# 100 seeds each (400 runs, native FMUs).
step python -m cosim sweep studies/disturbance.toml --fmus native
# The lottery: both laws against the impulse's size, noise-free (131 impulses x 4 delays x 2
# laws per scenario: the experiment's settings and Fig. 13's).
step python -m cosim lottery --fmus native --scenario experiment
step python -m cosim lottery --fmus native --scenario impulse
# The nonlinear plant: the scenarios (pythonfmu FMUs, the reference build), the large signals,
# the study (420 runs, native FMUs: studies/nonlinear.toml).
step python -m cosim run all --plant nonlinear
step python scripts/compare_plants.py
step python -m cosim sweep studies/nonlinear.toml
# The settling mode (controller.settle = true): the twins of the reduced robustness study and
# of the disturbance study (every run paired with the run without the mode: same seed, noise
# and impulse; 1920 + 400 runs, native FMUs), and every scenario with the mode (the cases with
# a continuous actuator, where it has no meaning, run without it).
step python -m cosim sweep studies/settling_reduced.toml --fmus native
step python -m cosim sweep studies/disturbance_settling.toml --fmus native
# (The settling mode alone: its own folder, the one the report's settling section reads.)
step python -m cosim run all --set settle=true
# Last: the report gets its Robustness section from the studies' summaries, its Nonlinear
# plant section from the nonlinear plant's folder and its settling-mode section from the
# settling mode's folder and the studies' runs; --readme copies its claims table into the
# README and draws Fig. 13 into docs/figures/.
step python -m cosim run all --readme README.md
echo "main: where the time went"
cat "$times"
printf '%8s s  %s\n' "$(seconds $(( $(now) - start )))" "in all"
