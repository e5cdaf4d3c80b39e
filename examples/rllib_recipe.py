"""RLlib: the environment through ``ParallelPettingZooEnv``, one masked PPO policy shared by the
UAVs (``multi_agent(policies={"shared"})``), trained on the new API stack for a few iterations.

What the client needs:

- ``channels_last=True``: RLlib's CNN encoder (``conv_filters``) takes images as ``(H, W, C)``; on
  the default ``(3, 7, 7)`` window it reads the y axis as the channels.
- ``mask_in_observation=True``: RLlib's masking module (``ActionMaskingTorchRLModule``, shipped in
  ``ray.rllib.examples``) wants a Dict observation holding the mask. It reads the keys
  ``"action_mask"`` and ``"observations"`` (plural), so the small wrapper below renames this env's
  ``"observation"`` key; the mask in ``infos`` is not used by RLlib. (In Ray 2.61 that module
  still derives from the deprecated ``PPOTorchRLModule`` and logs a DeprecationWarning.)
- ``ParallelPettingZooEnv.render()`` calls ``render(self.render_mode)``, but PettingZoo's
  ``render()`` takes no argument (TypeError); the wrapper's ``render()`` calls it without one.

Prints the mean reward per UAV step of each iteration's episodes and the number of off-grid
(masked) actions the policy chose in its rollouts (counted from the sampled episodes in an
``on_sample_end`` callback), which must be 0.

    pip install "ray[rllib]==2.61.0"
    python examples/rllib_recipe.py --iterations 5
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import ray
import torch
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.rllib.examples.rl_modules.classes.action_masking_rlm import ActionMaskingTorchRLModule
from ray.tune.registry import register_env

from uav_marl.envs import uav_search_track_v0


class UavEnv(ParallelPettingZooEnv):
    """``ParallelPettingZooEnv`` with the observation key RLlib's masking module reads
    (``"observations"``) and a ``render()`` that PettingZoo accepts."""

    def __init__(self, par_env):
        super().__init__(par_env)
        self.render_mode = par_env.render_mode
        self.observation_space = gym.spaces.Dict(
            {aid: gym.spaces.Dict({"observations": space["observation"], "action_mask": space["action_mask"]})
             for aid, space in self.observation_space.items()})

    @staticmethod
    def _rename(obs: dict) -> dict:
        return {aid: {"observations": o["observation"], "action_mask": o["action_mask"]} for aid, o in obs.items()}

    def reset(self, *, seed=None, options=None):
        obs, infos = super().reset(seed=seed, options=options)
        return self._rename(obs), infos

    def step(self, action_dict):
        obs, rewards, terminateds, truncateds, infos = super().step(action_dict)
        return self._rename(obs), rewards, terminateds, truncateds, infos

    def render(self):
        return self.par_env.render()


class CountOffGrid(RLlibCallback):
    """Counts, in every sampled episode chunk, the actions whose mask entry (in the observation the
    action was chosen on) is 0."""

    def on_sample_end(self, *, env_runner=None, metrics_logger=None, samples=None, **kwargs):
        off_grid = chosen = 0
        for episode in samples:
            for agent_episode in episode.agent_episodes.values():
                n = len(agent_episode)
                if n == 0:
                    continue
                masks = agent_episode.get_observations(slice(0, n))["action_mask"]
                actions = np.asarray(agent_episode.get_actions(slice(0, n)))
                off_grid += int((np.asarray(masks)[np.arange(n), actions] == 0).sum())
                chosen += n
        metrics_logger.log_value("off_grid_actions", off_grid, reduce="sum")
        metrics_logger.log_value("actions_chosen", chosen, reduce="sum")


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=5)
    p.add_argument("--frames", type=int, default=500, help="environment steps (all UAVs moving) per iteration")
    p.add_argument("--max-steps", type=int, default=50, help="episode length")
    args = p.parse_args(argv)
    torch.set_num_threads(1)

    def make_env(_config=None):
        return UavEnv(uav_search_track_v0.parallel_env("train", max_steps=args.max_steps, channels_last=True,
                                                       mask_in_observation=True))

    probe = make_env()
    n_uavs = len(probe.possible_agents)
    probe.render()  # render_mode None: returns None, but must not raise
    probe.close()
    register_env("uav_search_track_v0", make_env)

    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, configure_logging=False)
    config = (
        PPOConfig()
        .environment("uav_search_track_v0")
        .framework("torch")
        .env_runners(num_env_runners=0, num_envs_per_env_runner=1, rollout_fragment_length="auto")
        .learners(num_learners=0)
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, episode, **kw: "shared")
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={"shared": RLModuleSpec(
            module_class=ActionMaskingTorchRLModule,
            model_config={"conv_filters": [[16, [3, 3], 1], [32, [3, 3], 1]],
                          "head_fcnet_hiddens": [64], "vf_share_layers": False})}))
        .training(train_batch_size_per_learner=args.frames, minibatch_size=min(250, args.frames), num_epochs=4, lr=3e-4,
                  entropy_coeff=0.01)
        .callbacks(CountOffGrid)
        # episode_return_mean over this iteration's episodes only (default: the last 100)
        .reporting(metrics_num_episodes_for_smoothing=max(1, args.frames // args.max_steps))
        .debugging(seed=0)
    )
    algo = config.build_algo()
    history, off_grid, chosen = [], 0, 0
    for k in range(args.iterations):
        result = algo.train()
        runners = result["env_runners"]
        off_grid += int(runners.get("off_grid_actions", 0))
        chosen += int(runners.get("actions_chosen", 0))
        # episode_return_mean sums the UAVs' rewards over an episode
        reward = float(runners.get("episode_return_mean", float("nan"))) / (n_uavs * args.max_steps)
        history.append(reward)
        print(f"iteration {k + 1}: mean reward per UAV step {reward:.3f}, "
              f"off-grid actions so far {off_grid} of {chosen} chosen")
    algo.stop()
    ray.shutdown()
    print(f"rllib recipe done: {len(history)} iterations, off-grid actions chosen: {off_grid}")
    return {"rewards": history, "off_grid": off_grid}


if __name__ == "__main__":
    main()
