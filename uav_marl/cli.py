"""uav-marl: multi-UAV search and tracking benchmark (Su & Qian 2023) - evaluate, benchmark, train, tune.

Every bad input ends with one line ``uav-marl: error: ...`` naming what is accepted, and exit
status 2, before anything is written.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from uav_marl.common.errors import UsageError


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows a flag's default once: not where the help text already says it, and not ``None``."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.default is None or action.default is False or "default" in text:
            return text
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """One-line errors (exit 2) and defaults shown in every ``--help``."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # one line, exit 2 (argparse's default prints the usage too)
        self.exit(2, f"{self.prog}: error: {message}\n")


def _add_render(sub) -> None:
    from uav_marl.methods import registry
    from uav_marl.sim.config import SCENARIOS
    from uav_marl.sim.rollout import ACTION_MODES

    p = sub.add_parser("render", help="write an episode as an animated GIF (paper Fig. 5 style)",
                       description="Write one episode as an animated GIF: the same episode as the harness's "
                                   "CSV row for that method and seed.",
                       epilog="example: uav-marl render --policy aco --seed 10003 --out episode.gif")
    p.add_argument("--policy", default="random", choices=registry.names(), help="method")
    p.add_argument("--model", default=None, help="learned methods: a policy .json or trusted SB3 .zip")
    p.add_argument("--action-mode", default=None, choices=ACTION_MODES, help="learned methods")
    p.add_argument("--scenario", default="train", choices=list(SCENARIOS), help="scenario name")
    p.add_argument("--uavs", type=int, default=None, help="UAV count (default: the scenario's)")
    p.add_argument("--seed", type=int, default=0, help="first episode seed (episode k uses seed + k)")
    p.add_argument("--steps", type=int, default=None, help="steps to render (default: a whole episode)")
    p.add_argument("--agent", default=None, help="render one UAV's maps, e.g. uav_0 (default: team view)")
    p.add_argument("--fps", type=int, default=5, help="GIF frames per second")
    p.add_argument("--out", default="episode.gif", help="a .gif file")
    p.set_defaults(func=_render)


def _render(args) -> None:
    from tqdm import tqdm

    from uav_marl.bench.harness import EpisodeTask, cached_predictor, default_models
    from uav_marl.sim.render import gif_frame, save_gif
    from uav_marl.sim.rollout import run_episodes

    config = _scenario(args.scenario, args.uavs)
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    if args.fps < 1:
        raise UsageError(f"--fps must be >= 1, got {args.fps}")
    if args.steps is not None and args.steps < 1:
        raise UsageError(f"--steps must be >= 1, got {args.steps}")
    if not str(args.out).lower().endswith(".gif"):
        raise UsageError(f"--out must name a .gif file, got {args.out!r}")
    agents = [f"uav_{i}" for i in range(config.n_uavs)]
    if args.agent is not None and args.agent not in agents:
        raise UsageError(f"--agent must be one of uav_0..uav_{config.n_uavs - 1}, got {args.agent!r}")
    from pathlib import Path

    Path(args.out).parent.mkdir(parents=True, exist_ok=True)  # an unwritable folder fails before rendering
    task = EpisodeTask(args.policy, args.scenario, config.n_uavs, args.seed, model=args.model,
                       action_mode=args.action_mode)
    config = task.config()  # with what a variant observes (its eval_overrides)
    predictor = cached_predictor(args.policy, None, args.model)
    steps = config.max_steps if args.steps is None else min(args.steps, config.max_steps)
    frames = []
    bar = tqdm(total=steps + 1, desc=f"render {args.policy}", unit="frame")

    model = Path(args.model).name if args.model else (
        f"{default_models(args.policy)[0].name} (shipped)" if registry_learned(args.policy) else None)
    caption = "   ".join(filter(None, (args.policy, model and f"model {model}", f"seed {args.seed}",
                                     task.mode if task.mode != "native" else None)))

    def grab(_, frame):
        frames.append(gif_frame(frame))  # palette frames: a third of the memory of RGB ones
        bar.update()

    (result,) = run_episodes(predictor, config, [args.seed], method=args.policy, action_mode=task.mode,
                             steps=steps, on_frame=grab, render_agent=args.agent, render_caption=caption)
    bar.close()
    path = save_gif(frames, args.out, fps=args.fps)
    print(f"wrote {path} ({len(frames)} frames): observation rate {result['observation_rate']:.4f}, "
          f"exploration rate {result['exploration_rate']:.4f}, return per UAV {result['mean_uav_return']:.4f}")


def registry_learned(method: str) -> bool:
    from uav_marl.methods import registry

    return registry.get(method).learned


def _scenario(name: str, n_uavs: int | None):
    from uav_marl.sim.config import get_scenario

    if n_uavs is not None and n_uavs < 1:
        raise UsageError(f"--uavs must be >= 1, got {n_uavs}")
    return get_scenario(name, n_uavs)


def build_parser() -> argparse.ArgumentParser:
    import uav_marl

    parser = _Parser(prog="uav-marl", description=__doc__.splitlines()[0].split(": ", 1)[1],
                     epilog="example: uav-marl benchmark --quick    (then: uav-marl COMMAND --help)")
    parser.add_argument("--version", action="version", version=f"uav-marl {uav_marl.__version__}")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")
    _add_render(sub)
    from uav_marl.bench import commands as evaluation
    from uav_marl.experiments import commands as experiments
    from uav_marl.learn import train as learning

    evaluation.add_commands(sub)
    learning.add_commands(sub)
    experiments.add_commands(sub)
    from tuning.study import add_commands as add_tune

    add_tune(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    import warnings

    from uav_marl.common.errors import PluginWarning

    warnings.simplefilter("ignore", PluginWarning)  # said below, once, as one line
    from uav_marl.methods.registry import PLUGIN_ERRORS

    if PLUGIN_ERRORS:  # --help and --version still answer; nothing else runs without its plugins
        words = sys.argv[1:] if argv is None else list(argv)
        asks_help = not words or any(w in ("-h", "--help", "--version") for w in words)
        for message in PLUGIN_ERRORS:
            print(f"uav-marl: {'warning' if asks_help else 'error'}: {message}", file=sys.stderr)
        if not asks_help:
            return 2
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    from uav_marl.common.threads import limit_threads

    limit_threads(getattr(args, "threads", None) or 1)
    try:
        args.func(args)
    except (UsageError, ValueError, TypeError) as exc:  # the library's bad-input errors: one line
        print(f"uav-marl: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # an output folder that cannot be written, a disk that is full
        where = f" {exc.filename}" if exc.filename else ""
        print(f"uav-marl: error: cannot write or read{where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("uav-marl: interrupted; rows written so far are kept, rerun to resume", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
