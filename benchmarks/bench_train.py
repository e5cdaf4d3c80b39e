"""Training speed: agent steps per second of each algorithm, and the suite's overhead over plain SB3.

    python benchmarks/bench_train.py [--agent-steps 40000] [--threads 1]

Each algorithm trains on the training scenario (20x20, 5 UAVs, 7 targets) with the default
``TrainParams`` (16 copies x 5 agents = 80 slots) for ``--agent-steps`` agent transitions, rollouts
and updates included. "plain SB3 PPO" is the IPPO configuration without this suite's pieces:
SuperSuit's own ``SB3VecEnvWrapper`` instead of ``UavVecEnv`` and SB3's ``MultiInputActorCriticPolicy``
(same ``WindowCNN`` extractor and widths) instead of the masked policy; the ratio of the two
throughputs is the cost of the adapter and the masking. Each configuration runs ``--repeats`` times
interleaved; the best run counts.
"""

from __future__ import annotations

import argparse
import platform
import time

import torch

from uav_marl import get_scenario
from uav_marl.common.threads import limit_threads
from uav_marl.learn.train import TrainParams, build_model, make_training_env
from uav_marl.methods import registry

ALGORITHMS = registry.names("learned", variants=False)


def plain_sb3_ppo(config, params: TrainParams):
    import supersuit as ss
    from stable_baselines3 import PPO
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy
    from stable_baselines3.common.vec_env import VecNormalize

    from uav_marl.envs.vec_env import TrainingEnv
    from uav_marl.policy.networks import policy_kwargs as masked_kwargs

    markov = ss.pettingzoo_env_to_vec_env_v1(TrainingEnv(config))
    venv = ss.concat_vec_envs_v1(markov, params.n_envs, num_cpus=0, base_class="stable_baselines3")
    venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=params.gamma)
    return PPO(MultiInputActorCriticPolicy, venv, policy_kwargs=masked_kwargs(params),
               learning_rate=params.learning_rate,
               n_steps=params.n_steps, batch_size=params.batch_size, n_epochs=params.n_epochs, gamma=params.gamma,
               gae_lambda=params.gae_lambda, clip_range=params.clip_range, clip_range_vf=params.clip_range_vf,
               ent_coef=params.ent_coef, vf_coef=params.vf_coef, max_grad_norm=params.max_grad_norm, device="cpu")


def timed(model, agent_steps: int) -> float:
    rollout = model.n_steps * model.n_envs
    model.learn(rollout)  # warm-up: one rollout and update
    start = time.perf_counter()
    model.learn(agent_steps, reset_num_timesteps=False)
    return agent_steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agent-steps", type=int, default=40_000)
    parser.add_argument("--threads", type=int, default=1, help="torch and BLAS threads; 0 = leave the "
                        "libraries' defaults (what uav-marl train did before thread discipline)")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--algos", nargs="+", default=list(ALGORITHMS))
    args = parser.parse_args()
    if args.threads > 0:
        limit_threads(args.threads)
    config = get_scenario("train")
    params = TrainParams()
    print(f"python {platform.python_version()}, torch {torch.__version__}, {torch.get_num_threads()} torch thread(s), "
          f"{platform.machine()}")
    print(f"training scenario, {params.n_envs} copies x {config.n_uavs} agents, n_steps {params.n_steps}, "
          f"batch {params.batch_size}, epochs {params.n_epochs}; {args.agent_steps} agent steps per run\n")
    results: dict[str, list[float]] = {}
    makers = {a: (lambda a=a: build_model(a, make_training_env(config, a, params), params, seed=0)) for a in args.algos}
    if "ippo" in args.algos:
        makers["plain SB3 PPO (ippo config)"] = lambda: plain_sb3_ppo(config, params)
    for _ in range(args.repeats):
        for name, make in makers.items():
            results.setdefault(name, []).append(timed(make(), args.agent_steps))
    for name, rates in results.items():
        best = max(rates)
        print(f"{name:<30s} {best:8,.0f} agent steps/s  ({best / config.n_uavs:6,.0f} env steps/s)")
    if "ippo" in results:
        ours, plain = max(results["ippo"]), max(results["plain SB3 PPO (ippo config)"])
        print(f"\nadapter + masked policy cost over plain SB3 PPO: {100 * (plain / ours - 1):+.1f}% time")
    budget = 100_000 * config.n_uavs
    total = sum(5 * budget / max(results[a]) for a in args.algos if a in results)
    print(f"Fig. 4 budget (5 seeds x 1e5 env steps each of {', '.join(a for a in args.algos)}): "
          f"{total / 3600:.2f} h on one core, ~{total / 7200:.2f} h with 2 jobs (training only)")


if __name__ == "__main__":
    main()
