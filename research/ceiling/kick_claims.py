"""Pilot: ``mappo-dagger-kick-planner-claims``'s PPO from a DAgger run, with the exploration paid at
another weight.

    python research/ceiling/kick_claims.py --init-from RUN --w-explore 300 --out OUT [--seed 0]

RUN is a finished ``mappo-dagger-planner-claims`` run folder (``uav-marl train --algo
mappo-dagger-planner-claims --seed 0``, about 40 minutes on one core). The PPO is the registered
method's (``results/ceiling/pilots/kick-claims/pilot_params.json``: the critic refitted for 2x10^4 steps
with the actor frozen, no DAgger phase, the distillation to ``planner-filter`` falling from 1 to its
floor of 0.5 at 10^5 steps), for ``--timesteps`` env steps; only ``w_explore`` (a ``ScenarioConfig``
field, which ``uav-marl train`` takes from the registry) differs. The registered weight, 100, traded
exploration for observation (``results/ceiling/README.md``); this asks where the trade turns, and
(``--distill-floor``) whether the distillation's relaxing is what lets it happen.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from uav_marl.learn.runs import RunSpec
from uav_marl.learn.train import train

METHOD = "mappo-dagger-kick-planner-claims"
PILOT_PARAMS = Path(__file__).resolve().parents[2] / "results/ceiling/pilots/kick-claims/pilot_params.json"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--init-from", required=True, help="a finished mappo-dagger-planner-claims run folder")
    parser.add_argument("--w-explore", type=float, required=True, help="the exploration reward's weight")
    parser.add_argument("--out", required=True, help="folder of run folders")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timesteps", type=int, default=200_000)
    parser.add_argument("--distill-floor", type=float, default=None,
                        help="the distillation weight's floor (default: the registered 0.5; 1 keeps it at 1)")
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args()
    if not args.w_explore >= 0:
        parser.error(f"--w-explore must be >= 0, got {args.w_explore}")
    params = json.loads(PILOT_PARAMS.read_text())[METHOD]
    out = Path(args.out) / f"w_explore_{args.w_explore:g}"
    if args.distill_floor is not None:
        params["distill_floor"] = args.distill_floor
        out = out.with_name(f"{out.name}_floor_{args.distill_floor:g}")
    spec = RunSpec(METHOD, "train", seed=args.seed, timesteps=args.timesteps, out=str(out), params=params,
                   overrides={"w_explore": args.w_explore}, init_from=args.init_from)
    train(spec, command_line=shlex.join([sys.executable, *sys.argv]), resume=args.resume)


if __name__ == "__main__":
    main()
