#!/bin/bash
# A sharded `quadwheel eval EVAL` (EVAL: recovery, the default, nav, nav-suite, tracking, terrain
# or localization) on one box with GNU parallel (one shard per core at a time), then the merge: the
# unsharded run's table (or JSON, with MERGE_ARGS=--json). From the repo root:
#
#   scripts/cluster/parallel.sh N OUTDIR [eval args...]
#   e.g. EVAL=tracking scripts/cluster/parallel.sh 4 runs/tracking --episodes 400
#
# JOBS shards run at once (default: the core count), each with one thread (recovery, tracking,
# terrain: --threads 1; nav-suite: --jobs 1) unless the args say otherwise. OUTDIR keeps
# shard-I.json. QUADWHEEL names the binary (default: on PATH).
set -euo pipefail
n=${1:?usage: parallel.sh N OUTDIR [eval args...]}
out=${2:?usage: parallel.sh N OUTDIR [eval args...]}
shift 2
export QUADWHEEL=${QUADWHEEL:-quadwheel} N=$n OUT=$out EVAL=${EVAL:-recovery}
case $EVAL in
    recovery | tracking | terrain) flag=--threads ;;
    nav-suite) flag=--jobs ;;
    nav | localization) flag= ;;
    *) echo "EVAL=$EVAL is not one of recovery, nav, nav-suite, tracking, terrain, localization" >&2; exit 2 ;;
esac
mkdir -p "$out"
rm -f "$out"/shard-*.json
threads=()
[[ -z $flag || " $* " == *" $flag "* ]] || threads=("$flag" 1)
shard() {
    local i=$1
    shift
    "$QUADWHEEL" eval "$EVAL" "$@" --shard "$i/$N" --json > "$OUT/shard-$i.json.tmp" &&
        mv "$OUT/shard-$i.json.tmp" "$OUT/shard-$i.json"
}
export -f shard
seq 0 $((n - 1)) | parallel -j "${JOBS:-$(nproc)}" --halt now,fail=1 -q \
    shard {} "$@" "${threads[@]}"
# shellcheck disable=SC2086
"$QUADWHEEL" merge ${MERGE_ARGS:-} "$out"/shard-*.json
