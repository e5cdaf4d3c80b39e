"""The held-out (or any) episodes CSV of this pilot as a table: per method and action mode the two
rates with the two-stage bootstrap interval (``uav_marl.bench.stats.summarize``: runs, then episodes), and
each ``pilot-fpi*`` (and ``mappo-fpi-aco``) run paired with the ``mappo-dagger-aco`` run it started
from on the same seeds,
and each learned method paired with A-CMOMMT and ACO by episode seed.

In the pilot's data folder ``results/kickstart/pilots/fitted_critic``, as ``evaluate*.sh`` run it (``$HERE``
is this script's folder, ``research/kickstart/pilots/fitted_critic``):

    python "$HERE/summary.py" heldout/episodes.csv > heldout/summary.txt   (also writes heldout/summary.csv)

Several CSVs (seed sets that do not overlap) are read as one: the methods in every one of them,
their episodes pooled, the summary CSV written to ``--out DIR``:

    python "$HERE/summary.py" --out pooled heldout/episodes.csv fresh/episodes.csv confirm/episodes.csv \\
        > pooled/summary.txt
"""
import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from uav_marl.bench.stats import summarize, write_summary

RATES = ["observation_rate", "exploration_rate"]
HEURISTICS = ("acmommt", "aco", "greedy", "lawnmower", "random")


def paired(d) -> str:
    return ", ".join(f"{m[:3]} {d[m].mean():+.4f} +- {d[m].std(ddof=1) / np.sqrt(len(d)):.4f}" for m in RATES)


def main() -> None:
    ap = argparse.ArgumentParser(description="The held-out (or any) episodes CSV of this pilot as a table.")
    ap.add_argument("csv", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, help="where summary.csv goes (default: beside the first CSV)")
    a = ap.parse_args()
    frames = [pd.read_csv(path) for path in a.csv]
    common = set.intersection(*(set(f.method) for f in frames))
    df = pd.concat([f[f.method.isin(common)] for f in frames], ignore_index=True)
    if df.duplicated(["method", "run", "action_mode", "seed"]).any():
        sys.exit("the CSVs share episodes (method, run, mode and seed): pool seed sets that do not overlap")
    out = a.out or a.csv[0].parent
    out.mkdir(parents=True, exist_ok=True)
    write_summary(df, out / "summary.csv")
    s = summarize(df, RATES)
    print("| method | mode | episodes | runs | observation rate | exploration rate |")
    print("|---|---|---|---|---|---|")
    for _, r in s.sort_values("observation_rate_mean", ascending=False).iterrows():
        cells = [f"{r[f'{m}_mean']:.3f} [{r[f'{m}_ci_low']:.3f}, {r[f'{m}_ci_high']:.3f}]" for m in RATES]
        print(f"| {r['method']} | {r['action_mode']} | {r['episodes']} | {r['runs']} | {cells[0]} | {cells[1]} |")
    print()
    for method in sorted(m for m in df.method.unique() if m.startswith("pilot-fpi") or m == "mappo-fpi-aco"):
        print(f"{method} minus the mappo-dagger-aco run it started from, same seeds (mean +- standard error):")
        for mode in ("sample", "spread"):
            mine = df[(df.method == method) & (df.action_mode == mode)]
            base = df[(df.method == "mappo-dagger-aco") & (df.action_mode == mode)]
            pooled = []
            for run, g in mine.groupby("run"):
                name = str(run).split("@")[0]  # seed_K (the file), @ the weights' hash
                b = base[base.run.astype(str).str.split("@").str[0] == name].set_index("seed")[RATES]
                d = (g.set_index("seed")[RATES] - b).dropna()
                pooled.append(d)
                print(f"  {mode} {run}: {paired(d)} ({len(d)} episodes)")
            if pooled:
                print(f"  {mode} pooled: {paired(pd.concat(pooled))}")
    heuristics = [h for h in ("acmommt", "aco") if h in set(df.method)]
    if heuristics:
        print()
        print("each learned method minus each heuristic, paired by episode seed (the training seeds' runs averaged "
              "per episode; mean +- standard error):")
        for (method, mode), g in df[~df.method.isin(HEURISTICS)].groupby(["method", "action_mode"]):
            mine = g.groupby("seed")[RATES].mean()
            cells = []
            for h in heuristics:
                d = (mine - df[df.method == h].set_index("seed")[RATES]).dropna()
                cells.append(f"minus {h}: {paired(d)} ({len(d)})")
            print(f"  {method} {mode}: " + "; ".join(cells))


if __name__ == "__main__":
    main()
