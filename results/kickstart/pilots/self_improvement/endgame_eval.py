"""Pilot: ACO with an end-of-episode sweep (``endgame.py``) on the validation seeds.

Run from the repository root: ``PYTHONPATH=results/kickstart/pilots/self_improvement ENDGAME_H=10 python
results/kickstart/pilots/self_improvement/endgame_eval.py endgame`` (``endgame.log`` has the numbers).
"""

import sys

import endgame
import numpy as np

from uav_marl import registry
from uav_marl.config import get_scenario
from uav_marl.rollout import run_episodes
from uav_marl.threads import limit_threads

limit_threads(1)
cfg = get_scenario("train")
seeds = [10000 + k for k in range(100)]
for name in sys.argv[1:]:
    rows = run_episodes(registry.get(name).make_predictor(), cfg, seeds, method=name)
    obs = np.mean([r["observation_rate"] for r in rows])
    expl = np.mean([r["exploration_rate"] for r in rows])
    print(name, endgame.H, endgame.SWEEP, round(obs, 4), round(expl, 4), flush=True)
