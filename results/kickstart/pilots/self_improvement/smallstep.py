"""Pilot: mappo-dagger-kick-aco with a small PPO trust region (clip 0.02, 2 epochs)."""
from uav_marl.registry import register

register("pilot-dagger-kick-smallstep", variant_of="mappo-dagger-kick-aco",
         defaults={"clip_range": 0.02, "n_epochs": 2},
         description="pilot: mappo-dagger-kick-aco with clip 0.02 and 2 PPO epochs")
