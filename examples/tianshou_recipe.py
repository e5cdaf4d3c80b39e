"""Tianshou: the environment through ``tianshou.env.PettingZooEnv``, one masked DQN shared by the
UAVs (``MultiAgentOffPolicyAlgorithm`` given the same ``DQN`` for every agent), trained for a few
iterations of collect-then-update.

What the client needs:

- ``PettingZooEnv`` wants the AEC env (it calls ``agent_selection`` and ``last()``), so wrap
  ``uav_search_track_v0.env(...)``, not ``parallel_env(...)`` (a ParallelEnv has no ``last``).
- ``mask_in_observation=True``: Tianshou reads the mask only from ``observation["action_mask"]``;
  it ignores ``infos["action_mask"]`` and would treat every action as legal (all-True mask).
  The DQN policy then masks both its greedy action and its epsilon-greedy exploration.
- Channel-first windows are fine here: the MLP flattens them.
- Tianshou's AEC view steps one UAV at a time: the team's reward vector arrives on the last UAV's
  transition of each round (``parallel_to_aec`` clears it on the others), so sharing one DQN
  across the UAVs is what lets every UAV's policy learn from it.
- Outside Tianshou's ``Trainer``, ``update()`` must run inside ``policy_within_training_step``;
  and ``MultiAgentPolicy`` does not pass that flag on to the agents' policies, so the recipe sets
  it on the shared DQN policy as well (otherwise collection would use ``eps_inference``, i.e.
  never explore; Tianshou's own ``Trainer`` sets it on the multi-agent policy only, too).

Prints the mean reward per UAV step of each iteration's finished episodes and the number of
off-grid (masked) actions the policy chose in its rollouts, which must be 0.

    pip install tianshou==2.1.0
    python examples/tianshou_recipe.py --iterations 5
"""

from __future__ import annotations

import argparse
import logging

import numpy as np
import torch
from tianshou.algorithm import DQN, MultiAgentOffPolicyAlgorithm
from tianshou.algorithm.modelfree.dqn import DiscreteQLearningPolicy
from tianshou.algorithm.optim import AdamOptimizerFactory
from tianshou.data import Collector, VectorReplayBuffer
from tianshou.env import DummyVectorEnv
from tianshou.env.pettingzoo_env import PettingZooEnv
from tianshou.utils.net.common import Net
from tianshou.utils.torch_utils import policy_within_training_step

from uav_marl.envs import uav_search_track_v0


def make_env(max_steps: int) -> PettingZooEnv:
    return PettingZooEnv(uav_search_track_v0.env("train", max_steps=max_steps, mask_in_observation=True))


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=5)
    p.add_argument("--frames", type=int, default=1000, help="AEC steps (one UAV's move each) per iteration")
    p.add_argument("--max-steps", type=int, default=50, help="episode length")
    p.add_argument("--updates", type=int, default=50, help="gradient steps per iteration")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    np.random.seed(0)
    # returns are per-UAV vectors; Tianshou's stats warn that they flatten them (so does this recipe)
    logging.getLogger("tianshou.data.stats").setLevel(logging.ERROR)

    env = make_env(args.max_steps)
    n_uavs = len(env.agents)
    window = env.observation_space["observation"].shape
    net = Net(state_shape=window, action_shape=env.action_space.n, hidden_sizes=[64, 64])
    policy = DiscreteQLearningPolicy(model=net, action_space=env.action_space,
                                     observation_space=env.observation_space["observation"],
                                     eps_training=0.2, eps_inference=0.0)
    dqn = DQN(policy=policy, optim=AdamOptimizerFactory(lr=1e-3), gamma=0.95, target_update_freq=100)
    algorithm = MultiAgentOffPolicyAlgorithm(algorithms=[dqn] * n_uavs, env=env)

    envs = DummyVectorEnv([lambda: make_env(args.max_steps)])
    envs.seed(0)
    buffer = VectorReplayBuffer(args.frames * args.iterations + 1000, buffer_num=1)
    collector = Collector(algorithm, envs, buffer, exploration_noise=True)
    collector.reset()

    history = []
    for k in range(args.iterations):
        # A training step: the flag must be set on the shared DQN policy too, since the multi-agent
        # policy does not pass it on (without it, collection uses eps_inference: no exploration).
        with policy_within_training_step(algorithm.policy), policy_within_training_step(policy):
            stats = collector.collect(n_step=args.frames)  # masked epsilon-greedy (eps_training)
            for _ in range(args.updates):
                algorithm.update(buffer=buffer, sample_size=64)
        data = buffer[:len(buffer)]
        off_grid = int((~data.obs.mask[np.arange(len(data)), data.act]).sum())
        # each finished episode's return is a vector (one entry per UAV)
        returns = np.asarray(stats.returns, dtype=float)
        reward = float(returns.mean() / args.max_steps) if returns.size else float("nan")
        history.append(reward)
        print(f"iteration {k + 1}: {stats.n_collected_episodes} episodes, mean reward per UAV step {reward:.3f}, "
              f"off-grid actions so far {off_grid} of {len(data)} chosen")

    # a greedy evaluation rollout of the trained policy, masked the same way
    eval_buffer = VectorReplayBuffer(args.max_steps * n_uavs + 10, buffer_num=1)
    eval_envs = DummyVectorEnv([lambda: make_env(args.max_steps)])
    eval_envs.seed(1)
    eval_stats = Collector(algorithm, eval_envs, eval_buffer).collect(n_episode=1, reset_before_collect=True)
    data = eval_buffer[:len(eval_buffer)]
    eval_off_grid = int((~data.obs.mask[np.arange(len(data)), data.act]).sum())
    eval_reward = float(np.mean(eval_stats.returns) / args.max_steps)
    print(f"greedy evaluation: mean reward per UAV step {eval_reward:.3f}, off-grid actions {eval_off_grid}")
    off_grid += eval_off_grid
    print(f"tianshou recipe done: {len(history)} iterations, off-grid actions chosen: {off_grid}")
    return {"rewards": history, "eval_reward": eval_reward, "off_grid": off_grid}


if __name__ == "__main__":
    main()
