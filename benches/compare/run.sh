#!/usr/bin/env bash
# Compare `modalflex modes` with scikit-fem + SciPy (see README.md in this directory).
#
#   benches/compare/run.sh [MESH] [fe_scipy.py options...]   # the comparison
#   benches/compare/run.sh --selftest                        # selftest.py, no Rust binary needed
#
# Creates benches/compare/.venv (python3 -m venv) and installs requirements.txt on first use
# (and again when requirements.txt changes); builds nothing. Arguments go to fe_scipy.py as
# they are; its defaults are the reference test case:
#   MESH = <repo>/meshes/middle-phalanx-tet10.msh
#   --youngs 1e6 --poisson 0.45 --density 1050 --fix bore --max-freq 1500
#   --modalflex <repo>/target/release/modalflex
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
VENV="$HERE/.venv"
PY="${PYTHON:-python3}"

if [ ! -x "$VENV/bin/python" ]; then
  echo "creating $VENV" >&2
  "$PY" -m venv "$VENV"
fi
STAMP="$VENV/.requirements.installed"
if [ ! -f "$STAMP" ] || ! cmp -s "$HERE/requirements.txt" "$STAMP"; then
  echo "installing $HERE/requirements.txt" >&2
  "$VENV/bin/python" -m pip install --disable-pip-version-check -q -r "$HERE/requirements.txt"
  cp "$HERE/requirements.txt" "$STAMP"
fi

if [ "${1:-}" = "--selftest" ]; then
  shift
  exec "$VENV/bin/python" "$HERE/selftest.py" "$@"
fi
exec "$VENV/bin/python" "$HERE/fe_scipy.py" "$@"
