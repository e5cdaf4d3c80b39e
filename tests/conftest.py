import os
import signal
import time

import matplotlib
import psutil
import pytest

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")

#: Long-lived helpers of the interpreter itself, started once and shared by later tests.
SHARED_HELPERS = ("multiprocessing.resource_tracker", "multiprocessing.forkserver")


def _live_children() -> dict[int, psutil.Process]:
    out = {}
    for child in psutil.Process().children(recursive=True):
        try:
            if child.status() == psutil.STATUS_ZOMBIE:
                continue
            if any(h in " ".join(child.cmdline()) for h in SHARED_HELPERS):
                continue
            out[child.pid] = child
        except psutil.NoSuchProcess:
            continue
    return out


@pytest.fixture(autouse=True)
def no_process_left_behind(request):
    """A test leaves no process behind, stopped or running, even when it fails: at teardown each
    child (and grandchild) it started that is still alive after a short grace is continued, killed
    by PID and reaped, and the test errors naming them."""
    before = set(_live_children())
    yield
    deadline = time.monotonic() + 5.0  # children that are exiting on their own
    left = {p: c for p, c in _live_children().items() if p not in before}
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = {p: c for p, c in _live_children().items() if p not in before}
    if not left:
        return
    names = []
    for pid, child in left.items():
        try:
            names.append(f"{pid} ({' '.join(child.cmdline())[:120]})")
            os.kill(pid, signal.SIGCONT)
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, psutil.NoSuchProcess):
            continue
    psutil.wait_procs(list(left.values()), timeout=10)
    pytest.fail(f"{request.node.nodeid} left {len(left)} process(es) behind, now killed: {'; '.join(names)}")


pytest_plugins = ["pytester"]
