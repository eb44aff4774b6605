#!/usr/bin/env bash
# The two README commands:
#   ./quadwheel.sh demo [ARGS...]   build and run the main job (quadwheel demo)
#   ./quadwheel.sh test             build and run every test
# Any other first argument runs that quadwheel subcommand (./quadwheel.sh eval recovery --json).
# Installs what it needs itself: MuJoCo 3.17.0's library from the PyPI wheel (scripts/setup-mujoco.sh).
set -euo pipefail
cd "$(dirname "$0")"
bash scripts/setup-mujoco.sh
cmd=${1:-demo}; shift || true
case "$cmd" in
  test)
    cargo test --workspace --release "$@"
    # The optional ROS 2 front end builds too (the default binary leaves it out).
    cargo check --release -p quadwheel --features ros2
    ;;
  *)
    cargo build --release -p quadwheel
    target=${CARGO_TARGET_DIR:-target}
    exec "$target/release/quadwheel" "$cmd" "$@"
    ;;
esac
