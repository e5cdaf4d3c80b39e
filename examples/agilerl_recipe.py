"""AgileRL: the environment through AgileRL's ``PzDummyVecEnv``, trained with ``IPPO``; the UAVs
(``uav_0 .. uav_4``, one group ``uav``) share one actor and one critic, for a few iterations of
AgileRL's on-policy rollout-then-``learn`` loop.

What the client needs (``MaskFix`` below, a small PettingZoo wrapper):

- AgileRL reads the mask only from ``infos[agent]["action_mask"]`` (``get_action`` asserts there
  is none in the observation, so ``mask_in_observation=True`` is no way round it), but it crashes
  on NumPy masks there: ``if None in group_masks`` compares ``None`` with each array ("truth
  value of an array ... is ambiguous"). Dropping the mask from ``infos`` makes it train, but
  unmasked: the policy then picks off-grid moves. ``MaskFix`` passes the mask as a list of ints
  instead, which AgileRL accepts and applies.
- ``PzDummyVecEnv`` resets an episode that ended inside ``step()`` but returns that step's
  ``infos``, so the first action of every new episode would be masked with the previous
  episode's last mask. ``MaskFix`` starts the next episode itself when one ends, returns its
  masks with the last step, and hands that episode to the vec env's ``reset()``.
- ``normalize_images=False``: the windows are in [0, 1], not 0..255. The default channel-first
  ``(3, 7, 7)`` windows are what AgileRL's CNN takes.
- ``PzDummyVecEnv`` does not take Dict observations (it ``np.asarray``-s them), another reason
  the mask cannot travel in the observation here.
- AgileRL 2.58 imports ``peft`` at start-up without declaring it (it sits in the ``all`` extra):
  ``pip install peft``.

``MaskFix`` also counts the off-grid actions the policy chose (against the mask the policy was
given), in training and in a final evaluation with ``IPPO.test``; the count must be 0. Prints the
mean reward per UAV step of each iteration's rollout.

    pip install agilerl==2.58.0 peft
    python examples/agilerl_recipe.py --iterations 5
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from agilerl.algorithms import IPPO
from agilerl.vector.dummy_vec_env import PzDummyVecEnv
from pettingzoo.utils import BaseParallelWrapper

from uav_marl.envs import uav_search_track_v0


class MaskFix(BaseParallelWrapper):
    """Masks in ``infos`` as lists of ints, the next episode's masks with an episode's last step,
    and a count of the actions chosen where the mask they were chosen under is 0."""

    def __init__(self, env):
        super().__init__(env)
        self.off_grid = self.chosen = 0
        self._masks: dict = {}
        self._next_episode = None

    def _listed(self, infos: dict) -> dict:
        self._masks = {agent: np.asarray(info["action_mask"]) for agent, info in infos.items()}
        return {agent: {**info, "action_mask": info["action_mask"].tolist()} for agent, info in infos.items()}

    def reset(self, seed=None, options=None):
        if self._next_episode is not None and seed is None and options is None:
            obs, infos = self._next_episode
        else:
            obs, infos = self.env.reset(seed=seed, options=options)
        self._next_episode = None
        return obs, self._listed(infos)

    def step(self, actions):
        for agent, action in actions.items():
            self.chosen += 1
            self.off_grid += int(self._masks[agent][int(action)] == 0)
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        if all(terminations[a] or truncations[a] for a in terminations):
            # the vec env resets now and acts on these infos: give it the next episode's masks
            self._next_episode = self.env.reset()
            infos = self._next_episode[1]
        return obs, rewards, terminations, truncations, self._listed(infos)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=5)
    p.add_argument("--frames", type=int, default=500, help="environment steps (all UAVs moving) per iteration")
    p.add_argument("--max-steps", type=int, default=50, help="episode length")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    np.random.seed(0)

    env = MaskFix(uav_search_track_v0.parallel_env("train", max_steps=args.max_steps))
    vec_env = PzDummyVecEnv(env)
    ids = env.possible_agents
    agent = IPPO(
        observation_spaces=[env.observation_space(a) for a in ids],
        action_spaces=[env.action_space(a) for a in ids],
        agent_ids=ids,
        net_config={"encoder_config": {"channel_size": [16, 32], "kernel_size": [3, 3], "stride_size": [1, 1]},
                    "head_config": {"hidden_size": [64]}},
        normalize_images=False, batch_size=250, lr=3e-4, learn_step=args.frames, update_epochs=4,
        gamma=0.99, ent_coef=0.01, device="cpu")
    print(f"IPPO groups: {list(agent.actors.keys())} for agents {ids}")

    obs, info = vec_env.reset(seed=0)
    history = []
    for k in range(args.iterations):
        agent.set_training_mode(True)
        states, actions, log_probs, rewards, dones, values = ({a: [] for a in ids} for _ in range(6))
        done = {a: np.zeros(1) for a in ids}
        total_reward = 0.0
        for _ in range(agent.learn_step):
            action, log_prob, _entropy, value = agent.get_action(obs=obs, infos=info)
            next_obs, reward, termination, truncation, info = vec_env.step(action)
            total_reward += float(sum(np.nansum(r) for r in reward.values()))
            for a in obs:
                states[a].append(obs[a])
                actions[a].append(action[a])
                log_probs[a].append(log_prob[a])
                rewards[a].append(reward[a])
                values[a].append(value[a])
                dones[a].append(done[a])
            done = {a: np.logical_or(termination[a], truncation[a]).astype(float) for a in termination}
            obs = next_obs
        agent.learn((states, actions, log_probs, rewards, dones, values, obs, done))
        reward = total_reward / (agent.learn_step * len(ids))
        history.append(reward)
        print(f"iteration {k + 1}: mean reward per UAV step {reward:.3f}, "
              f"off-grid actions so far {env.off_grid} of {env.chosen} chosen")

    agent.set_training_mode(False)
    before = env.off_grid
    fitness = agent.test(vec_env, max_steps=args.max_steps, loop=2)
    per_step = float(fitness) / (args.max_steps * len(ids))
    print(f"evaluation (IPPO.test, 2 episodes): mean episode return of the team {float(fitness):.2f} "
          f"({per_step:.3f} per UAV step), off-grid actions {env.off_grid - before}")
    print(f"agilerl recipe done: {len(history)} iterations, off-grid actions chosen: {env.off_grid}")
    return {"rewards": history, "eval_fitness": float(fitness), "off_grid": env.off_grid}


if __name__ == "__main__":
    main()
