#!/usr/bin/env bash
# pilot-fpi (w 0.6, fixed before any held-out episode) and pilot-fpi-w045 (w 0.45, chosen on the
# validation seeds after the held-out look at w 0.6) on fresh seeds (60000 + k, used by nothing
# else, 100 episodes) with their start and the heuristics in one CSV; and w 0.45 on the held-out
# seeds too (30000 + k, the CSV of evaluate.sh). Run from this folder; rerunning resumes.
set -euo pipefail
export PYTHONPATH=$PWD UAV_MARL_PLUGINS=fpi
fpi() { UAV_MARL_MODELS=$PWD/models uav-marl "$@"; }
modes="--action-modes sample spread"
for m in mappo-dagger-aco acmommt aco greedy lawnmower; do
    uav-marl evaluate --method $m --scenario train --episodes 100 --seed 60000 $modes --out fresh/episodes.csv
done
for m in pilot-fpi pilot-fpi-w045; do
    fpi evaluate --method $m --scenario train --episodes 100 --seed 60000 $modes --out fresh/episodes.csv
done
fpi evaluate --method pilot-fpi-w045 --scenario train --episodes 50 --seed 30000 $modes --out heldout/episodes.csv
python summary.py fresh/episodes.csv > fresh/summary.txt
python summary.py heldout/episodes.csv > heldout/summary.txt
