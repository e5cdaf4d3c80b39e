"""What the student of planner-filter cannot see: the teacher played with a part of it taken out.

``python research/ceiling/planner_ablations.py ABLATION OUT.csv [--episodes N] [--seed S] [--jobs J]``
plays ``planner-filter`` (its tuned settings) on the ceiling's training seeds with one part removed
and appends one row per episode to ``OUT.csv`` (``uav-marl evaluate``'s rows; rerun to resume):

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
    ap = argparse.ArgumentParser(description="planner-filter with one part taken out, on the ceiling's seeds")
    ap.add_argument("ablation", choices=ABLATIONS)
    ap.add_argument("out", metavar="OUT.csv", help="episodes CSV (appended; rerun to resume)")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=200000, help="first episode seed (the ceiling's training seeds)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (no-claims: 1, the patch is in-process)")
    a = ap.parse_args()

    import baselines.planner as planner
    from uav_marl.cli import main as cli
    from uav_marl.methods.registry import get

    argv = ["evaluate", "--method", "planner-filter", "--scenario", "train", "--episodes", str(a.episodes),
            "--seed", str(a.seed), "--out", a.out]
    if a.ablation in ("no-claims", "cells-not-claims"):
        plan_moves = planner.plan_moves

        def without_claims(mass, staleness, own_cells, masks, shares, fixed, *rest, **kw):
            if a.ablation == "cells-not-claims":
                fixed = [np.concatenate([np.asarray(f, dtype=np.int64).reshape(-1, 2),
                                         own_cells[:i][shares[i, :i]]]) for i, f in enumerate(fixed)]
            return plan_moves(mass, staleness, own_cells, masks, np.zeros_like(shares), fixed, *rest, **kw)

        planner.plan_moves = without_claims
        return cli([*argv, "--jobs", "1"])
    with tempfile.TemporaryDirectory() as tmp:
        params = Path(tmp) / "params.json"
        params.write_text(json.dumps({"planner-filter": {**get("planner-filter").defaults, "w_future": 0.0}}))
        return cli([*argv, "--jobs", str(a.jobs), "--params", str(params)])


if __name__ == "__main__":
    sys.exit(main())
