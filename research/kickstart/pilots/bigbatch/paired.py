"""Paired differences on the same episode seeds: each CSV (``uav-marl evaluate --out``) against
the start policy and the two heuristics, per action mode. ``python paired.py START.csv HEURISTICS.csv
POLICY.csv [POLICY.csv ...]``; prints mean +- standard error of the per-seed difference."""
import argparse
from pathlib import Path

import numpy as np
import pandas as pd

RATES = ["observation_rate", "exploration_rate"]


def by_seed(df):
    return df.set_index("seed")[RATES]


def main() -> None:
    ap = argparse.ArgumentParser(description="Paired differences on the same episode seeds: each CSV (uav-marl "
                                             "evaluate --out) against the start policy and the two heuristics, per "
                                             "action mode.")
    ap.add_argument("start_csv", metavar="START.csv", help="the start policy's episodes (compared as well)")
    ap.add_argument("heuristics_csv", metavar="HEURISTICS.csv", help="the episodes of aco and acmommt")
    ap.add_argument("policies", nargs="*", metavar="POLICY.csv")
    a = ap.parse_args()
    start_csv, heuristics_csv, policies = a.start_csv, a.heuristics_csv, a.policies
    start = pd.read_csv(start_csv)
    heuristics = pd.read_csv(heuristics_csv)
    refs = {f"start {m}": by_seed(start[start.action_mode == m]) for m in ("sample", "spread")}
    refs.update({name: by_seed(heuristics[heuristics.method == name]) for name in ("aco", "acmommt")})
    rows = []
    for path in [start_csv, *policies]:
        df = pd.read_csv(path)
        for mode, group in df.groupby("action_mode"):
            mine = by_seed(group)
            row = {"policy": Path(path).stem, "mode": mode, "episodes": len(mine),
                   **{r: round(mine[r].mean(), 4) for r in RATES}}
            for name, ref in refs.items():
                if name.startswith("start") and not name.endswith(mode):
                    continue
                d = (mine - ref.loc[mine.index]).dropna()
                key = "start" if name.startswith("start") else name
                for r in RATES:
                    row[f"{r[:3]} - {key}"] = f"{d[r].mean():+.4f} +- {d[r].std(ddof=1) / np.sqrt(len(d)):.4f}"
            rows.append(row)
    print(pd.DataFrame(rows).to_string(index=False))


if __name__ == "__main__":
    main()
