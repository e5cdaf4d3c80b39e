"""Pilot: PPO with large rollouts from the DAgger policy (``results/kickstart/README.md``, "Large-batch PPO").

The advantage's action-dependent part is 0.08 of its spread at ``mappo-dagger-aco`` (``../advantage_snr``),
about 1.5 standard errors per rollout of 800 environment steps: here one rollout is 32,000 (64 world
copies x 500 steps, 160,000 agent transitions; about 10 standard errors), with few, large minibatches.
Started from the shipped ``mappo-dagger-aco`` seed 0 (``--init-from``), on ``mappo-dagger-kick-aco``'s
training reward (exploration paid ten times), the critic refitted for two rollouts with the actor
frozen, and a constant distillation weight of 0.3 (one pass per rollout) as the only tie to ACO.
"""
import argparse

from uav_marl.methods.registry import register

if __name__ == "__main__":  # a plugin (UAV_MARL_PLUGINS=bigbatch): as a script it only answers --help
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()

register("pilot-bigbatch", variant_of="mappo-dagger-kick-aco",
         defaults={"n_envs": 64, "n_steps": 500, "batch_size": 16_000, "n_epochs": 4, "learning_rate": 1e-4,
                   "clip_range": 0.1, "critic_warmup": 64_000, "dagger_until": 0, "distill_coef": 0.3,
                   "distill_floor": 0.3, "distill_until": 1, "distill_epochs": 1},
         timesteps=1_024_000, cost=10.0,
         description="pilot: mappo-dagger-kick-aco's reward, PPO with 32,000 environment steps per rollout")
# The same without the distillation: does PPO hold (or raise) the DAgger policy when its rollouts
# are large enough, with nothing tying it to ACO?
register("pilot-bigbatch-nodistill", variant_of="pilot-bigbatch",
         defaults={"distill_coef": 0.0, "distill_floor": 0.0},
         description="pilot: pilot-bigbatch without the distillation to ACO")
# And with a larger step on those rollouts (SB3's clip 0.2, three times the learning rate, ten
# epochs): is there an improvement of the training return in the direction PPO finds?
register("pilot-bigbatch-bigstep", variant_of="pilot-bigbatch-nodistill",
         defaults={"learning_rate": 3e-4, "n_epochs": 10, "clip_range": 0.2},
         timesteps=640_000, cost=6.0,
         description="pilot: pilot-bigbatch-nodistill with learning rate 3e-4, 10 epochs, clip 0.2")
# Does the drift follow the reward's price? At w_explore 10 the training reward values one unit of
# observation far above one of exploration, and both runs above trade exploration for observation;
# with exploration paid three times more, the same PPO should drift the other way if it follows
# the reward at all.
register("pilot-bigbatch-explore30", variant_of="pilot-bigbatch-nodistill", overrides={"w_explore": 30.0},
         description="pilot: pilot-bigbatch-nodistill on a reward paying exploration 30 times")
