#!/usr/bin/env bash
# Build the colcon workspace (symlink install) under a lock, so parallel callers never clash.
# Usage: bash scripts/build.sh [extra colcon args]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
# shellcheck disable=SC1091
set +u; source scripts/env.sh; set -u
mkdir -p .stamps
exec 9>.stamps/build.lock
flock 9
colcon --log-base log build --symlink-install --base-paths src \
  --event-handlers console_cohesion- summary+ status- \
  --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$root/.venv/bin/python3" "$@"
