"""The ``uav-marl`` command line.

Every bad input ends with one line ``uav-marl: error: ...`` naming what is accepted, and exit
status 2, before anything is written.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence


from uav_marl.errors import UsageError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse's default prints the usage too)
        self.exit(2, f"{self.prog}: error: {message}\n")


def _add_render(sub) -> None:
    p = sub.add_parser("render", help="write an episode as an animated GIF (paper Fig. 5 style)")
    p.add_argument("--policy", default="random", help="controller name (default: random)")
    p.add_argument("--scenario", default="train")
    p.add_argument("--uavs", type=int, default=None, help="UAV count (default: the scenario's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=None, help="frames to render (default: a whole episode)")
    p.add_argument("--agent", default=None, help="render one UAV's maps, e.g. uav_0 (default: team view)")
    p.add_argument("--fps", type=int, default=5)
    p.add_argument("--out", default="episode.gif")
    p.set_defaults(func=_render)


def _render(args) -> None:
    from tqdm import tqdm

    import uav_marl
    from uav_marl.evaluation import make_predictor
    from uav_marl.render import save_gif

    config = _scenario(args.scenario, args.uavs)
    predictor = make_predictor(args.policy)
    env = uav_marl.parallel_env(config, render_mode="rgb_array", render_agent=args.agent)
    env.reset(seed=args.seed)
    predictor.reset(config, seed=args.seed)
    steps = config.max_steps if args.steps is None else min(args.steps, config.max_steps)
    frames = [env.render()]
    state = None
    for _ in tqdm(range(steps), desc=f"render {args.policy}", unit="step"):
        actions, state = predictor.predict(env.knowledge(), state=state, deterministic=True)
        env.step(dict(zip(env.agents, actions.tolist())))
        frames.append(env.render())
    path = save_gif(frames, args.out, fps=args.fps)
    env.close()
    m = env.metrics()
    print(f"wrote {path} ({len(frames)} frames): observation rate {m['observation_rate']:.3f}, "
          f"exploration rate {m['exploration_rate']:.3f}")


def _scenario(name: str, n_uavs: int | None):
    from uav_marl.config import SCENARIOS, get_scenario

    if name not in SCENARIOS:
        raise UsageError(f"unknown scenario {name!r}; choose from {', '.join(SCENARIOS)}")
    if n_uavs is not None and n_uavs < 1:
        raise UsageError(f"--uavs must be >= 1, got {n_uavs}")
    return get_scenario(name, n_uavs)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="uav-marl", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_render(sub)
    from uav_marl import evaluation, experiments, learning

    evaluation.add_commands(sub)
    learning.add_commands(sub)
    experiments.add_commands(sub)
    from tuning.study import add_commands as add_tune

    add_tune(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except UsageError as exc:
        print(f"uav-marl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("uav-marl: interrupted; rows written so far are kept, rerun to resume", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
