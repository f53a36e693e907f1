# Sourced by main.sh and test.sh: make .venv with the project and its test tools installed.
# Re-installs only when pyproject.toml or this file changed since the last install.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PYTHON="${PYTHON:-python3}"
VENV="$ROOT/.venv"
if [ ! -x "$VENV/bin/python" ]; then
    "$PYTHON" -m venv "$VENV"
fi
stamp="$VENV/.installed-$(cat "$ROOT/pyproject.toml" "${BASH_SOURCE[0]}" | sha1sum | cut -c1-12)"
if [ ! -f "$stamp" ]; then
    # compat: the checkout on sys.path through a plain .pth line. The default
    # editable finder is imported by site at every interpreter start (20 ms, pathlib
    # and re: Dask workers, the CLI, the fresh-interpreter tests) before any of our
    # code can take Ctrl-C (cosim/__main__.py). setuptools calls the mode
    # transitional: where it is gone, the default mode.
    # uv (from PyPI) resolves and installs the same pins as pip in about 6 s instead
    # of about 40 (a fresh machine's set-up, CI's and the main job's); pip where uv
    # cannot be had or fails. --compile-bytecode: the .pyc files pip writes by default
    # and uv does not; without them every interpreter (each cosim command, Dask worker
    # and fresh-interpreter test) compiles numpy, scipy, matplotlib and dask from
    # source again where PYTHONDONTWRITEBYTECODE is set (2 s more per process).
    if "$VENV/bin/python" -m pip install --quiet uv 2>/dev/null \
            && "$VENV/bin/uv" pip install --quiet --python "$VENV/bin/python" -e "$ROOT[test]" \
                --config-settings editable_mode=compat --compile-bytecode; then
        :
    else
        "$VENV/bin/python" -m pip install --quiet --upgrade pip
        "$VENV/bin/python" -m pip install --quiet -e "$ROOT[test]" \
                --config-settings editable_mode=compat 2>/dev/null \
            || "$VENV/bin/python" -m pip install --quiet -e "$ROOT[test]"
    fi
    rm -f "$VENV"/.installed-*
    touch "$stamp"
fi
# The project's own modules compiled too, at every set-up (a tenth of a second when they
# are current): the checkout is on sys.path as plain sources, and where
# PYTHONDONTWRITEBYTECODE is set no import writes their .pyc files. A module that does
# not compile stops nothing here: its import says what is wrong.
"$VENV/bin/python" -m compileall -q "$ROOT"/{table_model,plant_fmu,fmu_support,fmu_build,controller_fmu,rate_transition_fmu,closed_loop_fmu,cosim} >/dev/null || true
export PATH="$VENV/bin:$PATH"
cd "$ROOT"
