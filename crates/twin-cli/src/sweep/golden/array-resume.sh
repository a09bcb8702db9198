#!/bin/bash
# Sweep `sweep64` as a Slurm job array, written by `twin sweep --slurm`.
# Task i runs shard i+1 of 4; runs already complete in the output directory
# are kept (--resume), so a requeued or resubmitted task redoes only the rest.
#SBATCH --job-name=twin-sweep64
#SBATCH --array=1,4-6,9
#SBATCH --output=/out/s/slurm/task-%a.log
#SBATCH --cpus-per-task=1
set -eu
exec /opt/twin/bin/twin sweep /lab/benches/sweep64.toml --shard "$((SLURM_ARRAY_TASK_ID + 1))/4" --jobs 1 --quiet --resume /out/s
