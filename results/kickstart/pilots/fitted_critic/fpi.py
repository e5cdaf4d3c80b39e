"""Plugin: the fitted-critic policy improvement pilot's policies as a method of their own
(``UAV_MARL_PLUGINS=fpi`` with this folder on ``PYTHONPATH``; README "A critic fitted on branched
worlds"). The network and the observation are ``mappo-dagger-aco``'s; only the weights differ
(``fitted.py fit`` writes them), so evaluate with ``--model RUN/policy.json``."""
from uav_marl.registry import register

register("pilot-fpi", variant_of="mappo-dagger-aco",
         description="pilot: mappo-dagger-aco after one soft policy improvement on a critic fitted on branched worlds")
