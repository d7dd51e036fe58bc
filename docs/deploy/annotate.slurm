#!/bin/bash
# Grasp annotation of a dataset as a Slurm job array: 8 tasks, each labelling every 8th object
# (`--shard auto` reads SLURM_ARRAY_TASK_ID and SLURM_ARRAY_TASK_COUNT; any array range or step
# works, the index is the task's place in the array). The dataset lives on a shared file
# system; the shards write disjoint objects' label files, so the dataset's folder is the merged
# result. Resubmitting the array resumes every unfinished object from its checkpoint.
#
# Before: `nerfgrasp dataset shoes --out "$DATA/shoes"` once, and the release `nerfgrasp` binary
# on PATH. Submit with `sbatch --export=DATA=/shared/nerfgrasp docs/deploy/annotate.slurm`.
#SBATCH --job-name=nerfgrasp-annotate
#SBATCH --array=0-7
#SBATCH --cpus-per-task=4
#SBATCH --mem=4G
#SBATCH --time=12:00:00
#SBATCH --output=nerfgrasp-annotate-%A_%a.log
set -euo pipefail
: "${DATA:?set DATA to the shared folder that holds the dataset}"
export RAYON_NUM_THREADS="${SLURM_CPUS_PER_TASK:-4}"
srun nerfgrasp grasps annotate --dataset "$DATA/shoes" --shard auto
