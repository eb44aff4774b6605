#!/bin/bash
# Submits a sharded `quadwheel eval EVAL` (EVAL: recovery, the default, nav, nav-suite, tracking,
# terrain or localization) to Slurm: an N-task job array (slurm-eval.sbatch) and a merge job that
# runs when every task has succeeded (--dependency=afterok). Run from the repository root:
#
#   scripts/cluster/submit.sh N OUTDIR [eval args...]
#   e.g. scripts/cluster/submit.sh 32 runs/table2 --trials 25000
#        EVAL=nav-suite scripts/cluster/submit.sh 16 runs/suite --generate 200 --trials-per-world 5
#
# OUTDIR gets shard-I.json per task, slurm-*.out logs, and from the merge table.txt (the unsharded
# run's table) and EVAL.json (its --json, e.g. recovery.json). Prints the two job ids. QUADWHEEL
# names the binary (default: on PATH); give it as an absolute path, the jobs see the submit
# environment. Extra sbatch options (partition, account, time):
# SBATCH_ARGS="--partition=cpu --time=2:00:00".
set -euo pipefail
n=${1:?usage: submit.sh N OUTDIR [eval args...]}
out=${2:?usage: submit.sh N OUTDIR [eval args...]}
shift 2
here=$(cd "$(dirname "$0")" && pwd)
q=${QUADWHEEL:-quadwheel}
export EVAL=${EVAL:-recovery}
mkdir -p "$out"
rm -f "$out"/shard-*.json
# shellcheck disable=SC2086
array=$(sbatch --parsable ${SBATCH_ARGS:-} --array="0-$((n - 1))" --job-name="qw-$EVAL" \
    --output="$out/slurm-%A_%a.out" "$here/slurm-eval.sbatch" "$out" "$@")
array=${array%%;*}
# shellcheck disable=SC2086
merge=$(sbatch --parsable ${SBATCH_ARGS:-} --dependency="afterok:$array" --job-name=qw-merge \
    --output="$out/merge.out" \
    --wrap="'$q' merge '$out'/shard-*.json > '$out/table.txt' && '$q' merge --json '$out'/shard-*.json > '$out/$EVAL.json'")
merge=${merge%%;*}
echo "$array $merge"
echo "array job $array ($n shards of eval $EVAL), merge job $merge: $out/table.txt and $out/$EVAL.json" >&2
