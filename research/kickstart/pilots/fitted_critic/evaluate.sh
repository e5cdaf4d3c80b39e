#!/usr/bin/env bash
# The pilot's evaluations (run from any folder: they run in the pilot's data folder
# results/kickstart/pilots/fitted_critic): validation seeds (10000 + k, 100 episodes) for the
# starts and the improved policies, held-out seeds (30000 + k, 50 episodes) with the heuristics in
# the same CSV, and Fig. 7's twelve points (40000 + k, 10 episodes). Rerunning resumes (the CSVs are
# appended and finished settings skipped by `evaluate`'s own rule).
case "${1:-}" in -h|--help) sed -n '2,/^[^#]/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//'; exit 0;; esac
set -euo pipefail
source "$(dirname "$0")/setup.bash"  # HERE, the data folder, fpi, modes
uav-marl evaluate --method mappo-dagger-aco --scenario train --episodes 100 --seed 10000 $modes --out validation/episodes.csv
fpi evaluate --method pilot-fpi --scenario train --episodes 100 --seed 10000 $modes --out validation/episodes.csv
for m in mappo-dagger-aco acmommt aco greedy lawnmower; do
    uav-marl evaluate --method $m --scenario train --episodes 50 --seed 30000 $modes --out heldout/episodes.csv
done
fpi evaluate --method pilot-fpi --scenario train --episodes 50 --seed 30000 $modes --out heldout/episodes.csv
python "$HERE/summary.py" validation/episodes.csv > validation/summary.txt
python "$HERE/summary.py" heldout/episodes.csv > heldout/summary.txt
fpi benchmark --methods pilot-fpi $modes --seed 40000 --out-dir fig7
python "$HERE/fig7.py" > fig7/points.txt
