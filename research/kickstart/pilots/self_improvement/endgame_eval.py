"""Pilot: ACO with an end-of-episode sweep (``endgame.py``) on the validation seeds.

Run from the repository root: ``PYTHONPATH=research/kickstart/pilots/self_improvement ENDGAME_H=10 python
research/kickstart/pilots/self_improvement/endgame_eval.py endgame``
(``results/kickstart/pilots/self_improvement/endgame.log`` has the numbers).
"""

import argparse

import numpy as np

from uav_marl.common.threads import limit_threads
from uav_marl.methods import registry
from uav_marl.sim.config import get_scenario
from uav_marl.sim.rollout import run_episodes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", metavar="METHOD", help="a registered method (endgame: the pilot's)")
    a = ap.parse_args()
    import endgame  # registers the method ``endgame`` (ENDGAME_H, ENDGAME_SWEEP, ENDGAME_KEEP)

    limit_threads(1)
    cfg = get_scenario("train")
    seeds = [10000 + k for k in range(100)]
    for name in a.names:
        rows = run_episodes(registry.get(name).make_predictor(), cfg, seeds, method=name)
        obs = np.mean([r["observation_rate"] for r in rows])
        expl = np.mean([r["exploration_rate"] for r in rows])
        print(name, endgame.H, endgame.SWEEP, round(obs, 4), round(expl, 4), flush=True)


if __name__ == "__main__":
    main()
