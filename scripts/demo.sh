#!/usr/bin/env bash
# The README's first command: set up what is missing (scripts/bootstrap.sh), then run the main demo
# (python -m truss_bringup.demo: isoperimetric octahedron collective rolling to a goal, recorded to a
# rosbag2 MCAP bag, analysed, with a Rerun recording). Arguments go to the demo (see --help).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/bootstrap.sh
set +u
# shellcheck disable=SC1091
source scripts/env.sh
set -u
export MPLBACKEND=Agg
exec python -m truss_bringup.demo "$@"
