"""Thread discipline, measured: training agent steps/s with the libraries' default threads (what
``uav-marl train`` did before) against one torch and one BLAS thread, quiet and beside a busy process.

    python benchmarks/bench_threads.py [--agent-steps 20000] [--algos ippo mappo]

Each configuration runs ``benchmarks/bench_train.py`` in a fresh process (``--threads 0`` = defaults,
``--threads 1``); "busy" starts a second process doing numpy matrix products (with its own default
BLAS threads, as another user's job would) for the duration. Ratios are new / old speed.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
BUSY = "import numpy as np\na = np.random.rand(600, 600)\nwhile True:\n    a = (a @ a) / 600.0\n"


def speed(algo: str, threads: int, agent_steps: int) -> float:
    out = subprocess.run([sys.executable, str(HERE / "bench_train.py"), "--algos", algo, "--threads", str(threads),
                          "--agent-steps", str(agent_steps), "--repeats", "1"], capture_output=True, text=True,
                         check=True).stdout
    return float(re.search(rf"^{algo}\s+([\d,]+) agent steps/s", out, re.M).group(1).replace(",", ""))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent-steps", type=int, default=20_000)
    parser.add_argument("--algos", nargs="+", default=["ippo", "rippo", "mappo", "rmappo"])
    args = parser.parse_args()
    print("| algorithm | load | default threads | 1 thread | ratio |\n|---|---|---|---|---|")
    for load in ("quiet", "busy"):
        busy = subprocess.Popen([sys.executable, "-c", BUSY]) if load == "busy" else None
        try:
            for algo in args.algos:
                old, new = speed(algo, 0, args.agent_steps), speed(algo, 1, args.agent_steps)
                print(f"| {algo} | {load} | {old:,.0f} | {new:,.0f} | {new / old:.2f} |", flush=True)
        finally:
            if busy is not None:
                busy.kill()


if __name__ == "__main__":
    main()
