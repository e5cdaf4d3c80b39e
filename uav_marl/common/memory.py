"""Sizes bounded by what the machine can hold: estimates of what a world, a set of demonstrations,
a network and a rollout buffer allocate, checked before they are allocated.

The budget is 75% of the machine's memory (the smaller of its physical memory and the cgroup's
limit), or ``UAV_MARL_MEMORY_GIB`` GiB where that is set (a bigger machine, or a smaller share of a
shared one). A size over it is refused with a ``ValueError`` naming the field, the estimate and the
budget, instead of a hang, a swap storm or an allocator's traceback minutes later.

The world's coefficients were measured (``tracemalloc`` peak over ``reset`` and two steps with
observations, one copy, grids of 20-100 cells a side, 50-800 UAVs: at most 64 bytes per UAV and
cell of the per-UAV maps with their temporaries, 540 per pair of UAVs for the dense neighbourhood,
its fusion weights and two-hop table; the Bayes filter adds 27 and 815) and rounded up.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

#: Environment variable: the memory, in GiB, the suite may plan for (default: 75% of the machine's).
MEMORY_ENV = "UAV_MARL_MEMORY_GIB"
MEMORY_FRACTION = 0.75

#: Bytes per UAV and grid cell, and per pair of UAVs, of one world copy (measured; module docstring).
WORLD_CELL_BYTES, WORLD_PAIR_BYTES = 64, 600
FILTER_CELL_BYTES, FILTER_PAIR_BYTES = 32, 900


@functools.lru_cache(maxsize=1)
def machine_memory() -> int:
    """Bytes of memory this process may use: physical memory, or the cgroup's limit if smaller."""
    total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, int(text))
    return total


def memory_budget() -> int:
    """Bytes the suite plans to use at most: ``$UAV_MARL_MEMORY_GIB`` GiB, else 75% of the machine's."""
    text = os.environ.get(MEMORY_ENV)
    if text:
        try:
            gib = float(text)
        except ValueError:
            gib = float("nan")
        if not gib > 0 or gib == float("inf"):
            raise ValueError(f"{MEMORY_ENV} must be a positive number of GiB, got {text!r}")
        return int(gib * 2**30)
    return int(MEMORY_FRACTION * machine_memory())


def gib(nbytes: float) -> str:
    """``nbytes`` in GiB (in MiB below one GiB)."""
    return f"{nbytes / 2**30:,.1f} GiB" if nbytes >= 2**30 else f"{nbytes / 2**20:,.1f} MiB"


def check_fits(nbytes: float, field: str, what: str) -> None:
    """Refuse ``what`` (whose size ``field`` sets) if ``nbytes`` exceed the budget."""
    budget = memory_budget()
    if nbytes > budget:
        source = (f"set by {MEMORY_ENV}" if os.environ.get(MEMORY_ENV) else
                  f"{MEMORY_FRACTION:.0%} of this machine's memory; set {MEMORY_ENV} to plan for a bigger machine")
        raise ValueError(f"{field}: {what} needs about {gib(nbytes)}, more than the {gib(budget)} budget ({source})")


def world_bytes(n_uavs: int, width: int, height: int, filtered: bool = False, copies: int = 1) -> float:
    """Estimated peak bytes of a world of ``copies`` episodes (module docstring)."""
    cell = WORLD_CELL_BYTES + (FILTER_CELL_BYTES if filtered else 0)
    pair = WORLD_PAIR_BYTES + (FILTER_PAIR_BYTES if filtered else 0)
    return float(copies) * (cell * n_uavs * width * height + pair * n_uavs * n_uavs)


def check_world(n_uavs: int, width: int, height: int, filtered: bool = False, copies: int = 1,
                owner: str = "ScenarioConfig", copies_field: str = "World batch") -> None:
    """Refuse a world that would not fit, naming the field that dominates its size (``copies_field``
    where one copy would fit)."""
    nbytes = world_bytes(n_uavs, width, height, filtered, copies)
    if copies > 1 and world_bytes(n_uavs, width, height, filtered) <= memory_budget():
        field = copies_field  # one copy fits: the number of copies is what is too large
    elif (WORLD_PAIR_BYTES + (FILTER_PAIR_BYTES if filtered else 0)) * n_uavs * n_uavs * copies > nbytes / 2:
        field = f"{owner}.n_uavs"
    else:
        field = f"{owner}: n_uavs x width x height"
    check_fits(nbytes, field, f"a world of {n_uavs:,} UAVs on {width}x{height}"
               + (f" in {copies:,} copies" if copies > 1 else ""))


def copies_that_fit(n_uavs: int, width: int, height: int, filtered: bool = False, share: float = 0.25) -> int:
    """How many episodes one process may step as copies of one world within ``share`` of the budget
    (at least 1: a single copy is checked by the config)."""
    return max(1, int(share * memory_budget() // world_bytes(n_uavs, width, height, filtered)))
