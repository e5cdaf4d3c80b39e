"""Masking for a library (or a hand-written loop) that has none: the observation carries
``action_mask``, and the policy sets the logits of the masked actions to the lowest float before
the categorical distribution, so they are never sampled and take no probability in the loss.

    logits = logits.masked_fill(mask == 0, torch.finfo(logits.dtype).min)

Here in a minimal parameter-sharing actor-critic (one update per episode, plain PyTorch) on
``action_mask_observation_v0(parallel_env(...))``, which puts the mask in each observation (the
same keys as ``mask_in_observation=True``, and it goes after SuperSuit's wrappers). Prints the mean
reward per iteration and the number of off-grid (masked) actions chosen, which must be 0;
``--no-mask`` drops the one line, and the count is then well above 0.

    python examples/masking_recipe.py --iterations 3
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from torch import nn

from uav_marl import action_mask_observation_v0, parallel_env


def masked_logits(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The masking itself: masked actions get the lowest logit, so probability 0 (to float precision)."""
    return logits.masked_fill(mask == 0, torch.finfo(logits.dtype).min)


class ActorCritic(nn.Module):
    def __init__(self, obs_size: int, n_actions: int):
        super().__init__()
        self.body = nn.Sequential(nn.Flatten(), nn.Linear(obs_size, 64), nn.Tanh())
        self.pi, self.v = nn.Linear(64, n_actions), nn.Linear(64, 1)

    def forward(self, obs: torch.Tensor, mask: torch.Tensor, use_mask: bool = True):
        h = self.body(obs)
        logits = self.pi(h)
        if use_mask:
            logits = masked_logits(logits, mask)
        return torch.distributions.Categorical(logits=logits), self.v(h).squeeze(-1)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=3, help="episodes, one update each")
    p.add_argument("--max-steps", type=int, default=50, help="episode length")
    p.add_argument("--no-mask", action="store_true", help="drop the masking line (the count then rises)")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)

    env = action_mask_observation_v0(parallel_env("train", max_steps=args.max_steps))
    space = env.observation_space(env.possible_agents[0])
    net = ActorCritic(int(np.prod(space["observation"].shape)), env.action_space(env.possible_agents[0]).n)
    optimizer = torch.optim.Adam(net.parameters(), lr=3e-4)
    off_grid, rewards = 0, []
    for it in range(args.iterations):
        obs, _ = env.reset(seed=it)
        log_probs, values, returns = [], [], []
        while env.agents:
            agents = env.agents
            x = torch.as_tensor(np.stack([obs[a]["observation"] for a in agents]))
            mask = torch.as_tensor(np.stack([obs[a]["action_mask"] for a in agents]))
            dist, value = net(x, mask, use_mask=not args.no_mask)
            action = dist.sample()
            off_grid += int((mask.gather(1, action[:, None]) == 0).sum())
            obs, reward, _, _, _ = env.step(dict(zip(agents, action.tolist())))
            log_probs.append(dist.log_prob(action))
            values.append(value)
            returns.append(torch.tensor([reward[a] for a in agents], dtype=torch.float32))
        g, discounted = torch.zeros(len(env.possible_agents)), []
        for r in reversed(returns):  # discounted returns, gamma 0.99
            g = r + 0.99 * g
            discounted.append(g)
        target = torch.stack(discounted[::-1])
        value = torch.stack(values)
        advantage = (target - value).detach()
        loss = -(torch.stack(log_probs) * advantage).mean() + 0.5 * (target - value).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        rewards.append(float(torch.stack(returns).mean()))
        print(f"iteration {it}: mean reward {rewards[-1]:.3f}, off-grid actions so far {off_grid}")
    return {"rewards": rewards, "off_grid": off_grid}


if __name__ == "__main__":
    main()
