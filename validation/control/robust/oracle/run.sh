#!/usr/bin/env bash
# One plant of make.py's OUTDIR, two designs of the banded MPC (mpc-band-early's
# options, band = the given level, K), each compared with the paper PI on the plant:
#   oracleN:  designed on the plant itself;
#   nominalN: designed on the nominal rig (scenarios/paper-step.toml), as the sweep's.
#
#   TWIN=target/release/twin bash run.sh OUTDIR RUN BAND
set -euo pipefail
out=$1; n=$2; band=$3
root=$(cd "$(dirname "$0")/../../../.." && pwd)
T=${TWIN:-$root/target/release/twin}
opts=(--kind mpc --band "$band" --band-cell-set extremes --band-until-step 6 --band-every 1 --band-penalty 1e5)
cd "$out"
$T control design "${opts[@]}" --scenario "plant$n.toml" -o "oracle$n.toml" > "design$n.log" 2>&1
$T control compare "plant$n.toml" --controllers "$root/validation/paper/paper-pi.toml,oracle$n.toml" \
    --json "oracle$n.json" -o "cmp$n" > "cmp$n.log" 2>&1
$T control design "${opts[@]}" --scenario "$root/scenarios/paper-step.toml" -o "nominal$n.toml" > "ndesign$n.log" 2>&1
$T control compare "plant$n.toml" --controllers "nominal$n.toml" --allow-other-params \
    --json "nominal$n.json" -o "ncmp$n" > "ncmp$n.log" 2>&1
