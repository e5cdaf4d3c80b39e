"""The mean effect over the rollouts of rollouts.jsonl, with its standard error."""
import argparse
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[4]  # the repository
HERE = ROOT / "results" / "kickstart" / "pilots" / "advantage_snr"  # the pilot's data


def main() -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    rows = [json.loads(line) for line in (HERE / "rollouts.jsonl").read_text().splitlines()]
    print(f"{len(rows)} rollouts of {rows[0]['n']} agent steps")
    for key in ("frac_argmax", "frac_teacher", "adv_std"):
        print(f"{key}: {np.mean([r[key] for r in rows]):.4f}")
    diff = np.array([r["adv_argmax"] - r["adv_not_argmax"] for r in rows])
    print(f"advantage, argmax - other actions: {diff.mean():.4f} +- {diff.std(ddof=1) / np.sqrt(len(diff)):.4f}")
    for key in [k for k in rows[0] if k.startswith("effect_")]:
        e = np.array([r[key] for r in rows])
        print(f"{key}: {e.mean():.3f} +- {e.std(ddof=1) / np.sqrt(len(e)):.3f} standard deviations")


if __name__ == "__main__":
    main()
