#!/usr/bin/env bash
# Set up isg-hil on a fresh machine: a virtual environment in .venv with the package (editable)
# with its test dependencies and the mf4 and fmu extras, all from this repository's pyproject.toml; then the
# model core compiled into numba's disk cache, so that no plant or HCU process compiles at its start
# (from cold, 25-40 s here: longer than a plant waits for its HCU's first frames).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
"$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' || { echo "setup: Python 3.11 or newer is needed" >&2; exit 1; }
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install --quiet --disable-pip-version-check --upgrade pip
# pip byte-compiles what it installs: keep it, where PYTHONDONTWRITEBYTECODE is set no process caches
# bytecode later and every one compiles its imports from source (the default test lane 2 min -> 3 min)
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e '.[test,mf4,fmu]'
# and the project's own modules, which an editable install leaves as source (for the same reason)
.venv/bin/python -m compileall -q src
.venv/bin/isg-hil compile
echo "setup: ready (.venv/bin/isg-hil)" >&2
