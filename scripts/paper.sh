#!/usr/bin/env bash
# Reproduce the paper's experiment: set up .venv, then run the whole cell in
# one process; results go to runs/paper. Extra arguments go to `impedance_cell run`.
set -euo pipefail

repo=$(cd -- "$(dirname -- "${BASH_SOURCE[0]}")/.." && pwd -P)
cd "$repo"
scripts/setup_venv.sh

# The venv is the one ament prefix: its ROS packages and this one.
export AMENT_PREFIX_PATH="$repo/.venv"
exec .venv/bin/impedance_cell run --in-process --scenario paper --out runs/paper "$@"
