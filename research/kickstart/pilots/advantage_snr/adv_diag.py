"""How much of PPO's advantage depends on a UAV's own action, at the DAgger policy?

Resumes a copy of a DAgger run (actor frozen, critic fitted for 10^5 steps) for a few rollouts and,
per rollout, compares the GAE advantages of the sampled actions that were the policy's argmax with
the others (and the teacher's label with the others); ``effect_LAMBDA`` is that difference in
standard deviations of the advantage, recomputed at other GAE lambdas (SB3's recursion; ``check``
is 0 where it reproduces the buffer's own advantages). One JSON line per rollout (rollouts.jsonl).

From the repository root (the data is in ``results/kickstart/pilots/advantage_snr``):

    cp -r results/kickstart/runs/train__mappo-dagger-aco__0 /tmp/diag/
    python research/kickstart/pilots/advantage_snr/adv_diag.py /tmp/diag/train__mappo-dagger-aco__0 116000 \\
        | grep '^{' > results/kickstart/pilots/advantage_snr/rollouts.jsonl
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from uav_marl.learn.runs import RunSpec
from uav_marl.learn.train import train


def gae(rewards, values, starts, last_values, dones, gamma, lam):
    """SB3's ``compute_returns_and_advantage`` on ``(T, envs)`` arrays."""
    steps = len(rewards)
    out = np.zeros_like(rewards)
    last = 0.0
    for t in reversed(range(steps)):
        nonterminal = 1.0 - (dones if t == steps - 1 else starts[t + 1])
        next_values = last_values if t == steps - 1 else values[t + 1]
        delta = rewards[t] + gamma * next_values * nonterminal - values[t]
        last = delta + gamma * lam * nonterminal * last
        out[t] = last
    return out


class Diagnosis(BaseCallback):
    def _on_step(self):
        return True

    def _on_rollout_end(self):
        buf = self.model.rollout_buffer
        spaces = self.model.observation_space.spaces
        # the distillation callback ran first: get() has flattened the tensors (env-major), not rewards
        flat = buf.generator_ready
        adv = buf.advantages.reshape(-1)
        act = buf.actions.reshape(-1).astype(int)
        obs = {k: v.reshape(-1, *spaces[k].shape) for k, v in buf.observations.items()}
        teacher = obs["teacher_action"].reshape(-1).astype(int)
        with th.no_grad():
            probs = self.model.policy.get_distribution(self.model.policy.obs_to_tensor(obs)[0]).distribution.probs
        argmax = act == probs.numpy().argmax(1)
        same_teacher = act == teacher
        row = {"steps": int(self.num_timesteps), "n": len(adv), "frac_teacher": float(same_teacher.mean()),
               "frac_argmax": float(argmax.mean()), "adv_teacher": float(adv[same_teacher].mean()),
               "adv_not_teacher": float(adv[~same_teacher].mean()), "adv_argmax": float(adv[argmax].mean()),
               "adv_not_argmax": float(adv[~argmax].mean()), "adv_std": float(adv.std())}
        steps, envs = buf.buffer_size, buf.n_envs
        values = buf.values.reshape(envs, steps).T if flat else buf.values.reshape(steps, envs)
        last_values = self.locals["values"].detach().numpy().reshape(-1)
        dones = np.asarray(self.locals["dones"], dtype=np.float32)
        for lam in (0.0, 0.5, 0.8, self.model.gae_lambda, 1.0):
            a = gae(buf.rewards.reshape(steps, envs), values, buf.episode_starts.reshape(steps, envs), last_values,
                    dones, self.model.gamma, lam)
            a = a.T.reshape(-1) if flat else a.reshape(-1)
            if abs(lam - self.model.gae_lambda) < 1e-9:
                row["check"] = float(np.abs(a - adv).max())
            row[f"effect_{lam}"] = float((a[argmax].mean() - a[~argmax].mean()) / a.std())
        print(json.dumps(row), flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a copy of a DAgger run's folder (resumed in place)")
    ap.add_argument("timesteps", type=int, help="the total environment steps to resume to (RunSpec's timesteps)")
    a = ap.parse_args()
    run = a.run
    meta = json.loads((run / "run.json").read_text())
    spec = RunSpec(meta["algo"], "train", seed=meta["seed"], timesteps=a.timesteps, out=str(run.parent),
                   params=meta["params"], eval_every=meta["eval_every"], checkpoint_every=meta["checkpoint_every"],
                   eval_episodes=meta["eval_episodes"], final_eval_episodes=1)
    train(spec, resume=True, progress=False, threads=1, callbacks=[Diagnosis()])


if __name__ == "__main__":
    main()
