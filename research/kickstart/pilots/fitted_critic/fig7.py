"""Fig. 7's twelve points for ``pilot-fpi`` against the heuristics and its start, on the same seeds
(``40000 + k``): this pilot's ``fig7/episodes.csv.gz`` with the kickstart benchmark's rows of the
heuristics and of ``mappo-dagger-aco`` (``../../fig7/episodes.csv``; every method there is
deterministic per seed, so the rows are what a joint run writes), both read relative to the pilot's
data folder ``results/kickstart/pilots/fitted_critic`` whatever the working directory:
``python research/kickstart/pilots/fitted_critic/fig7.py > results/kickstart/pilots/fitted_critic/fig7/points.txt``"""
import argparse
from pathlib import Path

import pandas as pd

from uav_marl.bench.stats import summarize
from uav_marl.experiments.report import against_heuristics

ROOT = Path(__file__).resolve().parents[4]  # the repository
HERE = ROOT / "results" / "kickstart" / "pilots" / "fitted_critic"  # the pilot's data
RATES = ["observation_rate", "exploration_rate"]


def main() -> None:
    argparse.ArgumentParser(description="Fig. 7's twelve points for pilot-fpi against the heuristics and its start, "
                                        "on the same seeds (40000 + k).").parse_args()
    mine = pd.read_csv(HERE / "fig7" / "episodes.csv.gz")
    theirs = pd.read_csv(HERE.parents[1] / "fig7" / "episodes.csv")
    theirs = theirs[theirs.method.isin(["acmommt", "aco", "greedy", "lawnmower", "random", "mappo-dagger-aco"])]
    summary = summarize(pd.concat([mine, theirs]), RATES)
    header = ["method", "obs >= A-CMOMMT", "expl >= A-CMOMMT", "obs >= ACO", "expl >= ACO", "both rates >= both",
              "dominated by (points)"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for row in against_heuristics(summary):
        print("| " + " | ".join(map(str, row)) + " |")
    print()
    table = summary.pivot_table(index=["scenario", "n_uavs"], columns=["method", "action_mode"],
                                values=[f"{m}_mean" for m in RATES])
    print(table.round(3).to_string())


if __name__ == "__main__":
    main()
