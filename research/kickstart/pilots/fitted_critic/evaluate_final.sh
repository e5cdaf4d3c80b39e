#!/usr/bin/env bash
# Two more seed sets no run, pilot or choice has seen (80000 + k and 90000 + k, 100 episodes each;
# checked against every CSV under results/ before they were played): the registered
# mappo-fpi-aco, its start, the pilot's policies and the heuristics, then the pooled reading over
# all five unseen sets (held-out, fresh, confirmation and these two). Run from any folder (it
# runs in the pilot's data folder results/kickstart/pilots/fitted_critic); rerunning resumes.
case "${1:-}" in -h|--help) sed -n '2,/^[^#]/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//'; exit 0;; esac
set -euo pipefail
source "$(dirname "$0")/setup.bash"  # HERE, the data folder, fpi, modes
for s in "80000 final80" "90000 final90"; do
    set -- $s
    for m in acmommt aco greedy lawnmower mappo-dagger-aco mappo-fpi-aco; do
        uav-marl evaluate --method $m --scenario train --episodes 100 --seed $1 $modes --out $2/episodes.csv
    done
    for m in pilot-fpi pilot-fpi-w045 pilot-fpi-summary; do
        fpi evaluate --method $m --scenario train --episodes 100 --seed $1 $modes --out $2/episodes.csv
    done
    python "$HERE/summary.py" $2/episodes.csv > $2/summary.txt
done
mkdir -p pooled5
python "$HERE/summary.py" --out pooled5 heldout/episodes.csv fresh/episodes.csv confirm/episodes.csv \
    final80/episodes.csv final90/episodes.csv > pooled5/summary.txt
