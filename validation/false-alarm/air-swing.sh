#!/bin/bash
# Fast air swings (a 300-s sine of 1, 2 and 4 K), one hour each, on a truth
# 3x finer than the detector's model (72 x 72, BDF2 at 0.1 s; the shadow
# model is 24 x 24 reduced), FFC every 180 s, the paper's PI: each recording
# replayed with the measured air (/ambient, the default) and without it
# (--ignore-air). Every raise is a false alarm.
# Usage: bash validation/false-alarm/air-swing.sh [TWIN] [WORKDIR]
set -euo pipefail
cd "$(dirname "$0")/../.."
T=${1:-target/release/twin}
W=${2:-/tmp/air-swing}
mkdir -p "$W"
for a in 1 2 4; do
  nice "$T" run scenarios/paper-step.toml --grid 72x72 -q --seed 7$a \
    --set solver.method=\"bdf2\" --set solver.dt_s=0.1 --set run.duration_s=3600 --set run.field_interval_s=0 \
    --set camera.ffc_interval_s=180.0 --set camera.ffc_times_s=[] \
    --set ambient.sine_amplitude_k=$a --set ambient.sine_period_s=300 \
    -o "$W/swing-$a.h5" > "$W/run-$a.log" 2>&1
  for f in "" --ignore-air; do
    n=$(nice "$T" live --replay "$W/swing-$a.h5" --params validation/false-alarm/true-params.toml --grid 24x24 $f \
          2>"$W/swing-$a$f.err" | grep -c '"raise"' || true)
    echo "amplitude $a K, ${f:-measured air}: $n raises"
  done
done
