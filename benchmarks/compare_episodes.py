"""Two episodes CSVs (``uav-marl evaluate`` / ``benchmark``) compared row by row on the episode key:
the maximum absolute difference of every metric, overall and per method (a regeneration check).

    python benchmarks/compare_episodes.py results/benchmark/episodes.csv runs/regenerated/episodes.csv
"""

import sys

import numpy as np
import pandas as pd

KEY = ["method", "params", "run", "action_mode", "scenario", "width", "height", "n_uavs", "n_targets", "seed"]
SKIP = ("wall_seconds", "sensing_radius", "comm_radius")


def main(old_path: str, new_path: str) -> float:
    old, new = pd.read_csv(old_path), pd.read_csv(new_path)
    metrics = [c for c in old.columns if c not in KEY and c not in SKIP and old[c].dtype.kind in "fi"]
    m = old.merge(new, on=KEY, suffixes=("_old", "_new"))
    print(f"old rows {len(old)}, new rows {len(new)}, matched {len(m)}")
    worst = 0.0
    for c in metrics:
        d = float(np.nanmax(np.abs(m[c + "_old"] - m[c + "_new"]))) if len(m) else float("nan")
        same_nans = bool((m[c + "_old"].isna() == m[c + "_new"].isna()).all())
        worst = max(worst, d)
        print(f"  {c:28s} max |diff| {d:.3g}  nan pattern equal {same_nans}")
    for method, g in m.groupby("method"):
        d = max(float(np.nanmax(np.abs(g[c + "_old"] - g[c + "_new"]))) for c in metrics)
        print(f"  {method:12s} rows {len(g):4d} max diff over metrics {d:.3g}")
    print("MAX DIFF", worst)
    return worst


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
