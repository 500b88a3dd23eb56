#!/bin/bash
# Merges the shards of a pouch-mc array job (study.sbatch) into $OUT/all; submitted by
# submit.sh with --dependency=afterok on the array, so it runs once every task succeeded.
# Environment: SHARDS, OUT; optional POUCH_MC. A requeued merge writes the same result again.
#SBATCH --job-name=pouch-mc-merge
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --cpus-per-task=1
set -euo pipefail
: "${SHARDS:?set SHARDS}" "${OUT:?set OUT}"
shards=()
for ((k = 0; k < SHARDS; k++)); do shards+=("$OUT/shard-$k"); done
exec "${POUCH_MC:-pouch-mc}" merge "${shards[@]}" --out "$OUT/all" --force
