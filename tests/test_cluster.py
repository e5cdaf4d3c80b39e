"""Runs that outgrow one machine: the same episodes from a Dask cluster as from local processes.

A real scheduler and two single-threaded worker processes on loopback; skipped without
dask.distributed (``pip install -e ".[cluster]"``; CI installs it with the test extras).
"""

import json
import subprocess
import sys
import time

import pandas as pd
import pytest

from uav_marl.cli import main

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dask")
    info = folder / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--no-dashboard", "--scheduler-file", str(info)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.time() + 60
        while not info.exists() and time.time() < deadline:
            time.sleep(0.2)
        time.sleep(0.3)
        address = json.loads(info.read_text())["address"]
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "2",
                                       "--nthreads", "1", "--no-dashboard", "--memory-limit", "0"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with distributed.Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            p.wait(timeout=30)


COLUMNS = ["method", "scenario", "n_uavs", "sensing_radius", "comm_radius", "seed", "observation_rate",
           "exploration_rate", "team_return"]


def _rows(path):
    return pd.read_csv(path)[COLUMNS].sort_values(COLUMNS[:6]).reset_index(drop=True)


def test_benchmark_and_fig6_on_the_cluster_equal_the_local_run(scheduler, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    bench = ["benchmark", "--methods", "random", "aco", "--scales", "20x20", "--uavs", "2", "3", "--episodes", "3"]
    assert main([*bench, "--jobs", "1", "--out-dir", "local"]) == 0
    assert main([*bench, "--scheduler", scheduler, "--out-dir", "cluster"]) == 0
    pd.testing.assert_frame_equal(_rows("local/episodes.csv"), _rows("cluster/episodes.csv"))
    fig6 = ["experiment", "fig6", "--methods", "acmommt", "--radii", "1", "2", "--episodes", "2"]
    assert main([*fig6, "--jobs", "1", "--out", "f6-local"]) == 0
    monkeypatch.setenv("UAV_MARL_SCHEDULER", scheduler)  # the environment variable works too
    assert main([*fig6, "--out", "f6-cluster"]) == 0
    local, cluster = _rows("f6-local/episodes.csv"), _rows("f6-cluster/episodes.csv")
    assert len(local) == 8
    pd.testing.assert_frame_equal(local, cluster)
    print(cluster.to_string())


def test_an_unreachable_scheduler_is_one_line(tmp_path):
    result = subprocess.run([sys.executable, "-m", "uav_marl", "evaluate", "--method", "aco", "--episodes", "1",
                             "--scheduler", "tcp://127.0.0.1:1", "--out", "e.csv"], cwd=tmp_path, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2 and "cannot reach the Dask scheduler" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
