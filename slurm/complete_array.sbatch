#!/usr/bin/env bash
# cssc batch as a Slurm job array: one array task per shard, one GPU per task.
#
#   mkdir -p logs
#   sbatch --array=0-99 --export=ALL,MANIFEST=scans/manifest.jsonl,OUT=results,SHARDS=100 \
#          slurm/complete_array.sbatch
#
# MANIFEST  JSON-lines manifest (SPEC.md); OUT the results folder (shared by all tasks).
# SHARDS    the number of shards N: give it, so a task resubmitted alone (--array=17) keeps its
#           shard (default: SLURM_ARRAY_TASK_COUNT). Shard I of N is the manifest's lines k with
#           k mod N = I; task I completes shard I = SLURM_ARRAY_TASK_ID.
# JOBS      scenes side by side inside one task (default 1; each gets its own GPU when the task
#           holds several).
# CSSC      the cssc binary (default: cssc on PATH); CSSC_ARGS more `cssc complete` options,
#           e.g. "--planner u10 --config paper".
#
# Requeue-safe: a finished scene (OUT/<id>/report.json) is never redone and a scene in progress
# is started over, so a preempted or requeued task, or a resubmission of failed tasks, picks up
# where it stopped. Machines without GPUs: add --gres=none on the sbatch line.
#SBATCH --job-name=cssc-batch
#SBATCH --gres=gpu:1
#SBATCH --cpus-per-task=4
#SBATCH --output=logs/cssc-%A_%a.log
#SBATCH --requeue
#SBATCH --open-mode=append
set -euo pipefail
: "${MANIFEST:?export MANIFEST=path/to/manifest.jsonl}"
: "${OUT:?export OUT=results folder}"
: "${SLURM_ARRAY_TASK_ID:?submit as an array: sbatch --array=0-(N-1)}"
shards=${SHARDS:-${SLURM_ARRAY_TASK_COUNT:?set SHARDS=N}}
echo "cssc-batch: task ${SLURM_ARRAY_JOB_ID:-?}_${SLURM_ARRAY_TASK_ID} (shard ${SLURM_ARRAY_TASK_ID}/${shards}) on $(hostname), restart ${SLURM_RESTART_COUNT:-0}, GPUs ${CUDA_VISIBLE_DEVICES:-none}"
# shellcheck disable=SC2086  # CSSC_ARGS is a list of options
exec "${CSSC:-cssc}" batch --manifest "$MANIFEST" -o "$OUT" --shards "$shards" \
  --jobs "${JOBS:-1}" ${CSSC_ARGS:-}
