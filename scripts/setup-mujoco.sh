#!/usr/bin/env bash
# Fetches MuJoCo 3.17.0's shared library from the PyPI wheel (no Python install needed beyond pip)
# into third_party/mujoco/lib, once. Idempotent.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
lib="$root/third_party/mujoco/lib"
ver=3.17.0
if [[ -f "$lib/libmujoco.so.$ver" && -L "$lib/libmujoco.so" ]]; then exit 0; fi
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
echo "setup: fetching mujoco==$ver wheel from PyPI" >&2
python3 -m pip download --quiet --no-deps --only-binary=:all: \
  --platform manylinux_2_28_x86_64 --python-version 3.11 --implementation cp \
  "mujoco==$ver" -d "$tmp"
whl=$(ls "$tmp"/mujoco-$ver-*.whl)
python3 - "$whl" "$tmp/x" <<'PY'
import sys, zipfile
z = zipfile.ZipFile(sys.argv[1])
for n in z.namelist():
    if n.startswith("mujoco/libmujoco.so") or n.startswith("mujoco/include/"):
        z.extract(n, sys.argv[2])
PY
mkdir -p "$lib.partial"
cp "$tmp/x/mujoco/libmujoco.so.$ver" "$lib.partial/"
ln -sf "libmujoco.so.$ver" "$lib.partial/libmujoco.so"
rm -rf "$root/third_party/mujoco/include"; mv "$tmp/x/mujoco/include" "$root/third_party/mujoco/include" 2>/dev/null || true
rm -rf "$lib"; mv "$lib.partial" "$lib"
echo "setup: MuJoCo $ver in $lib" >&2
