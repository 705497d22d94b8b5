#!/usr/bin/env bash
# Run the test suite with the venv's Python from the repo root, after setting up .venv. Arguments go to
# pytest (e.g. a test file, -k EXPR, -x).
#
# Two passes: the tests not marked `alone` on two pytest-xdist workers (whole modules to a worker, the
# long ones first: test/conftest.py), then the timing-sensitive ones (`alone`) one at a time with nothing
# beside them. Each module and each test runs in a ROS domain of its own (conftest.py),
# discovery on this machine only. At the end: the 25 slowest tests of both passes and each pass's time,
# beside the machine's speed before and after (the rclpy round trip, a fixed Python workload).
set -euo pipefail

repo=$(cd -- "$(dirname -- "${BASH_SOURCE[0]}")/.." && pwd -P)
cd "$repo"
scripts/setup_venv.sh

export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# The venv is the one ament prefix: its ROS packages and this one.
export AMENT_PREFIX_PATH="$repo/.venv"
echo "test.sh: AMENT_PREFIX_PATH=$AMENT_PREFIX_PATH${IMPEDANCE_TEST_REQUIRE:+ IMPEDANCE_TEST_REQUIRE=$IMPEDANCE_TEST_REQUIRE}" >&2

# the passes' JUnit XML reports: kept in $TEST_REPORTS if set, else in a directory removed at the end
if [[ -n ${TEST_REPORTS:-} ]]; then
  reports=$TEST_REPORTS
  mkdir -p "$reports"
else
  reports=$(mktemp -d)
  trap 'rm -rf "$reports"' EXIT
fi
.venv/bin/python scripts/machine_reference.py "before the suite" || true
workers=${TEST_WORKERS:-2}
declare -A rc
# No path given: pytest runs testpaths (setup.cfg: test), so `test.sh test/x.py` runs x.py only.
rc[parallel]=0
.venv/bin/python -m pytest -q -n "$workers" --dist loadfile --no-loadscope-reorder -m "not alone" \
  --junitxml="$reports/parallel.xml" "$@" || rc[parallel]=$?
rc[alone]=0
.venv/bin/python -m pytest -q -p no:xdist -m alone --junitxml="$reports/alone.xml" "$@" || rc[alone]=$?

.venv/bin/python scripts/slowest_tests.py 25 "$reports/parallel.xml" "$reports/alone.xml" || true
.venv/bin/python scripts/machine_reference.py "after the suite" || true

# pytest's exit code 5 (nothing collected) fails the run where both passes collected nothing; a pass
# with nothing of its kind in a selection (`test.sh test/test_crank.py` has no `alone` test) is fine
for pass in parallel alone; do
  if ((rc[$pass] != 0 && rc[$pass] != 5)); then
    echo "test.sh: the $pass pass failed (pytest exit code ${rc[$pass]})" >&2
    exit "${rc[$pass]}"
  fi
done
if ((rc[parallel] == 5 && rc[alone] == 5)); then
  echo "test.sh: pytest collected no tests; that is a failure" >&2
  exit 1
fi
exit 0
