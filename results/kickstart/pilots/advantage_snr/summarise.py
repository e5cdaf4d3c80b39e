"""The mean effect over the rollouts of rollouts.jsonl, with its standard error."""
import json
from pathlib import Path

import numpy as np

rows = [json.loads(line) for line in (Path(__file__).parent / "rollouts.jsonl").read_text().splitlines()]
print(f"{len(rows)} rollouts of {rows[0]['n']} agent steps")
for key in ("frac_argmax", "frac_teacher", "adv_std"):
    print(f"{key}: {np.mean([r[key] for r in rows]):.4f}")
diff = np.array([r["adv_argmax"] - r["adv_not_argmax"] for r in rows])
print(f"advantage, argmax - other actions: {diff.mean():.4f} +- {diff.std(ddof=1) / np.sqrt(len(diff)):.4f}")
for key in [k for k in rows[0] if k.startswith("effect_")]:
    e = np.array([r[key] for r in rows])
    print(f"{key}: {e.mean():.3f} +- {e.std(ddof=1) / np.sqrt(len(e)):.3f} standard deviations")
