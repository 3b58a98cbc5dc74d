#!/usr/bin/env bash
# The test command (README): sets up what the tests need on a fresh machine, then runs
# every test of the workspace. Slow benchmarks are not part of it.
set -euo pipefail
cd "$(dirname "$0")/.."

# 0. System libraries: ffmpeg (the SCARED importer decodes rgb.mp4 with it, and its tests
#    encode fixtures) and libusb-1.0 (Open3D's wheel links it).
apt_install() {
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get install -y -q "$@" >/dev/null 2>&1 || { $sudo apt-get update -q && $sudo apt-get install -y -q "$@"; }
}
if ! command -v ffmpeg >/dev/null || ! command -v ffprobe >/dev/null; then
  echo "== installing ffmpeg"
  apt_install ffmpeg
fi
if ! ldconfig -p | grep -q 'libusb-1.0.so.0'; then
  echo "== installing libusb-1.0"
  apt_install libusb-1.0-0
fi

# 1. Python venv with the reference implementations the interop tests compare against
#    (rosbags, mcap + mcap-ros2-support, Cyclone DDS, pinocchio, OpenCV, Open3D, rerun-sdk),
#    pinned.
if ! .venv/bin/python -c 'import rosbags, mcap_ros2, cyclonedds, numpy, pinocchio, cv2, open3d, rerun' 2>/dev/null; then
  echo "== creating .venv (tests/interop/requirements.txt)"
  python3 -m venv .venv
  .venv/bin/pip install --quiet --disable-pip-version-check -r tests/interop/requirements.txt
fi
# rerun's pip package would report anonymous usage from its viewer and CLI: off first.
.venv/bin/rerun analytics disable >/dev/null 2>&1
export METRISCOPE_PYTHON="$PWD/.venv/bin/python"

# 2. Fetch and build with the network available (the test run below has none).
cargo fetch --locked
cargo test --workspace --locked --no-run

# 3. Run the tests with no network but loopback.
exec scripts/in_private_net.sh cargo test --workspace --locked --offline "$@"
