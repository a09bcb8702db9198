#!/bin/bash
# Merge of sweep `sweep64`'s shard summaries into summary.csv, written by
# `twin sweep --slurm`; runs once every array task has succeeded.
#SBATCH --job-name=twin-sweep64-merge
#SBATCH --output=/scratch/it's/sweep64/slurm/merge.log
#SBATCH --cpus-per-task=1
#SBATCH --kill-on-invalid-dep=yes
#SBATCH --partition=short
#SBATCH --time=30:00
#SBATCH --mem=2G
#SBATCH --account=lab
#SBATCH --qos=normal
set -eu
exec /opt/twin/bin/twin sweep merge '/scratch/it'\''s/sweep64'
