"""Running independent work: local worker processes (one thread each) or a Dask scheduler, and
``run_tasks``, which runs the episodes a results file does not hold yet."""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Sequence

from uav_marl.bench.harness import EpisodeTask, HarnessError, chunks, run_chunk
from uav_marl.bench.store import RowWriter, existing_keys
from uav_marl.common.memory import check_world
from uav_marl.common.threads import worker_initializer


def scheduler_address(scheduler: str | None = None) -> str | None:
    """``--scheduler``, else ``$UAV_MARL_SCHEDULER``, else ``None`` (local processes)."""
    address = scheduler or os.environ.get("UAV_MARL_SCHEDULER") or None
    if address is not None and "://" not in address:
        raise HarnessError(f"--scheduler must be a Dask scheduler address such as tcp://host:8786, got {address!r}")
    return address


def connect_scheduler(scheduler: str | None = None, timeout: float = 15):
    """A ``distributed.Client`` for ``--scheduler`` / ``$UAV_MARL_SCHEDULER``, or ``None``."""
    address = scheduler_address(scheduler)
    if address is None:
        return None
    try:
        from distributed import Client
    except ImportError:
        raise HarnessError("a Dask scheduler needs dask.distributed: pip install 'uav-marl[cluster]'") from None
    try:
        return Client(address, timeout=timeout)
    except OSError as exc:
        raise HarnessError(f"cannot reach the Dask scheduler at {address}: {exc}") from None


def _one_thread_call(fn, item):
    """What a Dask worker runs: the suite's thread discipline, then the task."""
    from uav_marl.common.threads import limit_threads

    limit_threads(1)
    return fn(item)


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity, where the system reports one)."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


def parallel_map(fn, items: Sequence, jobs: int = 1, initializer=worker_initializer, scheduler=None):
    """``(item, fn(item))`` as each finishes: the one runner of the suite's independent work.

    Local: ``jobs > 1`` runs them in worker processes (one thread each, ended if this process dies),
    at most one per item and per usable core.
    With a Dask scheduler (``scheduler``: an address or a connected client, or ``$UAV_MARL_SCHEDULER``;
    e.g. ``tcp://host:8786``;
    ``dask-jobqueue`` starts such clusters on SLURM / PBS) the items go to its workers instead; the
    results are the same, since every task carries its own seeds. Workers must import this
    package and, for training runs, see the same output folder.
    """
    client = scheduler if not isinstance(scheduler, (str, type(None))) else connect_scheduler(scheduler)
    if client is not None:
        from distributed import as_completed as dask_completed

        try:
            futures = client.map(_one_thread_call, [fn] * len(items), list(items), pure=False)
            index = {f.key: k for k, f in enumerate(futures)}
            for future in dask_completed(futures):
                yield items[index[future.key]], future.result()
        finally:
            client.close()
        return
    jobs = min(jobs, len(items), usable_cores())  # never more workers than work, or than cores
    if jobs <= 1:
        for item in items:
            yield item, fn(item)
        return
    with ProcessPoolExecutor(max_workers=jobs, initializer=initializer) as pool:
        futures = {pool.submit(fn, item): item for item in items}
        try:
            for future in as_completed(futures):
                yield futures[future], future.result()
        except BaseException:
            for f in futures:
                f.cancel()
            raise


def run_tasks(tasks: Sequence[EpisodeTask], out: str | Path, jobs: int = 1, desc: str = "episodes",
              scheduler: str | None = None) -> int:
    """Run the tasks whose rows are not yet in ``out``, appending rows as they finish.

    Returns the number of episodes run now. ``jobs > 1`` runs chunks of episodes in worker processes.
    """
    from tqdm import tqdm

    for task in {t.setting(): t for t in tasks}.values():  # bad settings fail before anything is written
        c = task.config()
        try:  # and a world that cannot fit the memory budget (one copy)
            check_world(c.n_uavs, c.width, c.height, c.belief_filter != "none")
        except ValueError as exc:
            raise HarnessError(str(exc)) from None
    client = connect_scheduler(scheduler)  # an unreachable scheduler too
    with RowWriter(out) as writer:
        done = existing_keys(out)
        todo = [t for t in tasks if t.key not in done]
        if len(todo) < len(tasks):
            print(f"{out}: {len(tasks) - len(todo)} of {len(tasks)} episodes already there, running {len(todo)}")
        if not todo:
            return 0
        with tqdm(total=len(todo), desc=desc, unit="ep") as bar:
            for _, rows in parallel_map(run_chunk, chunks(todo), jobs, scheduler=client):
                for row in rows:
                    writer.write(row)
                bar.update(len(rows))
    return len(todo)
