"""BenchMARL: the environment as a custom task (a subclass of BenchMARL's ``PettingZooClass`` that
builds it with TorchRL's ``PettingZooWrapper``), trained with MAPPO and BenchMARL's CNN model, one
policy shared by the UAVs (``share_policy_params``), for a few iterations of ``Experiment.run()``.

What the client needs:

- ``channels_last=True``: BenchMARL's ``Cnn`` takes images as ``(H, W, C)``; on the default
  ``(3, 7, 7)`` window it reads 3 as the height and its 3x3 convolutions fail with "negative
  dimension".
- The mask from ``infos`` (the default, ``mask_in_observation=False``): TorchRL's wrapper lifts
  ``infos[agent]["action_mask"]`` into ``("uav", "action_mask")``, where BenchMARL's task finds it
  and MAPPO samples from a ``MaskedCategorical``. With ``mask_in_observation=True`` the window
  would sit one level deeper, at ``("uav", "observation", "observation")``, which BenchMARL's
  PettingZoo task does not look for.
- BenchMARL's ``PettingZooClass`` builds environments from PettingZoo's registry by name, so the
  task overrides ``get_env_fun`` (and ``max_steps``, which it reads from ``max_cycles``).

A callback prints the mean reward per UAV step of each iteration's batch and counts the off-grid
(masked) actions chosen in the collected batches and in the evaluation rollouts, which must be 0.
Experiment files (CSV/JSON) go to a temporary folder.

    pip install benchmarl==1.5.2 torchvision==0.28.0   # unpinned, torchvision moves torch to 2.14.1
    python examples/benchmarl_recipe.py --iterations 5
"""

from __future__ import annotations

import argparse
import tempfile
import warnings

import torch
from benchmarl.algorithms import MappoConfig
from benchmarl.environments.pettingzoo.common import PettingZooClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models import CnnConfig
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

from uav_marl.envs import uav_search_track_v0


class UavTask(PettingZooClass):
    """``uav_search_track_v0`` as a BenchMARL task; ``config`` holds the env's keyword arguments."""

    def get_env_fun(self, num_envs, continuous_actions, seed, device):
        config = dict(self.config)
        return lambda: PettingZooWrapper(
            uav_search_track_v0.parallel_env("train", channels_last=True, **config),
            categorical_actions=True, seed=seed, device=device, return_state=False)

    def supports_continuous_actions(self) -> bool:
        return False

    def supports_discrete_actions(self) -> bool:
        return True

    def has_state(self) -> bool:
        return False

    def has_render(self, env) -> bool:
        return False

    def max_steps(self, env) -> int:
        return self.config["max_steps"]

    @staticmethod
    def env_name() -> str:
        return "uav_marl"


class Progress(Callback):
    """Mean reward per UAV step of each collected batch, and off-grid actions chosen."""

    def __init__(self):
        super().__init__()
        self.rewards: list[float] = []
        self.off_grid = 0
        self.chosen = 0

    def _count(self, data) -> int:
        action, mask = data[("uav", "action")], data[("uav", "action_mask")]
        allowed = mask.gather(-1, action.unsqueeze(-1)).squeeze(-1)
        self.chosen += action.numel()
        return int((~allowed).sum())

    def on_batch_collected(self, batch):
        self.off_grid += self._count(batch)
        reward = float(batch[("next", "uav", "reward")].mean())
        self.rewards.append(reward)
        print(f"iteration {len(self.rewards)}: mean reward per UAV step {reward:.3f}, "
              f"mean episode return {self.experiment.mean_return:.2f}, "
              f"off-grid actions so far {self.off_grid} of {self.chosen} chosen", flush=True)

    def on_evaluation_end(self, rollouts):
        off = sum(self._count(r) for r in rollouts)
        self.off_grid += off
        reward = sum(float(r[("next", "uav", "reward")].mean()) for r in rollouts) / len(rollouts)
        print(f"evaluation ({len(rollouts)} episodes, deterministic): mean reward per UAV step {reward:.3f}, "
              f"off-grid actions {off}", flush=True)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=5)
    p.add_argument("--frames", type=int, default=500, help="environment steps (all UAVs moving) per iteration")
    p.add_argument("--max-steps", type=int, default=50, help="episode length")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")

    task = UavTask(name="UAV_SEARCH_TRACK_V0", config={"max_steps": args.max_steps})
    config = ExperimentConfig.get_from_yaml()
    config.sampling_device = config.train_device = config.buffer_device = "cpu"
    config.share_policy_params = True
    config.lr = 3e-4
    config.max_n_iters = args.iterations
    config.max_n_frames = None  # stop on max_n_iters
    config.on_policy_collected_frames_per_batch = args.frames
    config.on_policy_n_envs_per_worker = 1
    config.on_policy_n_minibatch_iters = 4
    config.on_policy_minibatch_size = min(250, args.frames)
    config.loggers = []
    config.create_json = True  # BenchMARL evaluates only when it has somewhere to log to
    config.evaluation = True
    config.evaluation_interval = args.frames * args.iterations  # at the first and the last iteration
    config.evaluation_episodes = 2
    config.render = False
    config.checkpoint_at_end = False
    config.save_folder = tempfile.mkdtemp(prefix="benchmarl_uav_")

    model = CnnConfig.get_from_yaml()
    model.cnn_num_cells = [16, 32]
    model.mlp_num_cells = [64]
    progress = Progress()
    experiment = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=model,
                            critic_model_config=model, seed=0, config=config, callbacks=[progress])
    experiment.run()
    print(f"benchmarl recipe done: {len(progress.rewards)} iterations, off-grid actions chosen: {progress.off_grid}")
    return {"rewards": progress.rewards, "off_grid": progress.off_grid}


if __name__ == "__main__":
    main()
