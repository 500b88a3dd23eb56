#!/usr/bin/env bash
# Submits a pouch-mc study to Slurm as an array of N shards plus a merge job that waits for
# all of them (afterok). Prints the two job ids: "ARRAY_ID MERGE_ID".
#
#   cluster/slurm/submit.sh STUDY.toml SAMPLES N OUT [sbatch options…]
#
# Shard K lands in OUT/shard-K, the merged result in OUT/all, the jobs' logs in OUT/slurm-*.out.
# POUCH_MC (the binary) and SEED are passed on when set. Extra options (a partition, --time,
# --cpus-per-task, …) go to both sbatch calls.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
if (($# < 4)); then
    sed -n '2,10p' "$0" >&2
    exit 2
fi
study=$(realpath "$1")
samples=$2
shards=$3
out=$(realpath -m "$4")
shift 4
mkdir -p "$out"
export STUDY="$study" SAMPLES="$samples" SHARDS="$shards" OUT="$out"
array=$(sbatch --parsable --array="0-$((shards - 1))" --chdir="$out" \
    --output="$out/slurm-%A_%a.out" --export=ALL "$@" "$here/study.sbatch")
array=${array%%;*}
merge=$(sbatch --parsable --dependency="afterok:$array" --kill-on-invalid-dep=yes \
    --chdir="$out" --output="$out/slurm-merge-%j.out" --export=ALL "$@" "$here/merge.sbatch")
merge=${merge%%;*}
echo "$array $merge"
