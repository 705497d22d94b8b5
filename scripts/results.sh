#!/usr/bin/env bash
# Make every figure table of README.md and docs/method.md from fresh runs (about 1.5 hours on 2 cores): the
# sweeps over seeds 1-10 of `paper`, `varied_start`, `crank_grasp` and `crank_varied`; over seeds 1-3 the ablations of
# `contact` and `crank`, the deviations of `paper` and `varied_start` and the unprinted numbers of `paper`;
# all in-process, into docs/data/ (their
# sweeps' run.json and sweep.json, the ablations' ablation.json, which holds the statistics of its runs:
# what test/test_results_tables.py holds the tables against); then `impedance_cell results` writes the
# tables from those files alone.
set -euo pipefail

repo=$(cd -- "$(dirname -- "${BASH_SOURCE[0]}")/.." && pwd -P)
cd "$repo"
scripts/setup_venv.sh
export AMENT_PREFIX_PATH="$repo/.venv"
cell=.venv/bin/impedance_cell
data=docs/data

find "$data" -mindepth 1 -not -name README.md -delete 2>/dev/null || true
mkdir -p "$data"
for scenario in paper varied_start crank_grasp crank_varied; do
  "$cell" sweep --scenario "$scenario" --seeds 1-10 --out "$data/sweep-$scenario"
done
for scenario in contact crank; do
  "$cell" ablate --scenario "$scenario" --seeds 1-3 --out "$data/ablations-$scenario"
done
for scenario in paper varied_start; do
  "$cell" ablate --scenario "$scenario" --variants deviations --seeds 1-3 --out "$data/deviations-$scenario"
done
"$cell" ablate --scenario paper --variants unprinted --seeds 1-3 --out "$data/unprinted-paper"
rm -r "$data"/ablations-*/*-seed*/ "$data"/deviations-*/*-seed*/ "$data"/unprinted-*/*-seed*/  # (ablation.json holds what the tables use)
"$cell" results "$data/sweep-paper/paper-seed1" "$data/sweep-varied_start/varied_start-seed1" \
  "$data/sweep-crank_grasp/crank_grasp-seed1" \
  --sweep "$data/sweep-paper" "$data/sweep-varied_start" "$data/sweep-crank_grasp" \
  --ablation "$data/ablations-contact" "$data/ablations-crank" "$data/deviations-paper" "$data/deviations-varied_start" \
    "$data/unprinted-paper" \
  --update README.md docs/method.md
