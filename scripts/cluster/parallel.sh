#!/bin/bash
# A sharded `quadwheel eval recovery` on one box with GNU parallel (one shard per core at a time),
# then the merge: the unsharded run's table (or JSON, with MERGE_ARGS=--json). From the repo root:
#
#   scripts/cluster/parallel.sh N OUTDIR [eval recovery args...]
#
# JOBS shards run at once (default: the core count), each with one thread unless the args say
# --threads. OUTDIR keeps shard-I.json. QUADWHEEL names the binary (default: on PATH).
set -euo pipefail
n=${1:?usage: parallel.sh N OUTDIR [eval recovery args...]}
out=${2:?usage: parallel.sh N OUTDIR [eval recovery args...]}
shift 2
export QUADWHEEL=${QUADWHEEL:-quadwheel} N=$n OUT=$out
mkdir -p "$out"
rm -f "$out"/shard-*.json
threads=()
[[ " $* " == *" --threads "* ]] || threads=(--threads 1)
shard() {
    local i=$1
    shift
    "$QUADWHEEL" eval recovery "$@" --shard "$i/$N" --json > "$OUT/shard-$i.json.tmp" &&
        mv "$OUT/shard-$i.json.tmp" "$OUT/shard-$i.json"
}
export -f shard
seq 0 $((n - 1)) | parallel -j "${JOBS:-$(nproc)}" --halt now,fail=1 -q \
    shard {} "$@" "${threads[@]}"
# shellcheck disable=SC2086
"$QUADWHEEL" merge ${MERGE_ARGS:-} "$out"/shard-*.json
