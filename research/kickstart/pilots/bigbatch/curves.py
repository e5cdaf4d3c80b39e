"""The pilots' learning curves: training rollouts (sampled) and the periodic evaluation (10 fixed
episodes, seeds 20000 + k) per 64,000 environment steps, and the rollouts' linear trend.
``python curves.py RUN_DIR [RUN_DIR ...]``."""
import argparse
from pathlib import Path

import numpy as np
import pandas as pd

COLUMNS = ["mean_uav_return", "observation_rate", "exploration_rate", "entropy"]


def main() -> None:
    ap = argparse.ArgumentParser(description="The pilots' learning curves: training rollouts (sampled) and the "
                                             "periodic evaluation (10 fixed episodes, seeds 20000 + k) per 64,000 "
                                             "environment steps, and the rollouts' linear trend.")
    ap.add_argument("runs", nargs="*", metavar="RUN_DIR", help="a run's folder (its learning_curve.csv)")
    a = ap.parse_args()
    for run in a.runs:
        curve = pd.read_csv(Path(run) / "learning_curve.csv")
        print(Path(run).name)
        rollouts = curve[curve.source == "rollout"].copy()
        rollouts["bin"] = (rollouts.env_steps - 1) // 64_000 * 64_000
        print(rollouts.groupby("bin")[COLUMNS + ["episodes"]].agg(
            {**{c: "mean" for c in COLUMNS}, "episodes": "sum"}).round(4).to_string())
        # a straight line through the rollouts the actor moved in (past the critic warm-up): its slope per
        # 10^5 environment steps, +- its standard error from the rollout-to-rollout scatter
        moved = rollouts[rollouts.env_steps > 64_000]
        for column in ("mean_uav_return", "observation_rate", "exploration_rate"):
            (slope, _), cov = np.polyfit(moved.env_steps / 1e5, moved[column], 1, cov=True)
            print(f"{column}: {slope:+.4f} +- {np.sqrt(cov[0, 0]):.4f} per 10^5 steps ({len(moved)} rollouts)")
        evals = curve[curve.source.isin(["eval", "teacher"]) & curve.action_mode.isin(["sample", "spread", "native"])]
        print(evals.pivot_table(index="env_steps", columns="action_mode",
                                values=["observation_rate", "exploration_rate"]).round(3).to_string())


if __name__ == "__main__":
    main()
