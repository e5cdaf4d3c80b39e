"""MAPPO's centralised critic: forward + backward time per 1,000 samples, the old always-pooling
``StateCNN`` against the current one (no identity pooling on the 20x20 training grid).

    python benchmarks/bench_critic.py [--repeats 20]

Both critics have the same weights (the pooling layer has none) and give identical outputs on the
training grid; the script checks that, then times them interleaved (best of ``--repeats``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from gymnasium import spaces

from uav_marl.common.threads import limit_threads
from uav_marl.policy.networks import StateCNN


def step_time(net, x) -> float:
    start = time.perf_counter()
    net(x).sum().backward()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--samples", type=int, default=1000)
    args = parser.parse_args()
    limit_threads(1)
    space = spaces.Dict({"state": spaces.Box(0, 1, (4, 20, 20), dtype=np.float32)})
    torch.manual_seed(0)
    old = StateCNN(space, features_dim=64, fc_layers=2, pool_always=True)
    new = StateCNN(space, features_dim=64, fc_layers=2)
    new.load_state_dict(old.state_dict())
    x = {"state": torch.rand(args.samples, 4, 20, 20)}
    assert torch.equal(old(x), new(x)), "the critics differ"
    best = {"old (pool always)": float("inf"), "new": float("inf")}
    for _ in range(args.repeats):
        for name, net in (("old (pool always)", old), ("new", new)):
            best[name] = min(best[name], step_time(net, x))
    for name, t in best.items():
        print(f"{name:<18s} {1000 * t * 1000 / args.samples:6.2f} ms forward+backward per 1,000 samples")
    print(f"speed-up {best['old (pool always)'] / best['new']:.2f}x (identical outputs)")


if __name__ == "__main__":
    main()
