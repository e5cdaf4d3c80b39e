#!/usr/bin/env bash
# pilot-fpi-summary (a critic that also reads the obs_summary channels; w 0.6 and tau 0.2 as
# pilot-fpi, kept after w 0.45 was also played on seed 0's validation episodes, before seeds 1 and
# 2 were fitted) on the validation seeds (10000 + k), then every policy of
# this pilot, their start and the heuristics on confirmation seeds 70000 + k (100 episodes, used by
# nothing else before), and pilot-fpi-summary on Fig. 7's points (40000 + k). Run from any folder
# (it runs in the pilot's data folder results/kickstart/pilots/fitted_critic); rerunning resumes.
case "${1:-}" in -h|--help) sed -n '2,/^[^#]/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//'; exit 0;; esac
set -euo pipefail
source "$(dirname "$0")/setup.bash"  # HERE, the data folder, fpi, modes
fpi evaluate --method pilot-fpi-summary --scenario train --episodes 100 --seed 10000 $modes --out validation/episodes.csv
python "$HERE/summary.py" validation/episodes.csv > validation/summary.txt
for m in acmommt aco greedy lawnmower mappo-dagger-aco; do
    uav-marl evaluate --method $m --scenario train --episodes 100 --seed 70000 $modes --out confirm/episodes.csv
done
for m in pilot-fpi pilot-fpi-w045 pilot-fpi-summary; do
    fpi evaluate --method $m --scenario train --episodes 100 --seed 70000 $modes --out confirm/episodes.csv
done
python "$HERE/summary.py" confirm/episodes.csv > confirm/summary.txt
fpi benchmark --methods pilot-fpi-summary $modes --seed 40000 --out-dir fig7
python "$HERE/fig7.py" > fig7/points.txt
# and on the other two sets no choice of it has seen (held-out 30000 + k, 50 episodes; fresh
# 60000 + k, 100), beside the rows already there, for the pooled reading over the three sets
fpi evaluate --method pilot-fpi-summary --scenario train --episodes 50 --seed 30000 $modes --out heldout/episodes.csv
fpi evaluate --method pilot-fpi-summary --scenario train --episodes 100 --seed 60000 $modes --out fresh/episodes.csv
python "$HERE/summary.py" heldout/episodes.csv > heldout/summary.txt
python "$HERE/summary.py" fresh/episodes.csv > fresh/summary.txt
python "$HERE/summary.py" --out pooled heldout/episodes.csv fresh/episodes.csv confirm/episodes.csv > pooled/summary.txt
# the registered variant mappo-fpi-aco (uav-marl train runs the step; results/models/mappo-fpi-aco)
# on the same three sets
for s in "50 30000 heldout" "100 60000 fresh" "100 70000 confirm"; do
    set -- $s
    uav-marl evaluate --method mappo-fpi-aco --scenario train --episodes $1 --seed $2 $modes --out $3/episodes.csv
    python "$HERE/summary.py" $3/episodes.csv > $3/summary.txt
done
python "$HERE/summary.py" --out pooled heldout/episodes.csv fresh/episodes.csv confirm/episodes.csv > pooled/summary.txt
