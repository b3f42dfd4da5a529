#!/usr/bin/env bash
# Set up what is missing (scripts/bootstrap.sh) and run the whole test suite.
# Extra arguments go to pytest, e.g. `bash scripts/test.sh tests/kinematics -q`.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash scripts/bootstrap.sh
set +u
# shellcheck disable=SC1091
source scripts/env.sh
set -u
# A private DDS domain for this run, localhost-only discovery (tests/conftest.py keeps them).
export TRUSSBOT_TEST_DOMAIN="${TRUSSBOT_TEST_DOMAIN:-$(( 10 + $$ % 90 ))}"
export ROS_DOMAIN_ID="$TRUSSBOT_TEST_DOMAIN"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export MPLBACKEND=Agg
rc=0
python -m pytest "$@" || rc=$?
if [ "$rc" -eq 5 ]; then echo "pytest collected no tests" >&2; fi
exit "$rc"
