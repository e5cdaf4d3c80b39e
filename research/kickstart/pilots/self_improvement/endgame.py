"""Pilot controller: ACO, then for the last ``ENDGAME_H`` steps a sweep (``endgame_eval.py``)."""

import argparse
import os

import numpy as np

from baselines.aco import ACOController
from baselines.base import Controller
from baselines.greedy import GreedyController
from uav_marl.methods import registry

if __name__ == "__main__":  # a module (``endgame_eval.py`` imports it): as a script it only answers --help
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()

H = int(os.environ.get("ENDGAME_H", "20"))
SWEEP = os.environ.get("ENDGAME_SWEEP", "greedy")


class Endgame(Controller):
    name = "endgame"

    def reset(self, config, seed=None):
        super().reset(config, seed)
        self.a = ACOController()
        self.a.reset(config, seed)
        self.b = GreedyController({"w_track": 0.0}) if SWEEP == "greedy" else ACOController({"p_min": 1.0})
        self.b.reset(config, seed)

    def act(self, k, det):
        x = self.a.act(k, det)
        y = self.b.act(k, det)
        if k.t < k.config.max_steps - H:
            return x
        if os.environ.get("ENDGAME_KEEP") == "1":
            from baselines.perception import believed_targets

            _, in_view = believed_targets(k, k.config.sensing_radius, 0.7)
            return np.where(in_view.any(axis=1), x, y)
        return y


registry.register("endgame", kind="heuristic", predictor="endgame:Endgame", params="baselines.base:NoParams")
