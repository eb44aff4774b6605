#!/bin/bash
# One shard of a sharded `quadwheel eval EVAL` (EVAL: recovery, the default, nav, nav-suite,
# tracking, terrain or localization), as a Slurm job array task:
#
#   EVAL=nav-suite sbatch --array=0-7 scripts/cluster/slurm-eval.sbatch OUTDIR [eval args...]
#
# Task I of the array's N writes OUTDIR/shard-I.json (`--shard I/N --json`: its trials' records,
# the run's settings and input hashes); `quadwheel merge OUTDIR/shard-*.json` then prints the
# unsharded run's table (submit.sh queues that merge after the array). The array's indices must be
# 0..N-1 (a `%K` limit is fine). Runs in the submit directory (the repository root: the default
# policy and config paths are relative to it); QUADWHEEL names the binary (default: on PATH).
# Unless the args say otherwise, recovery, tracking and terrain get `--threads` and nav-suite
# `--jobs` of the task's CPUs (nav and localization run one trial at a time).
#SBATCH --job-name=qw-eval
#SBATCH --cpus-per-task=1
set -euo pipefail
out=${1:?usage: EVAL=... sbatch --array=0-N slurm-eval.sbatch OUTDIR [eval args...]}
shift
: "${SLURM_ARRAY_TASK_ID:?not a job array task (sbatch --array=0-N)}"
eval_cmd=${EVAL:-recovery}
i=$SLURM_ARRAY_TASK_ID
n=$SLURM_ARRAY_TASK_COUNT
case $eval_cmd in
    recovery | tracking | terrain) flag=--threads ;;
    nav-suite) flag=--jobs ;;
    nav | localization) flag= ;;
    *) echo "EVAL=$eval_cmd is not one of recovery, nav, nav-suite, tracking, terrain, localization" >&2; exit 2 ;;
esac
threads=()
[[ -z $flag || " $* " == *" $flag "* ]] || threads=("$flag" "${SLURM_CPUS_PER_TASK:-1}")
mkdir -p "$out"
"${QUADWHEEL:-quadwheel}" eval "$eval_cmd" "$@" "${threads[@]}" --shard "$i/$n" --json \
    > "$out/shard-$i.json.tmp"
mv "$out/shard-$i.json.tmp" "$out/shard-$i.json"
