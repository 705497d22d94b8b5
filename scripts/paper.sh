#!/usr/bin/env bash
# Reproduce the paper's experiment: set up .venv, then run the cell on the node
# graph (four processes and the recorder, lockstep); the bag, run.json and the
# node logs go to bags/paper-<UTC time>/. Extra arguments go to `impedance_cell
# run` (--in-process: the same computation in one process).
set -euo pipefail

repo=$(cd -- "$(dirname -- "${BASH_SOURCE[0]}")/.." && pwd -P)
cd "$repo"
scripts/setup_venv.sh

# The venv is the one ament prefix: its ROS packages and this one.
export AMENT_PREFIX_PATH="$repo/.venv"
exec .venv/bin/impedance_cell run --scenario paper --out "bags/paper-$(date -u +%Y%m%dT%H%M%SZ)" "$@"
