"""TorchRL: the environment through ``PettingZooWrapper``, one masked policy shared by the UAVs,
trained with TorchRL's ``ClipPPOLoss`` for a few iterations (the shape of TorchRL's multi-agent
PPO tutorial).

Needs ``mask_in_observation=True``: the wrapper lifts ``action_mask`` out of the observation dict
into the agent group, where ``MaskedCategorical`` reads it. Prints the mean reward per iteration
and the number of off-grid (masked) actions chosen, which must be 0.

    pip install torchrl==0.15.0 tensordict==0.15.7
    python examples/torchrl_recipe.py --iterations 3
"""

from __future__ import annotations

import argparse

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import check_env_specs
from torchrl.modules import MaskedCategorical, ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from uav_marl.envs import uav_search_track_v0

OBS = ("uav", "observation", "observation")
MASK = ("uav", "action_mask")


def network(outputs: int, window: int) -> nn.Module:
    return nn.Sequential(nn.Flatten(-3), nn.Linear(3 * window * window, 64), nn.Tanh(), nn.Linear(64, outputs))


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--frames", type=int, default=400, help="environment steps per iteration")
    p.add_argument("--max-steps", type=int, default=50, help="episode length")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)

    env = PettingZooWrapper(uav_search_track_v0.parallel_env("train", max_steps=args.max_steps,
                                                             mask_in_observation=True),
                            categorical_actions=True, seed=0)
    check_env_specs(env)
    window = env.observation_spec[OBS].shape[-1]
    logits = TensorDictModule(network(9, window), in_keys=[OBS], out_keys=[("uav", "logits")])
    actor = ProbabilisticActor(logits, in_keys={"logits": ("uav", "logits"), "mask": MASK},
                               out_keys=[("uav", "action")], distribution_class=MaskedCategorical,
                               return_log_prob=True, log_prob_key=("uav", "sample_log_prob"))
    critic = TensorDictModule(network(1, window), in_keys=[OBS], out_keys=[("uav", "state_value")])
    loss = ClipPPOLoss(actor, critic, entropy_coeff=0.01, normalize_advantage=True)
    loss.set_keys(reward=("uav", "reward"), action=("uav", "action"), sample_log_prob=("uav", "sample_log_prob"),
                  value=("uav", "state_value"), done=("uav", "done"), terminated=("uav", "terminated"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    optimizer = torch.optim.Adam(loss.parameters(), lr=3e-4)
    collector = Collector(env, actor, frames_per_batch=args.frames, total_frames=args.frames * args.iterations,
                          auto_register_policy_transforms=False)
    off_grid, history = 0, []
    for k, data in enumerate(collector):
        chosen = data[("uav", "action")]
        allowed = data[MASK].gather(-1, chosen.unsqueeze(-1)).squeeze(-1)
        off_grid += int((~allowed).sum())
        with torch.no_grad():
            loss.value_estimator(data, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        flat = data.reshape(-1)
        for _ in range(4):
            for batch in flat.split(100):
                out = loss(batch)
                total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                optimizer.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optimizer.step()
        collector.update_policy_weights_()
        reward = float(data[("next", "uav", "reward")].mean())
        history.append(reward)
        print(f"iteration {k + 1}: mean reward per UAV step {reward:.3f}, off-grid actions so far {off_grid}")
    collector.shutdown()
    print(f"torchrl recipe done: {len(history)} iterations, off-grid actions chosen: {off_grid}")
    return {"rewards": history, "off_grid": off_grid}


if __name__ == "__main__":
    main()
