"""Fig. 7's twelve points for ``pilot-fpi`` against the heuristics and its start, on the same seeds
(``40000 + k``): this pilot's ``fig7/episodes.csv`` with the kickstart benchmark's rows of the
heuristics and of ``mappo-dagger-aco`` (``../../fig7/episodes.csv``; every method there is
deterministic per seed, so the rows are what a joint run writes). ``python fig7.py > fig7/points.txt``"""
import pandas as pd

from uav_marl.report import against_heuristics
from uav_marl.stats import summarize

RATES = ["observation_rate", "exploration_rate"]
mine = pd.read_csv("fig7/episodes.csv")
theirs = pd.read_csv("../../fig7/episodes.csv")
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
