"""The suite's own guard: a test that leaves a process behind is caught, and the process is killed."""

from pathlib import Path

import psutil


def test_a_test_leaving_a_stopped_child_errors_and_the_child_is_killed(pytester):
    guard = (Path(__file__).parent / "conftest.py").read_text()
    pytester.makeconftest(guard.replace('pytest_plugins = ["pytester"]', ""))
    pid_file = pytester.path / "pid"
    pytester.makepyfile(f'''
        import os, signal, subprocess

        def test_leaks():
            proc = subprocess.Popen(["sleep", "120"])
            os.kill(proc.pid, signal.SIGSTOP)
            open({str(pid_file)!r}, "w").write(str(proc.pid))
            assert False, "failing with a stopped child"
    ''')
    result = pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider")
    result.assert_outcomes(failed=1, errors=1)
    result.stdout.fnmatch_lines(["*left 1 process(es) behind, now killed: *sleep 120*"])
    pid = int(pid_file.read_text())
    assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
