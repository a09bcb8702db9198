#!/usr/bin/env bash
# The whole test suite (unit, integration, every shipped scenario, the CLI).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo test --workspace --no-fail-fast "$@"
