#!/usr/bin/env bash
# The tests: set up .venv, then run pytest (the tests build their own FMUs).
source "$(dirname "$0")/_env.sh"
python -m pytest "$@"
