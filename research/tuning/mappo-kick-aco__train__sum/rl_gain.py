"""What the fine-tuning added in each trial: the periodic evaluation (100 episodes on seeds 20000 + k,
`spread`) at 0 environment steps (the clone) against the last one, on the same episodes. Copies each
finished trial's learning curve from runs/ (not committed) into curves/ first, then reads curves/ only
(all in the study's data folder ``results/tuning/mappo-kick-aco__train__sum``, from any working directory).

    python research/tuning/mappo-kick-aco__train__sum/rl_gain.py    # writes rl_gain.csv
"""

import argparse
import shutil
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[3]  # the repository
HERE = ROOT / "results" / "tuning" / "mappo-kick-aco__train__sum"  # the study's data


def main() -> None:
    argparse.ArgumentParser(description="What the fine-tuning added in each trial: the periodic evaluation at 0 "
                                        "environment steps (the clone) against the last one, on the same "
                                        "episodes.").parse_args()
    trials = pd.read_csv(HERE / "trials.csv")
    finished = set(trials.number[trials.state.isin(["COMPLETE", "PRUNED"])])
    (HERE / "curves").mkdir(exist_ok=True)
    for curve in sorted((HERE / "runs").glob("trial_*/*/learning_curve.csv")):
        if int(curve.parent.parent.name.split("_")[1]) in finished:
            shutil.copyfile(curve, HERE / "curves" / f"{curve.parent.parent.name}.csv")
    rows = []
    for path in sorted((HERE / "curves").glob("trial_*.csv")):
        number = int(path.stem.split("_")[1])
        if number not in finished:
            continue
        d = pd.read_csv(path)
        d = d[d.source == "eval"].sort_values("env_steps")
        d["sum"] = d.observation_rate + d.exploration_rate
        first, last = d.iloc[0], d.iloc[-1]
        state = trials.loc[trials.number == number, "state"].iloc[0]
        rows.append({"trial": number, "state": state,
                     "last_env_steps": int(last.env_steps), "clone_observation": first.observation_rate,
                     "clone_exploration": first.exploration_rate, "last_observation": last.observation_rate,
                     "last_exploration": last.exploration_rate, "sum_gain": last["sum"] - first["sum"]})
    out = pd.DataFrame(rows)
    out.to_csv(HERE / "rl_gain.csv", index=False, float_format="%.4f")
    print(out.to_string(index=False, float_format=lambda v: f"{v:.4f}"))


if __name__ == "__main__":
    main()
