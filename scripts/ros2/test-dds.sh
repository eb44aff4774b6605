#!/usr/bin/env bash
# The quadwheel-ros2 tests that go over DDS (two participants in one process; the node with a
# driver and subscribers), inside a network namespace with only `lo` so no DDS traffic leaves the
# machine. Without `unshare -n` they run on the host's network (they need only loopback UDP).
#   scripts/ros2/test-dds.sh [cargo test args...]
set -euo pipefail
cd "$(dirname "$0")/../.."
nice -n 19 cargo test -q -p quadwheel-ros2 --test dds_loopback --test node_dds --no-run
RUN="nice -n 19 cargo test -q -p quadwheel-ros2 --test dds_loopback --test node_dds $* -- --nocapture"
if [ "${NO_NETNS:-0}" != 1 ] && unshare -n true 2>/dev/null; then
  exec unshare -n bash -c "ip link set lo up; $RUN"
else
  echo "no network namespace: running on the host network" >&2
  exec bash -c "$RUN"
fi
