#!/usr/bin/env bash
# Creates .venv and installs stepstone with everything it needs, on a fresh machine.
# open3d 0.20 (`stepstone map`'s PLY/PCD I/O) needs Debian's libusb-1.0-0 at import time: its pip
# wheel's libOpen3D.so.0.20 lists libusb-1.0.so.0 as NEEDED (readelf -d), so install it when missing.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  echo "setup: installing Debian libusb-1.0-0 (needed by open3d)"
  if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
  $SUDO apt-get update -qq && $SUDO apt-get install -y -qq libusb-1.0-0
fi
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $($PY --version)"
  $PY -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[dev,cluster]'
.venv/bin/python -c "import open3d, mujoco, zenoh, osqp, mcap, msgpack, numba, PIL" \
  || { echo "setup: an installed package does not import" >&2; exit 1; }
touch .venv/.installed
echo "setup: done"
