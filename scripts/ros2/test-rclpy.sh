#!/usr/bin/env bash
# Interop check of quadwheel-ros2's messages against real ROS 2 (rclpy + Fast DDS from PyPI):
# per message type, the CDR bytes both ways and a DDS exchange both ways (see rclpy_check.py).
#
#   scripts/ros2/test-rclpy.sh [SECONDS]
#
# Makes a venv under /var/tmp (VENV=..., reused when present; ~20 s and 260 MB the first time),
# builds the `interop` example, and runs both sides inside a network namespace with only `lo`
# (`unshare -n`, so no DDS traffic leaves the machine) when it can, else on the host's network.
# Env: VENV, CARGO_TARGET_DIR, ROS_DOMAIN_ID (default 7), NO_NETNS=1 (skip the namespace).
set -euo pipefail
cd "$(dirname "$0")/../.."
SECONDS_LIMIT=${1:-20}
VENV=${VENV:-/var/tmp/quadwheel-rclpy-venv}
DOMAIN=${ROS_DOMAIN_ID:-7}
TARGET=${CARGO_TARGET_DIR:-target}

if [ ! -x "$VENV/bin/python" ] || ! "$VENV/bin/python" -c "import rclpy, nav_msgs" 2>/dev/null; then
  echo "making the rclpy venv in $VENV" >&2
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q "ros-kilted-rclpy[fastrtps]==9.1.2" ros-kilted-std-msgs \
    ros-kilted-sensor-msgs ros-kilted-geometry-msgs ros-kilted-nav-msgs
fi

nice -n 19 cargo build -q -p quadwheel-ros2 --example interop
BIN="$TARGET/debug/examples/interop"
[ -x "$BIN" ] || { echo "no $BIN (set CARGO_TARGET_DIR to the build's target dir)" >&2; exit 1; }

RUN="ROS_DISTRO=kilted '$VENV/bin/python' scripts/ros2/rclpy_check.py '$BIN' --seconds $SECONDS_LIMIT --domain $DOMAIN"
# Fast DDS and RustDDS find each other on lo without multicast (both also send discovery to
# localhost unicast); multicast on lo is switched on anyway, as DDS expects it.
NETNS_SETUP="ip link set lo up && { ip link set lo multicast on; ip route add 224.0.0.0/4 dev lo; } 2>/dev/null; true"
if [ "${NO_NETNS:-0}" != 1 ] && unshare -n true 2>/dev/null; then
  exec unshare -n bash -c "$NETNS_SETUP; $RUN"
else
  echo "no network namespace (unshare -n needs root or user namespaces): running on the host network" >&2
  exec bash -c "$RUN"
fi
