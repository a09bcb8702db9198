#!/bin/bash
# Sweep `sweep64` as a Slurm job array, written by `twin sweep --slurm`.
# Task i runs shard i+1 of 4; runs already complete in the output directory
# are kept (--resume), so a requeued or resubmitted task redoes only the rest.
#SBATCH --job-name=twin-sweep64
#SBATCH --array=0-3%2
#SBATCH --output=/scratch/it's/sweep64/slurm/task-%a.log
#SBATCH --cpus-per-task=2
#SBATCH --partition=short
#SBATCH --time=30:00
#SBATCH --mem=2G
#SBATCH --account=lab
#SBATCH --qos=normal
set -eu
exec /opt/twin/bin/twin sweep /lab/benches/sweep64.toml --shard "$((SLURM_ARRAY_TASK_ID + 1))/4" --jobs 2 --quiet --resume '/scratch/it'\''s/sweep64'
