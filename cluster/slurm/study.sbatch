#!/bin/bash
# One shard of a pouch-mc study, as a task of a Slurm array (submit.sh submits it with the
# merge job that depends on it). Environment (sbatch --export): STUDY (the study file),
# SAMPLES (of the whole study), SHARDS (the array's size N), OUT (the base output folder);
# optional SEED, POUCH_MC (the binary; default: pouch-mc on PATH).
#
# Task K runs samples [K·S/N, (K+1)·S/N) into $OUT/shard-K. It always runs with --resume: a
# task that is preempted or killed and requeued (--requeue) continues from its last
# checkpoint chunk, and a task that had finished only reports again. pouch-mc is exec'd, so
# the SIGTERM Slurm sends before a kill reaches it: it checkpoints what finished and exits 130.
#SBATCH --job-name=pouch-mc
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --cpus-per-task=1
set -euo pipefail
: "${STUDY:?set STUDY}" "${SAMPLES:?set SAMPLES}" "${SHARDS:?set SHARDS}" "${OUT:?set OUT}"
K=${SLURM_ARRAY_TASK_ID:?submit as an array job: --array=0-$((SHARDS - 1))}
exec "${POUCH_MC:-pouch-mc}" run "$STUDY" --samples "$SAMPLES" --shard "$K/$SHARDS" \
    --out "$OUT/shard-$K" --threads "${SLURM_CPUS_PER_TASK:-1}" --resume --quiet \
    ${SEED:+--seed "$SEED"}
