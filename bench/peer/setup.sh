#!/usr/bin/env bash
# Create (or reuse) a Python venv holding the rotorpy peer for benchmarks.
#
#   bench/peer/setup.sh            # venv at <repo>/.venv
#   RENDEZVOUS_VENV=/tmp/v bench/peer/setup.sh
#
# Idempotent: if the venv already has rotorpy==3.0.0 importable, nothing is
# installed. Fails loudly (set -euo pipefail) on any error.
#
# OPENBLAS_CORETYPE is deliberately left untouched: if the caller set it
# (e.g. to work around a mis-detected CPU in numpy's bundled OpenBLAS) it is
# inherited by pip and by the check below; we never set or unset it.
set -euo pipefail

ROTORPY_VERSION="3.0.0"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
venv="${RENDEZVOUS_VENV:-$repo/.venv}"
py="$venv/bin/python"

log() { echo "[peer/setup] $*" >&2; }

installed() {
    [ -x "$py" ] && "$py" - "$ROTORPY_VERSION" <<'PY' >/dev/null 2>&1
import sys
from importlib.metadata import version
assert version("rotorpy") == sys.argv[1]
import rotorpy.trajectories.minsnap, rotorpy.simulate, rotorpy.environments  # noqa: F401
PY
}

if installed; then
    log "rotorpy==$ROTORPY_VERSION already installed in $venv; nothing to do"
    exit 0
fi

if [ ! -x "$py" ]; then
    log "creating venv at $venv"
    python3 -m venv "$venv"
fi

log "installing rotorpy==$ROTORPY_VERSION into $venv"
"$py" -m pip install --disable-pip-version-check --quiet "rotorpy==$ROTORPY_VERSION"

if ! installed; then
    log "ERROR: rotorpy==$ROTORPY_VERSION not importable after install" >&2
    "$py" -c "import rotorpy.trajectories.minsnap, rotorpy.simulate, rotorpy.environments"
    exit 1
fi
log "ok: $("$py" -c 'import importlib.metadata as m; print("rotorpy", m.version("rotorpy"))')"
