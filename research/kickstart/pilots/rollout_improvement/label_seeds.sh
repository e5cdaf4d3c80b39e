#!/usr/bin/env bash
# The heuristics and the start policy on the 32 labelled episodes (seeds 3,000,000 + k): label_seeds.csv,
# in the pilot's data folder results/kickstart/pilots/rollout_improvement (it runs there from any folder).
case "${1:-}" in -h|--help) sed -n '2,/^[^#]/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//'; exit 0;; esac
set -euo pipefail
cd "$(dirname "$0")/../../../../results/kickstart/pilots/rollout_improvement"
for m in acmommt aco; do
  uav-marl evaluate --method $m --scenario train --episodes 32 --seed 3000000 --jobs 1 --out label_seeds.csv
done
uav-marl evaluate --method mappo-dagger-aco --model ../../runs/train__mappo-dagger-aco__0/policy.json --scenario train \
    --episodes 32 --seed 3000000 --action-modes spread --jobs 1 --out label_seeds.csv
