#!/usr/bin/env bash
# The whole test suite (unit, integration, every shipped scenario, the CLI),
# then the rig-side reference code's host tests (the Lepton forwarder's
# self-test, the Arduino sketch compiled with g++ against mocks), then the
# Python package's pytest suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# The dashboard's browser test needs chromium; here it must run, not skip.
bash scripts/setup-browser.sh
export TWIN_REQUIRE_BROWSER=1
cargo test --workspace --no-fail-fast "$@"
python3 rig/camera-forwarder/lepton_forwarder.py --self-test
make -s -C rig/arduino/host-test
# The Python package (crates/twin-py) in the project's venv, then its tests;
# the `twin` binary cargo just built is the CLI they compare against.
PLATE_TWIN_PROFILE=dev bash scripts/python-venv.sh
.venv/bin/python -m pytest -q crates/twin-py/tests
