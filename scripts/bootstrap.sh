#!/usr/bin/env bash
# Set up everything trussbot needs, idempotently:
#   1. a virtual environment .venv from the machine's python3 (Python 3.11),
#   2. the pinned requirements.txt (re-installed only when the file changes),
#   3. a colcon build of src/ into install/ (re-run only when build inputs change).
# A second run reuses all of it and takes about a second.
# TRUSSBOT_USE_SYSTEM_ROS=1: use an existing /opt/ros/jazzy instead of the ROS 2 wheels.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
mkdir -p .stamps
python_bin="${PYTHON:-python3}"
system_ros="${TRUSSBOT_USE_SYSTEM_ROS:-0}"
did=0
log() { did=1; printf '[bootstrap] %s\n' "$*" >&2; }

if [ "$system_ros" = "1" ] && [ ! -f /opt/ros/jazzy/setup.bash ]; then
  log "TRUSSBOT_USE_SYSTEM_ROS=1 but /opt/ros/jazzy/setup.bash does not exist"; exit 2
fi

# 1. virtual environment
if [ ! -x .venv/bin/python3 ] || ! .venv/bin/python3 -c 'import sys' 2>/dev/null; then
  log "creating .venv with $($python_bin --version 2>&1)"
  rm -rf .venv
  if [ "$system_ros" = "1" ]; then
    "$python_bin" -m venv --system-site-packages .venv
  else
    "$python_bin" -m venv .venv
  fi
  rm -f .stamps/requirements.sha .stamps/build.sha
fi

# 2. requirements (hash of the file + mode)
req_hash="$( (cat requirements.txt; echo "system_ros=$system_ros") | sha256sum | cut -d' ' -f1)"
if [ "$(cat .stamps/requirements.sha 2>/dev/null)" != "$req_hash" ]; then
  log "installing requirements.txt (cold start: about a minute)"
  .venv/bin/python3 -m pip install --quiet --disable-pip-version-check --upgrade pip
  if [ "$system_ros" = "1" ]; then
    grep -v -E '^(ros-jazzy-|colcon-)' requirements.txt > .stamps/requirements-system-ros.txt
    .venv/bin/python3 -m pip install --quiet --disable-pip-version-check -r .stamps/requirements-system-ros.txt
  else
    .venv/bin/python3 -m pip install --quiet --disable-pip-version-check -r requirements.txt
  fi
  echo "$req_hash" > .stamps/requirements.sha
  rm -f .stamps/build.sha
fi

# 3. colcon build when its inputs change (package manifests, build files, messages, file list).
# Python sources are symlink-installed, so editing a module needs no rebuild.
build_hash="$(
  { find src -type f \( -name package.xml -o -name setup.py -o -name setup.cfg \
      -o -name CMakeLists.txt -o -name '*.msg' -o -name '*.srv' -o -path '*/resource/*' \) \
      -print0 | sort -z | xargs -0 sha256sum
    find src -type d -not -path '*/__pycache__*' | sort
    echo "system_ros=$system_ros"; } | sha256sum | cut -d' ' -f1)"
if [ ! -f install/local_setup.bash ] || [ "$(cat .stamps/build.sha 2>/dev/null)" != "$build_hash" ]; then
  log "building the workspace with colcon (cold start: about a minute)"
  bash scripts/build.sh >.stamps/build.log 2>&1 || { cat .stamps/build.log >&2; log "colcon build failed"; exit 1; }
  echo "$build_hash" > .stamps/build.sha
fi
[ "$did" = 1 ] && printf '[bootstrap] environment ready: source scripts/env.sh\n' >&2
exit 0
