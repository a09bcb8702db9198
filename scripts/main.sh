#!/usr/bin/env bash
# The main job: the PHELP paper's closed-loop experiment (30 simulated
# minutes, every camera frame synthesized), written to out/paper-step.h5
# with its figures in out/paper-step/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release -q -p twin-cli
./target/release/twin run scenarios/paper-step.toml -o out/paper-step.h5 --plot out/paper-step "$@"
./target/release/twin info out/paper-step.h5
