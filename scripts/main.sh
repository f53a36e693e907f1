#!/usr/bin/env bash
# The main job: set up .venv, build the FMUs (pythonfmu into build/fmus/, native C into
# build/fmus/native/), check that both builds give the same results in every scenario, run
# every scenario of the paper through them into out/ (CSV, figures, out/report.md), and
# refresh the README's copy of the report table; run the reduced robustness study into
# out/studies/robustness_reduced/; also write the closed loop as SSP and OSP
# system files (build/system/, and build/system/native/ with the native FMUs).
source "$(dirname "$0")/_env.sh"
python scripts/build_fmus.py
python scripts/compare_builds.py
python -m cosim export --out build/system
python -m cosim export --fmus native
# The robustness study, reduced (1720 runs on a local Dask cluster, native FMUs: the fastest);
# before the report, which gets its Robustness section from out/studies/*/summary.json.
python -m cosim sweep studies/robustness_reduced.toml --fmus native
python -m cosim run all --out out --readme README.md
