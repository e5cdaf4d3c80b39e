"""Thread discipline: one torch thread and one BLAS thread per process, parallelism from processes.

On a 2-core machine an oversubscribed process (torch's intra-op pool plus OpenBLAS's, each sized to
the machine, beside another busy process) was measured 2-9x slower than the same work on one
thread. Every process the suite starts calls ``limit_threads`` first (the command line for the main
process, ``worker_initializer`` for ``--jobs`` workers); ``--threads N`` asks for more.

It also keeps freed memory in the process (``hold_freed_memory``): the world's step allocates and
frees the same few arrays of 0.1-1 MB every step, and glibc's defaults hand them back to the kernel
and fault them in again (at the harness's batch of 16 episodes about 90 page faults per step, the
old and the new world 0.9x apart on that alone: ``benchmarks/bench_compare.py``).
"""

from __future__ import annotations

import os

#: The environment variables BLAS / OpenMP libraries read when they load (for child processes).
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

_limits = None  # keeps threadpoolctl's limiter alive (it restores the old limits when collected)


def limit_threads(threads: int | None = 1) -> int:
    """Limit this process (and the processes it starts) to ``threads`` torch and BLAS threads.

    ``None`` means 1. Returns the number set. Raises ``ValueError`` for a count below 1.
    """
    global _limits
    n = 1 if threads is None else threads
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
    for name in _THREAD_VARIABLES:
        os.environ[name] = str(n)
    from threadpoolctl import threadpool_limits

    _limits = threadpool_limits(limits=n)
    hold_freed_memory()
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a dependency
        return n
    torch.set_num_threads(n)
    return n


#: glibc ``mallopt`` parameters: arrays below 32 MB come from the heap, and up to 64 MB of freed
#: heap stay in the process (the defaults adapt between 128 kB and 32 MB and trim above twice that).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
MALLOC_SETTINGS = {_M_MMAP_THRESHOLD: 32 << 20, _M_TRIM_THRESHOLD: 64 << 20}
#: Set, these leave the allocator as the user configured it (``UAV_MARL_NO_MALLOPT=1``: as glibc has it).
MALLOC_OPT_OUTS = ("UAV_MARL_NO_MALLOPT", "GLIBC_TUNABLES", "MALLOC_TRIM_THRESHOLD_", "MALLOC_MMAP_THRESHOLD_")


def hold_freed_memory() -> bool:
    """Keep freed memory in this process instead of returning it to the kernel after every step
    (glibc ``mallopt``; elsewhere, or where one of ``MALLOC_OPT_OUTS`` is set, nothing). Returns
    whether the settings were applied."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux") or any(os.environ.get(name) for name in MALLOC_OPT_OUTS):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        applied = [libc.mallopt(param, value) == 1 for param, value in MALLOC_SETTINGS.items()]
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    return all(applied)


def worker_initializer(threads: int = 1) -> None:
    """``ProcessPoolExecutor(initializer=...)``: each worker process gets ``threads`` threads, and
    ends when its parent dies (Linux ``PR_SET_PDEATHSIG``), so a killed command leaves no workers."""
    limit_threads(threads)
    end_with_parent()


def end_with_parent() -> None:
    """Ask the kernel to send this process SIGTERM when its parent exits (Linux; elsewhere nothing)."""
    import ctypes
    import signal
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
    except OSError:  # pragma: no cover
        return
    PR_SET_PDEATHSIG = 1
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() == 1:  # the parent died before the call
        os._exit(1)
