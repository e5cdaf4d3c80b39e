"""Teacher variants on the validation seeds (10000 + k, 100 episodes, training scenario): does any
parameter set of the two heuristics lie beyond both defaults (A-CMOMMT's observation rate and
ACO's exploration rate on the same seeds)? ``uav-marl evaluate`` writes one row per episode to
episodes.csv (appended: a rerun resumes; the committed rows are episodes.csv.gz, which a rerun resumes
from once gunzipped); summary.csv has the means, standard errors and verdicts
(both in the pilot's data folder ``results/kickstart/pilots/teachers``, from any working directory).

    python research/kickstart/pilots/teachers/run.py
"""

import argparse
import json
import subprocess
import tempfile
from pathlib import Path

import pandas as pd

from uav_marl.bench.harness import params_tag

ROOT = Path(__file__).resolve().parents[4]  # the repository
HERE = ROOT / "results" / "kickstart" / "pilots" / "teachers"  # the pilot's data
VARIANTS = [("acmommt", {}), ("aco", {})]
VARIANTS += [("aco", {"q0": q}) for q in (1.0, 0.8, 0.7)]
VARIANTS += [("aco", {"p_min": p}) for p in (0.5, 0.6, 0.65, 0.75, 0.8, 0.85, 0.9)]
VARIANTS += [("aco", {name: v}) for name, values in (("rho", (0.3, 0.8)), ("rho_regrow", (0.005, 0.05)),
                                                      ("alpha", (0.5, 2.0)), ("beta", (1.0, 4.0)),
                                                      ("info_timescale", (0.3, 3.0)), ("tau_min", (0.1,)))
             for v in values]
VARIANTS += [("acmommt", {"p_min": p}) for p in (0.6, 0.8)]


def main() -> None:
    argparse.ArgumentParser(description="Teacher variants on the validation seeds (10000 + k, 100 episodes, "
                                        "training scenario).").parse_args()
    for method, params in VARIANTS:
        with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
            json.dump({method: params}, f)
        subprocess.run(["uav-marl", "evaluate", "--method", method, "--params", f.name, "--scenario", "train",
                        "--episodes", "100", "--seed", "10000", "--jobs", "1", "--out", str(HERE / "episodes.csv")],
                       check=True, stdout=subprocess.DEVNULL)
    d = pd.read_csv(HERE / "episodes.csv")
    names = {(m, params_tag(p) if p else "default"): json.dumps(p) if p else "default" for m, p in VARIANTS}
    g = d.groupby(["method", "params"])
    s = g[["observation_rate", "exploration_rate"]].agg(["mean", "sem"])
    s.columns = ["observation", "observation_se", "exploration", "exploration_se"]
    s["episodes"] = g.size()
    obs_bar, expl_bar = s.loc[("acmommt", "default"), "observation"], s.loc[("aco", "default"), "exploration"]
    s["beyond_both_defaults"] = (s.observation >= obs_bar) & (s.exploration >= expl_bar)
    s = s.reset_index()
    s["params"] = [names.get((m, p), p) for m, p in zip(s.method, s.params)]
    s = s.sort_values(["method", "observation"], ascending=[True, False])
    s.to_csv(HERE / "summary.csv", index=False, float_format="%.4f")
    print(s.to_string(index=False, float_format=lambda v: f"{v:.4f}"))


if __name__ == "__main__":
    main()
