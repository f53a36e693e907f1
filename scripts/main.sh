#!/usr/bin/env bash
# The main job: set up .venv, build the FMUs into build/fmus/, run every scenario of the
# paper through them into out/ (CSV, figures, out/report.md), and refresh the README's
# copy of the report table; also write the closed loop as SSP and OSP system files.
source "$(dirname "$0")/_env.sh"
python scripts/build_fmus.py
python -m cosim export --out build/system
python -m cosim run all --out out --readme README.md
