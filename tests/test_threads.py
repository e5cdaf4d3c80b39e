"""Process discipline: thread limits and the allocator setting."""

import sys

import pytest

from uav_marl.common import threads


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_freed_memory_is_held_unless_the_user_opts_out(monkeypatch):
    for name in threads.MALLOC_OPT_OUTS:
        monkeypatch.delenv(name, raising=False)
    import platform

    if platform.libc_ver()[0] == "glibc":
        assert threads.hold_freed_memory() is True
    monkeypatch.setenv("UAV_MARL_NO_MALLOPT", "1")
    assert threads.hold_freed_memory() is False
    monkeypatch.delenv("UAV_MARL_NO_MALLOPT")
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "131072")
    assert threads.hold_freed_memory() is False


def test_limit_threads_refuses_a_bad_count():
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="threads must be an integer >= 1"):
            threads.limit_threads(bad)
