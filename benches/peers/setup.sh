#!/usr/bin/env bash
# Create the Python venv for the peers and the Fourier reference at
# <repo>/.venv (gitignored) and install the pinned requirements.
# Idempotent: a venv that already satisfies requirements.txt is left alone.
# Usage: bash benches/peers/setup.sh   then use .venv/bin/python
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="$root/.venv"
req="$here/requirements.txt"
py="${PYTHON:-python3}"

if [ ! -x "$venv/bin/python" ]; then
    "$py" -m venv "$venv"
fi
# Fast path: every pinned requirement already present at its version.
if "$venv/bin/python" - "$req" <<'PY' 2>/dev/null; then
import sys
from importlib.metadata import version
for line in open(sys.argv[1]):
    line = line.split("#")[0].strip()
    if not line:
        continue
    name, want = line.split("==")
    if version(name) != want:
        sys.exit(1)
PY
    echo "peers venv up to date: $venv"
    exit 0
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req"
echo "peers venv installed: $venv"
