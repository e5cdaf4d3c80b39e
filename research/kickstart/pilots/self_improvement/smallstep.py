"""Pilot: mappo-dagger-kick-aco with a small PPO trust region (clip 0.02, 2 epochs)."""
import argparse

from uav_marl.methods.registry import register

if __name__ == "__main__":  # a plugin (UAV_MARL_PLUGINS=smallstep): as a script it only answers --help
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()

register("pilot-dagger-kick-smallstep", variant_of="mappo-dagger-kick-aco",
         defaults={"clip_range": 0.02, "n_epochs": 2},
         description="pilot: mappo-dagger-kick-aco with clip 0.02 and 2 PPO epochs")
