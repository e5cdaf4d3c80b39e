"""Pilot plugin: ``obs_claims`` as the claimed discs instead of the claimed cells.

``UAV_MARL_PLUGINS=claims_discs PYTHONPATH=research/ceiling uav-marl train --algo mappo-bc-planner-claims
--seed S --out OUT`` (and the same environment for ``uav-marl evaluate --model OUT/.../policy.json``)
replaces ``World.claims_windows`` for that process: UAV ``i``'s channel marks every cell within
``R_s`` of a cell an earlier linked UAV has just claimed (the discs the teacher takes off its maps),
so a claim just outside the 11x11 window still shows the part of its disc inside it. For cloning
only: the training vector envs fill the channel from ``World.claim_index`` (cells), which this does
not replace, so DAgger or PPO under it would read discs in evaluation and cells in training. Loaded as a
plugin it registers nothing; run as a script it only answers ``--help``. The rows and records are in
``results/ceiling/pilots/claims-discs/`` (``results/ceiling/README.md``).
"""
from __future__ import annotations

import numpy as np

from uav_marl.sim import world as _world
from uav_marl.sim.grid import disc_offsets


def claims_windows(self, actions):
    """``World.claims_windows`` with each claimed cell's sensing disc marked (off-grid cells dropped)."""
    claimed = self.claimed_cells(actions)
    w, h = self.shape
    maps = np.zeros((self.batch, self.config.n_uavs, w, h), dtype=np.float32)
    b, i, j = np.nonzero(np.tril(self.adjacency, k=-1))
    pts = claimed[b, j][:, None, :] + disc_offsets(self.config.sensing_radius)[None]
    ok = (pts[..., 0] >= 0) & (pts[..., 0] < w) & (pts[..., 1] >= 0) & (pts[..., 1] < h)
    rows, uavs = np.broadcast_to(b[:, None], ok.shape)[ok], np.broadcast_to(i[:, None], ok.shape)[ok]
    maps[rows, uavs, pts[..., 0][ok], pts[..., 1][ok]] = 1.0
    return self.windows(maps)


if __name__ == "__main__":
    import argparse

    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
else:
    _world.World.claims_windows = claims_windows
