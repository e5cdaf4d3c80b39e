"""Pilot: the three seeds of a registered policy as one team policy (their action probabilities
combined per UAV), against each seed alone, on the same episodes.

    python research/kickstart/pilots/ensemble/ensemble.py --episodes 100 --seed 10000 --out validation.csv

Each member reads its own channels of the observation; ``mean`` averages the probabilities,
``geo`` renormalises their geometric mean (the product of experts). Rows are appended per method
and mode, so a rerun skips what is done. At the end it prints each ensemble minus the mean of its
members on the same episodes (mean +- standard error over episodes). The shipped tables, from the
data folder ``results/kickstart/pilots/ensemble`` (the policies are read from ``results/models``):

    python ../../../../research/kickstart/pilots/ensemble/ensemble.py --method mappo-fpi-aco --out validation.csv \\
        > validation.txt
    python ../../../../research/kickstart/pilots/ensemble/ensemble.py --method mappo-dagger-aco \\
        --out validation_dagger.csv > validation_dagger.txt
"""
import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from uav_marl.common.threads import limit_threads
from uav_marl.policy.predictors import load_policy
from uav_marl.sim.config import get_scenario
from uav_marl.sim.rollout import run_episodes

ROOT = Path(__file__).resolve().parents[4]  # the repository
MODELS = ROOT / "results" / "models"


class Ensemble:
    def __init__(self, members, rule):
        self.members, self.rule = members, rule

    def initial_state(self, rows):
        return None

    def action_probabilities(self, observations, masks, state=None, episode_start=None):
        ps = np.stack([m.action_probabilities(observations[:, :m.channels], masks)[0] for m in self.members])
        if self.rule == "mean":
            p = ps.mean(0)
        else:
            p = np.exp(np.log(np.clip(ps, 1e-12, None)).mean(0)) * (np.asarray(masks) > 0)
        return p / p.sum(1, keepdims=True), None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--method", default="mappo-fpi-aco")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=10000)
    ap.add_argument("--modes", nargs="+", default=["spread", "sample"])
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    limit_threads(1)
    config = get_scenario("train")
    seeds = list(range(a.seed, a.seed + a.episodes))
    members = [load_policy(MODELS / a.method / f"seed_{k}.json") for k in range(3)]
    runs = {f"seed_{k}": m for k, m in enumerate(members)}
    runs |= {"ensemble_mean": Ensemble(members, "mean"), "ensemble_geo": Ensemble(members, "geo")}
    done = pd.read_csv(a.out) if a.out.exists() else pd.DataFrame(columns=["method", "run", "action_mode"])
    for mode in a.modes:
        for run, pred in runs.items():
            if ((done.method == a.method) & (done.run == run) & (done.action_mode == mode)).any():
                continue
            rows = run_episodes(pred, config, seeds, a.method, mode)
            df = pd.DataFrame(rows).assign(method=a.method, run=run, action_mode=mode, seed=seeds)
            df.to_csv(a.out, mode="a", header=not a.out.exists(), index=False)
            print(run, mode, df.observation_rate.mean().round(4), df.exploration_rate.mean().round(4), flush=True)
    paired(pd.read_csv(a.out), a.modes)


def paired(df, modes):
    rates = ["observation_rate", "exploration_rate"]
    for mode in modes:
        x = df[df.action_mode == mode]
        members = x[x.run.str.startswith("seed_")].groupby("seed")[rates].mean()
        for run in ("ensemble_mean", "ensemble_geo"):
            d = (x[x.run == run].set_index("seed")[rates] - members).dropna()
            cells = ", ".join(f"{r[:3]} {d[r].mean():+.4f} +- {d[r].std(ddof=1) / np.sqrt(len(d)):.4f}" for r in rates)
            print(f"{mode} {run} minus its members' mean: {cells} ({len(d)} episodes)")


if __name__ == "__main__":
    main()
