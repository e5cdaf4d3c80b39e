"""Plugin: the fitted-critic policy improvement pilot's policies as a method of their own
(``UAV_MARL_PLUGINS=fpi`` with this folder on ``PYTHONPATH``; README "A critic fitted on branched
worlds"). The network and the observation are ``mappo-dagger-aco``'s; only the weights differ
(``fitted.py fit`` writes them), so evaluate with ``--model RUN/policy.json``."""
import argparse

from uav_marl.methods.registry import register

if __name__ == "__main__":  # a plugin (UAV_MARL_PLUGINS=fpi): as a script it only answers --help
    argparse.ArgumentParser(description="Plugin: the fitted-critic policy improvement pilot's policies as a method "
                                        "of their own.").parse_args()

register("pilot-fpi", variant_of="mappo-dagger-aco",
         description="pilot: mappo-dagger-aco after one soft policy improvement on a critic fitted on branched worlds")
# The same critic and step at w 0.45 instead of 0.6: chosen after the held-out look at w 0.6, on the
# three seeds' validation episodes (the w where the pooled observation change is 0), and tested on
# fresh seeds (60000 + k) beside it (README "A critic of each UAV's own action").
register("pilot-fpi-w045", variant_of="mappo-dagger-aco",
         description="pilot: pilot-fpi with the exploration gain weighted 0.45 instead of 0.6")
# The same step with a critic that also reads the obs_summary channels (block means of the UAV's
# whole P and E / t maps): the merged policy observes them, its first half reading only the window
# (README "What the critic needs to see, and a critic that reads the whole map"). w 0.6, tau 0.2 as
# pilot-fpi.
register("pilot-fpi-summary", variant_of="mappo-dagger-aco", overrides={"obs_summary": True},
         description="pilot: pilot-fpi with a critic that also reads the obs_summary channels")
