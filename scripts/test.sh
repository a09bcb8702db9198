#!/usr/bin/env bash
# The whole test suite (unit, integration, every shipped scenario, the CLI),
# then the rig-side reference code's host tests (the Lepton forwarder's
# self-test, the Arduino sketch compiled with g++ against mocks).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo test --workspace --no-fail-fast "$@"
python3 rig/camera-forwarder/lepton_forwarder.py --self-test
make -s -C rig/arduino/host-test
