#!/usr/bin/env bash
# Sweeps on Slurm, measured (README "Sweeps on Slurm"): needs a Slurm
# (scripts/slurm-local.sh up) and target/release/twin.
#   1. benches/sweep64.toml: local --jobs 2 vs --slurm --wait --tasks 4 (wall, best of R)
#   2. throughput: --slurm --wait --tasks 4 --max-parallel 2 vs --max-parallel 1
#   3. twin sweep merge of 1,000 shard files (10,000 runs, generated from sweep64's rows)
# Usage: benches/slurm-bench.sh [REPS]   (default 3; prints a markdown table)
set -euo pipefail
cd "$(dirname "$0")/.."
REPS="${1:-3}"
TWIN="${TWIN:-$PWD/target/release/twin}"
[ -x "$TWIN" ] || { echo "build it first: cargo build --release -p twin-cli" >&2; exit 1; }
sinfo -h >/dev/null || { echo "no Slurm: scripts/slurm-local.sh up" >&2; exit 1; }
WORK=$(mktemp -d /var/tmp/twin-slurm-bench.XXXXXX)
trap 'rm -rf "$WORK"' EXIT

best() { # label command...: best wall time of REPS, s
  local best_s=""
  for _ in $(seq "$REPS"); do
    rm -rf "$WORK/out"
    local t0 t1
    t0=$(date +%s.%N)
    "$@" >/dev/null
    t1=$(date +%s.%N)
    best_s=$(python3 -c "a='$best_s'; t=$t1-$t0; print(min(float(a), t) if a else t)")
  done
  echo "$best_s"
}

echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
local_s=$(best "$TWIN" sweep benches/sweep64.toml --jobs 2 -q -o "$WORK/out")
slurm_s=$(best "$TWIN" sweep benches/sweep64.toml --slurm --wait --tasks 4 -q -o "$WORK/out")
k1_s=$(best "$TWIN" sweep benches/sweep64.toml --slurm --wait --tasks 4 --max-parallel 1 -q -o "$WORK/out")
k2_s=$(best "$TWIN" sweep benches/sweep64.toml --slurm --wait --tasks 4 --max-parallel 2 -q -o "$WORK/out")

# 1,000 shard files of a 10,000-run sweep, rows copied from sweep64's.
"$TWIN" sweep benches/sweep64.toml --jobs 2 -q -o "$WORK/rows" >/dev/null
python3 - "$WORK/rows/summary.csv" "$WORK/m" <<'PY'
import csv, os, sys
src, out = sys.argv[1], sys.argv[2]
rows = list(csv.reader(open(src)))
header, body = rows[0], rows[1:]
os.makedirs(out, exist_ok=True)
open(os.path.join(out, "sweep-manifest.toml"), "w").write('name = "big"\nruns = 10000\nsweep = "big.toml"\n')
n = 1000
files = [csv.writer(open(os.path.join(out, f"summary-shard-{k}-of-{n}.csv"), "w", newline="")) for k in range(1, n + 1)]
for w in files:
    w.writerow(header)
for i in range(10000):
    r = list(body[i % len(body)])
    r[0], r[1] = str(i), f"big-{i:04}"
    files[i % n].writerow(r)
PY
merge_s=$(best "$TWIN" sweep merge "$WORK/m")
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
python3 - "$local_s" "$slurm_s" "$k1_s" "$k2_s" "$merge_s" "$REPS" <<'PY'
import sys
l, s, k1, k2, m, reps = map(float, sys.argv[1:])
print(f"| case (best of {int(reps)}) | time | peer | ratio |")
print("| --- | --- | --- | --- |")
print(f"| sweep64 --slurm --wait --tasks 4 vs local --jobs 2 | {s:.2f} s | {l:.2f} s | {s/l:.2f}x (overhead {100*(s/l-1):+.0f} %) |")
print(f"| sweep64 --slurm, K=2 parallel tasks vs K=1 | {k2:.2f} s | {k1:.2f} s | {k1/k2:.2f}x throughput |")
print(f"| twin sweep merge, 1,000 shard files, 10,000 rows | {m:.3f} s | | |")
PY
