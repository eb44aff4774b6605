#!/bin/bash
# End-to-end test of the Slurm path on a real, single-node Slurm on this machine: installs Debian's
# slurmd, slurmctld, slurm-client and munge if missing (apt-get, needs root), writes a slurm.conf
# under a temporary directory (node at 127.0.0.1, state, spool, logs and pids there too), starts
# munged, slurmctld and slurmd by hand (no systemd), submits an 8-shard array of a small
# `eval recovery` with submit.sh, waits for its merge job, and compares the merged JSON with an
# unsharded run's, byte for byte; then the same for a 3-shard `eval tracking` (EVAL=tracking).
# Stops the daemons it started by their pids. From the repo root:
#
#   scripts/cluster/test-slurm.sh
#
# QUADWHEEL names the binary (default target/release/quadwheel, then `quadwheel` on PATH);
# TRIALS the trials per terrain (default 256: 8 chunks of 32 a row, one per shard); KEEP=1 keeps
# the temporary directory. Needs an interface with an address besides lo (slurmctld does not start
# in a network namespace that holds only lo). Exit 0: both merges equal their unsharded runs.
set -euo pipefail
cd "$(dirname "$0")/../.."
root=$(pwd)
q=${QUADWHEEL:-$root/target/release/quadwheel}
[[ -x $q ]] || q=$(command -v quadwheel) || {
    echo "no quadwheel binary: build it (cargo build --release -p quadwheel) or set QUADWHEEL" >&2
    exit 2
}
export QUADWHEEL=$q
trials=${TRIALS:-256}
shards=8
args=(--terrain all --trials "$trials")
t_start=$(date +%s)

if ! command -v slurmctld > /dev/null || ! command -v munged > /dev/null; then
    [[ $(id -u) == 0 ]] || { echo "installing Slurm needs root" >&2; exit 2; }
    echo "installing slurmd slurmctld slurm-client munge" >&2
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        slurmd slurmctld slurm-client munge > /dev/null
fi
t_installed=$(date +%s)

tmp=$(mktemp -d /tmp/qw-slurm.XXXXXX)
mkdir -p "$tmp"/{state,spool,log,run,out}
host=$(hostname -s)
pids=()
cleanup() {
    local rc=$?
    for p in "${pids[@]}"; do
        kill "$p" 2> /dev/null || true
    done
    for p in "${pids[@]}"; do
        while kill -0 "$p" 2> /dev/null; do sleep 0.2; done
    done
    if [[ $rc != 0 ]]; then
        echo "failed (exit $rc); logs in $tmp/log" >&2
        tail -n 20 "$tmp"/log/*.log "$tmp"/out/*.out 2> /dev/null >&2 || true
    elif [[ -z ${KEEP:-} ]]; then
        rm -rf "$tmp"
    fi
    exit "$rc"
}
trap cleanup EXIT

# munge: the key if the package left none, then munged as user munge (unless one already runs).
if [[ ! -s /etc/munge/munge.key ]]; then
    install -d -o munge -g munge -m 0700 /etc/munge
    dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key status=none
    chown munge:munge /etc/munge/munge.key
    chmod 0400 /etc/munge/munge.key
fi
install -d -o munge -g munge -m 0755 /run/munge
install -d -o munge -g munge -m 0700 /var/lib/munge /var/log/munge
if [[ -S /run/munge/munge.socket.2 ]] && munge -n < /dev/null > /dev/null 2>&1; then
    echo "munged already runs: using it" >&2
else
    runuser -u munge -- munged --force
    for _ in $(seq 50); do [[ -s /run/munge/munged.pid ]] && break; sleep 0.1; done
    pids+=("$(cat /run/munge/munged.pid)")
fi

export SLURM_CONF=$tmp/slurm.conf
cat > "$SLURM_CONF" << EOF
ClusterName=qwtest
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=16817
SlurmdPort=16818
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$tmp/state
SlurmdSpoolDir=$tmp/spool
SlurmctldPidFile=$tmp/run/slurmctld.pid
SlurmdPidFile=$tmp/run/slurmd.pid
SlurmctldLogFile=$tmp/log/slurmctld.log
SlurmdLogFile=$tmp/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
MpiDefault=none
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SlurmctldTimeout=30
SlurmdTimeout=30
NodeName=$host NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
slurmctld -f "$SLURM_CONF"
for _ in $(seq 100); do [[ -s $tmp/run/slurmctld.pid ]] && break; sleep 0.1; done
pids+=("$(cat "$tmp/run/slurmctld.pid")")
slurmd -f "$SLURM_CONF" -N "$host"
for _ in $(seq 100); do [[ -s $tmp/run/slurmd.pid ]] && break; sleep 0.1; done
pids+=("$(cat "$tmp/run/slurmd.pid")")
for _ in $(seq 120); do
    state=$(sinfo -h -n "$host" -o %t 2> /dev/null || true)
    [[ $state == idle ]] && break
    sleep 0.5
done
[[ $state == idle ]] || { echo "the node did not come up (state '$state')" >&2; exit 1; }
t_up=$(date +%s)
echo "slurm up on $host ($(nproc) CPUs) after $((t_up - t_installed)) s" >&2

# Waits for an array job and its merge job (ids $1 $2) to leave the queue.
wait_jobs() {
    local array=$1 merge=$2
    local deadline=$(($(date +%s) + ${TIMEOUT_S:-1800}))
    while squeue -h -j "$array,$merge" 2> /dev/null | grep -q .; do
        if squeue -h -j "$merge" -o %r 2> /dev/null | grep -q DependencyNeverSatisfied; then
            echo "a shard failed: the merge job will not run" >&2
            scancel "$merge" || true
            exit 1
        fi
        (($(date +%s) < deadline)) || { echo "timed out waiting for the jobs" >&2; scancel "$array" "$merge" || true; exit 1; }
        sleep 1
    done
}

read -r array merge < <(EVAL=recovery scripts/cluster/submit.sh "$shards" "$tmp/out" "${args[@]}")
wait_jobs "$array" "$merge"
t_merged=$(date +%s)
[[ -s $tmp/out/recovery.json ]] || { echo "the merge job wrote no recovery.json" >&2; exit 1; }
cat "$tmp/out/table.txt"

"$q" eval recovery "${args[@]}" --json > "$tmp/unsharded.json"
t_unsharded=$(date +%s)
if cmp -s "$tmp/unsharded.json" "$tmp/out/recovery.json"; then
    verdict="identical"
else
    verdict="DIFFERENT"
fi
echo "merged 8 Slurm shards vs one run ($trials trials x 4 terrains): $verdict"
echo "times: install $((t_installed - t_start)) s, daemons up $((t_up - t_installed)) s," \
    "array + merge $((t_merged - t_up)) s, unsharded run (2 threads) $((t_unsharded - t_merged)) s," \
    "total $((t_unsharded - t_start)) s"
[[ $verdict == identical ]]

# Another evaluation through the same scripts: a 3-shard `eval tracking` (seconds).
read -r array merge < <(EVAL=tracking scripts/cluster/submit.sh 3 "$tmp/out-tracking" --episodes 8)
wait_jobs "$array" "$merge"
"$q" eval tracking --episodes 8 --out "$tmp/tracking-plots" --json > "$tmp/tracking.json"
if cmp -s "$tmp/tracking.json" "$tmp/out-tracking/tracking.json"; then
    echo "merged 3 Slurm shards of eval tracking vs one run: identical"
else
    echo "merged 3 Slurm shards of eval tracking vs one run: DIFFERENT" >&2
    exit 1
fi
