#!/usr/bin/env bash
# The main job: set up .venv, build the FMUs into build/fmus/.
source "$(dirname "$0")/_env.sh"
python scripts/build_fmus.py
