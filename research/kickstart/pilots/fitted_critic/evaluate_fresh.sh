#!/usr/bin/env bash
# pilot-fpi (w 0.6, fixed before any held-out episode) and pilot-fpi-w045 (w 0.45, chosen on the
# validation seeds after the held-out look at w 0.6) on fresh seeds (60000 + k, used by nothing
# else, 100 episodes) with their start and the heuristics in one CSV; and w 0.45 on the held-out
# seeds too (30000 + k, the CSV of evaluate.sh). Run from any folder (it runs in the pilot's data
# folder results/kickstart/pilots/fitted_critic); rerunning resumes.
case "${1:-}" in -h|--help) sed -n '2,/^[^#]/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//'; exit 0;; esac
set -euo pipefail
source "$(dirname "$0")/setup.bash"  # HERE, the data folder, fpi, modes
for m in mappo-dagger-aco acmommt aco greedy lawnmower; do
    uav-marl evaluate --method $m --scenario train --episodes 100 --seed 60000 $modes --out fresh/episodes.csv
done
for m in pilot-fpi pilot-fpi-w045; do
    fpi evaluate --method $m --scenario train --episodes 100 --seed 60000 $modes --out fresh/episodes.csv
done
fpi evaluate --method pilot-fpi-w045 --scenario train --episodes 50 --seed 30000 $modes --out heldout/episodes.csv
python "$HERE/summary.py" fresh/episodes.csv > fresh/summary.txt
python "$HERE/summary.py" heldout/episodes.csv > heldout/summary.txt
