#!/bin/bash
# One shard of a sharded `quadwheel eval recovery`, as a Slurm job array task:
#
#   sbatch --array=0-7 scripts/cluster/slurm-recovery.sbatch OUTDIR [eval recovery args...]
#
# Task I of the array's N writes OUTDIR/shard-I.json (`--shard I/N --json`: its trials' records,
# the run's settings and input hashes); `quadwheel merge OUTDIR/shard-*.json` then prints the
# unsharded run's table (submit.sh queues that merge after the array). The array's indices must be
# 0..N-1 (a `%K` limit is fine). Runs in the submit directory (the repository root: the default
# policy and config paths are relative to it); QUADWHEEL names the binary (default: on PATH).
#SBATCH --job-name=qw-recovery
#SBATCH --cpus-per-task=1
set -euo pipefail
out=${1:?usage: sbatch --array=0-N slurm-recovery.sbatch OUTDIR [eval recovery args...]}
shift
: "${SLURM_ARRAY_TASK_ID:?not a job array task (sbatch --array=0-N)}"
i=$SLURM_ARRAY_TASK_ID
n=$SLURM_ARRAY_TASK_COUNT
threads=()
[[ " $* " == *" --threads "* ]] || threads=(--threads "${SLURM_CPUS_PER_TASK:-1}")
mkdir -p "$out"
"${QUADWHEEL:-quadwheel}" eval recovery "$@" "${threads[@]}" --shard "$i/$n" --json \
    > "$out/shard-$i.json.tmp"
mv "$out/shard-$i.json.tmp" "$out/shard-$i.json"
