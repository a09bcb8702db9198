#!/usr/bin/env bash
# The whole test suite (unit, integration, every shipped scenario, the CLI),
# then the rig-side reference code's host tests (the Lepton forwarder's
# self-test, the Arduino sketch compiled with g++ against mocks).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# The dashboard's browser test needs chromium; here it must run, not skip.
bash scripts/setup-browser.sh
export TWIN_REQUIRE_BROWSER=1
cargo test --workspace --no-fail-fast "$@"
python3 rig/camera-forwarder/lepton_forwarder.py --self-test
make -s -C rig/arduino/host-test
