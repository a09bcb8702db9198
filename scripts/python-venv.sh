#!/usr/bin/env bash
# The Python package plate_twin (crates/twin-py) in the project's venv:
# makes <repo>/.venv (git-ignored; the benchmark peers share it) with
# maturin, numpy and pytest from PyPI, then pip-installs ./crates/twin-py.
# Idempotent and fast when done: the pip install is skipped while the
# sources of the workspace crates are unchanged since the last one (a
# stamp of their content hash in .venv). Reuses the workspace's target/.
# PLATE_TWIN_PROFILE=dev (what scripts/test.sh sets) builds the wheel in
# cargo's dev profile, into target/debug beside the test build, whose
# dependencies it mostly reuses (opt-level 3 for dependencies, 1 for the
# workspace's crates); the default is maturin's release build, as a plain
# `pip install ./crates/twin-py` makes (what the speed figures use).
# Usage: bash scripts/python-venv.sh   then .venv/bin/python -c 'import plate_twin'
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
py="${PYTHON:-python3}"
stamp="$venv/plate-twin.stamp"
# numpy pinned as the peers pin it (benches/peers/requirements.txt): one venv.
tools=(maturin==1.16.0 numpy==2.4.6 pytest==9.2.0)

if [ ! -x "$venv/bin/python" ]; then
    "$py" -m venv "$venv"
fi
if ! "$venv/bin/python" - "${tools[@]}" <<'PY' 2>/dev/null; then
import sys
from importlib.metadata import version
for spec in sys.argv[1:]:
    name, want = spec.split("==")
    if version(name) != want:
        sys.exit(1)
PY
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "${tools[@]}"
fi

# What the wheel is built from: every workspace crate's sources and manifests.
profile="${PLATE_TWIN_PROFILE:-release}"
hash="$profile $(cd "$root" && find Cargo.toml Cargo.lock crates -path '*/target' -prune -o \
    -type f \( -name '*.rs' -o -name '*.toml' -o -name '*.py' -o -name '*.pyi' \) -print0 |
    sort -z | xargs -0 sha256sum | sha256sum | cut -d' ' -f1)"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$hash" ] &&
    "$venv/bin/python" -c 'import plate_twin' 2>/dev/null; then
    echo "plate_twin up to date in $venv"
    exit 0
fi
t0=$(date +%s)
# No build isolation: the venv's maturin builds it (no second download);
# its PEP 517 hook runs the `maturin` binary from PATH.
pep517_args=()
[ "$profile" = release ] || pep517_args=(MATURIN_PEP517_ARGS="--profile $profile")
env "${pep517_args[@]}" PATH="$venv/bin:$PATH" "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-build-isolation \
    --force-reinstall --no-deps "$root/crates/twin-py"
echo "$hash" > "$stamp"
echo "plate_twin installed in $venv ($profile profile, $(($(date +%s) - t0)) s)"
