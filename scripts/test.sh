#!/usr/bin/env bash
# Run the test suite with the venv's Python from the repo root, after setting
# up .venv. Arguments go to pytest (e.g. a test file, -k EXPR, -x).
set -euo pipefail

repo=$(cd -- "$(dirname -- "${BASH_SOURCE[0]}")/.." && pwd -P)
cd "$repo"
scripts/setup_venv.sh

# Keep this run's ROS graph to itself: its own domain, this machine only.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$((RANDOM % 100 + 1))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# The venv is the one ament prefix: its ROS packages and this one.
export AMENT_PREFIX_PATH="$repo/.venv"
echo "test.sh: ROS_DOMAIN_ID=$ROS_DOMAIN_ID AMENT_PREFIX_PATH=$AMENT_PREFIX_PATH" >&2

rc=0
# No path given: pytest runs testpaths (setup.cfg: test), so `test.sh test/x.py` runs x.py only.
.venv/bin/python -m pytest -q "$@" || rc=$?
if ((rc == 5)); then
  echo "test.sh: pytest collected no tests; that is a failure" >&2
  exit 1
fi
exit "$rc"
