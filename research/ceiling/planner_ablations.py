"""What the student of planner-filter cannot see: the teacher played with one part of it changed.

``python research/ceiling/planner_ablations.py ABLATION OUT.csv [--fig7] [--episodes N] [--seed S] [--jobs J]``
plays ``planner-filter`` (its tuned settings) on the ceiling's training seeds with one part changed
and appends one row per episode to ``OUT.csv`` (``uav-marl evaluate``'s rows; rerun to resume);
``--fig7``: at Fig. 7's twelve points instead (30 episodes each, as ``experiment ceiling``):

- ``no-claims``: ``plan_moves`` gets an all-false ``shares``: a UAV takes no account of the earlier
  UAVs it is linked with at all (neither their claims nor their cells; the controller leaves them
  out of the UAVs it takes as staying where they are, since their claims replace them);
- ``cells-not-claims``: the earlier linked UAVs are taken as staying where they are, as every other
  UAV a UAV knows of is: their cells now instead of the cells they have just claimed, which is what
  ``obs_order`` shows a student;
- ``no-future``: ``w_future = 0``: each UAV scores its 9 moves by the disc it lands on only, nothing
  beyond a window of radius 4 (the student's 11x11 window holds all of it).

The rows are in ``results/ceiling/pilots/planner-ablations/`` (``results/ceiling/README.md``).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ABLATIONS = ("no-claims", "cells-not-claims", "no-future")


def main() -> int:
    ap = argparse.ArgumentParser(description="planner-filter with one part changed, on the ceiling's seeds")
    ap.add_argument("ablation", choices=ABLATIONS)
    ap.add_argument("out", metavar="OUT.csv", help="episodes CSV (appended; rerun to resume)")
    ap.add_argument("--fig7", action="store_true", help="Fig. 7's twelve points instead of the training scenario")
    ap.add_argument("--episodes", type=int, default=None, help="episodes per setting (default 100; 30 with --fig7)")
    ap.add_argument("--seed", type=int, default=200000, help="first episode seed (the ceiling's training seeds)")
    ap.add_argument("--jobs", type=int, default=1, help="processes for no-future (the others: 1)")
    a = ap.parse_args()

    import baselines.planner as planner
    from uav_marl.cli import main as cli
    from uav_marl.methods.registry import get

    episodes = a.episodes or (30 if a.fig7 else 100)
    settings = ([["--scenario", s, "--uavs", "4", "6", "8", "10"] for s in ("20x20", "30x30", "40x40")] if a.fig7
                else [["--scenario", "train"]])
    argvs = [["evaluate", "--method", "planner-filter", *where, "--episodes", str(episodes), "--seed", str(a.seed),
              "--out", a.out] for where in settings]
    if a.ablation in ("no-claims", "cells-not-claims"):
        plan_moves = planner.plan_moves

        def without_claims(mass, staleness, own_cells, masks, shares, fixed, *rest, **kw):
            if a.ablation == "cells-not-claims":
                fixed = [np.concatenate([np.asarray(f, dtype=np.int64).reshape(-1, 2),
                                         own_cells[:i][shares[i, :i]]]) for i, f in enumerate(fixed)]
            return plan_moves(mass, staleness, own_cells, masks, np.zeros_like(shares), fixed, *rest, **kw)

        planner.plan_moves = without_claims
        return max(cli([*argv, "--jobs", "1"]) for argv in argvs)
    with tempfile.TemporaryDirectory() as tmp:
        params = Path(tmp) / "params.json"
        params.write_text(json.dumps({"planner-filter": {**get("planner-filter").defaults, "w_future": 0.0}}))
        return max(cli([*argv, "--jobs", str(a.jobs), "--params", str(params)]) for argv in argvs)


if __name__ == "__main__":
    sys.exit(main())
