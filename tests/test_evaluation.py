"""The evaluation harness: rows, resume, parallel workers, aggregates."""

import numpy as np
import pandas as pd
import pytest

from uav_marl.bench.commands import load_params_file
from uav_marl.bench.harness import KEY_FIELDS, ROW_FIELDS, EpisodeTask, HarnessError, default_models, make_predictor
from uav_marl.bench.runner import run_tasks
from uav_marl.bench.stats import bootstrap_ci, iqm, stratified_interval, summarize
from uav_marl.bench.store import RowWriter, read_rows, rows_of
from uav_marl.sim.rollout import controller_seed


def tasks(methods=("random", "aco"), uavs=(2, 3), episodes=2, max_steps=20):
    return [
        EpisodeTask(m, "20x20", n, 100 + k, overrides={"max_steps": max_steps})
        for m in methods for n in uavs for k in range(episodes)
    ]


def test_rows_have_every_field(tmp_path):
    out = tmp_path / "ep.csv"
    assert run_tasks(tasks(), out, jobs=1) == 8
    df = pd.read_csv(out)
    assert list(df.columns) == list(ROW_FIELDS)
    assert len(df) == 8 and (df["steps"] == 20).all()
    assert set(df["method"]) == {"random", "aco"}
    row = df.iloc[0]
    assert 0 <= row["observation_rate"] <= 1 and 0 <= row["exploration_rate"] <= 1
    assert row["team_return"] == pytest.approx(row["mean_uav_return"] * row["n_uavs"])


def test_rerun_skips_and_resumes_after_partial_line(tmp_path):  # noqa: D103
    out = tmp_path / "ep.csv"
    run_tasks(tasks()[:5], out, jobs=1)
    with open(out, "a") as f:  # an interrupted write
        f.write("random,default,20x20,20,20,3")
    assert run_tasks(tasks(), out, jobs=1) == 3
    df = pd.read_csv(out)
    assert len(df) == 8 and not df.duplicated(list(KEY_FIELDS)).any()
    assert run_tasks(tasks(), out, jobs=1) == 0


def test_parallel_workers_give_the_same_rows(tmp_path):
    run_tasks(tasks(), tmp_path / "a.csv", jobs=1)
    run_tasks(tasks(), tmp_path / "b.csv", jobs=2)
    cols = ["method", "n_uavs", "seed", "observation_rate", "exploration_rate", "team_return"]
    a = pd.read_csv(tmp_path / "a.csv")[cols].sort_values(cols[:3]).reset_index(drop=True)
    b = pd.read_csv(tmp_path / "b.csv")[cols].sort_values(cols[:3]).reset_index(drop=True)
    pd.testing.assert_frame_equal(a, b)


def test_same_seed_same_targets_for_every_method(tmp_path):
    """A target's observation history differs by method, but what no UAV ever changes - the
    episode's initial state and target paths - is fixed by the seed alone."""
    import uav_marl

    paths = []
    for method in ("random", "lawnmower"):
        predictor = make_predictor(method)
        env = uav_marl.parallel_env("20x20", n_uavs=3)
        env.reset(seed=42)
        predictor.reset(env.config, seed=controller_seed(method, 42))
        steps = []
        while env.agents:
            actions, _ = predictor.predict(env.knowledge())
            env.step(dict(zip(env.agents, actions.tolist())))
            steps.append(env.target_cells.copy())
        paths.append(np.array(steps))
    np.testing.assert_array_equal(paths[0], paths[1])
    # The harness's own rollout meets the same targets too.
    from uav_marl.sim.rollout import run_episodes

    seen = []
    run_episodes(make_predictor("random"), uav_marl.get_scenario("20x20", 3), [42], "random",
                 on_step=lambda k, e: seen.append(e.target_cells.copy()))
    np.testing.assert_array_equal(np.array(seen[1:]), paths[0])


def test_summary_is_computed_from_rows(tmp_path):
    out = tmp_path / "ep.csv"
    run_tasks(tasks(episodes=3), out, jobs=1)
    df = read_rows(out)
    summary = summarize(df)
    assert len(summary) == 4 and (summary.runs == 1).all()
    for _, s in summary.iterrows():
        g = df[(df.method == s.method) & (df.n_uavs == s.n_uavs)]
        assert s.episodes == 3
        assert s.observation_rate_mean == pytest.approx(g.observation_rate.mean())
        assert s.observation_rate_std == pytest.approx(g.observation_rate.std(ddof=1))
        assert s.observation_rate_ci_low <= s.observation_rate_mean <= s.observation_rate_ci_high


def test_iqm_and_bootstrap():
    assert iqm(np.array([0, 1, 2, 3, 4, 5, 6, 100])) == pytest.approx(np.mean([2, 3, 4, 5]))
    lo, hi = bootstrap_ci(np.full(5, 0.3))
    assert lo == hi == pytest.approx(0.3)
    rng = np.random.default_rng(0)
    lo, hi = bootstrap_ci(rng.normal(1.0, 1.0, 400))
    assert lo < 1.0 < hi and hi - lo < 0.3


def test_stratified_interval_carries_the_variance_between_runs():
    rng = np.random.default_rng(1)
    # Five runs whose means differ a lot, each with many tightly spread episodes.
    runs = [rng.normal(mu, 0.01, 50) for mu in (0.2, 0.4, 0.5, 0.6, 0.8)]
    lo, hi = stratified_interval(runs)
    naive_lo, naive_hi = bootstrap_ci(np.concatenate(runs))
    assert lo < 0.5 < hi
    assert (hi - lo) > 3 * (naive_hi - naive_lo)  # pooling the episodes would hide the seeds' spread


def test_unknown_method_and_missing_model():
    with pytest.raises(HarnessError, match="unknown method 'nope'"):
        make_predictor("nope")
    with pytest.raises(HarnessError, match="no model file"):
        make_predictor("ippo", model="/nonexistent/model.zip")
    with pytest.raises(HarnessError, match="--model is for learned methods"):
        make_predictor("aco", model="x.json")


def test_params_file(tmp_path):
    f = tmp_path / "p.json"
    f.write_text('{"aco": {"q0": 0.5}, "random": {}}')
    assert load_params_file(f, ["aco"]) == {"aco": {"q0": 0.5}}
    f.write_text('{"method": "aco", "params": {"q0": 0.7}}')
    assert load_params_file(f, ["aco"]) == {"aco": {"q0": 0.7}}
    f.write_text('{"greedy": {"w_track": 1.0}}')
    with pytest.raises(HarnessError, match="none of"):  # only another method's keys
        load_params_file(f, ["aco"])
    f.write_text('{"aco": {"rho": "abc"}}')
    with pytest.raises(HarnessError, match="aco"):
        load_params_file(f, ["aco"])
    f.write_text('{"aco": {"qq": 0.5}}')
    with pytest.raises(HarnessError, match="qq"):
        load_params_file(f, ["aco"])
    f.write_text('{"acoo": {}}')
    with pytest.raises(HarnessError, match="acoo"):
        load_params_file(f, ["aco"])
    f.write_text("{nope")
    with pytest.raises(HarnessError, match="cannot read"):
        load_params_file(f, ["aco"])


def test_garbage_line_damaged_row_and_merged_lines_are_rerun_not_counted(tmp_path, capsys):
    out = tmp_path / "ep.csv"
    run_tasks(tasks(), out, jobs=1)
    lines = out.read_text().splitlines()
    lines[3] = ",".join(lines[3].split(",")[:12])  # a row cut after its key columns
    lines[5] = lines[5] + lines[6]  # two rows merged into one line
    del lines[6]
    out.write_text("\n".join(lines) + "\ngarbage\n")
    capsys.readouterr()
    assert run_tasks(tasks(), out, jobs=1) == 3  # the cut row and the two merged ones run again
    assert "damaged row(s) ignored (line 4, 6, 9)" in capsys.readouterr().err
    df = read_rows(out, warn=False)
    assert len(df) == 8 and not df[list(KEY_FIELDS)].duplicated().any()
    assert df.observation_rate.notna().all()
    assert run_tasks(tasks(), out, jobs=1) == 0  # and nothing more on the next rerun
    summary = summarize(df)
    assert (summary.episodes == 2).all()


def test_a_file_of_another_shape_is_refused(tmp_path):
    out = tmp_path / "ep.csv"
    out.write_text("method,params,scen\n")  # a header cut short
    with pytest.raises(HarnessError, match="not an episodes file"):
        run_tasks(tasks(), out, jobs=1)
    assert out.read_text() == "method,params,scen\n"  # left as it was
    out.write_text("method,params,ru")  # an interrupted first write (a prefix of the header): repaired, then run
    assert run_tasks(tasks(), out, jobs=1) == 8
    out.write_bytes(b"\x89PNG garbage without a newline")  # not ours: refused, not emptied
    with pytest.raises(HarnessError, match="not an episodes file"):
        run_tasks(tasks(), out, jobs=1)
    assert out.read_bytes() == b"\x89PNG garbage without a newline"
    with pytest.raises(HarnessError, match="is a directory"):
        run_tasks(tasks(), tmp_path, jobs=1)


def test_a_second_writer_on_the_same_file_is_refused(tmp_path):
    out = tmp_path / "ep.csv"
    with RowWriter(out):
        with pytest.raises(HarnessError, match="being written by another run"):
            run_tasks(tasks(), out, jobs=1)
    assert run_tasks(tasks(), out, jobs=1) == 8


def test_killed_parent_takes_its_workers_with_it(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    cmd = [sys.executable, "-m", "uav_marl", "evaluate", "--method", "greedy", "--scenario", "40x40", "--uavs",
           "10", "--episodes", "40", "--jobs", "2", "--out", str(tmp_path / "e.csv")]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def children():
        out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(proc.pid)], capture_output=True, text=True)
        return [int(p) for p in out.stdout.split()]

    deadline = time.time() + 60
    while time.time() < deadline and len(children()) < 2:
        time.sleep(0.2)
    workers = children()
    assert len(workers) >= 2
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 20
    alive = workers
    while time.time() < deadline and alive:
        time.sleep(0.2)
        alive = [p for p in workers if os.path.exists(f"/proc/{p}") and
                 "zombie" not in open(f"/proc/{p}/status").read().lower()]
    assert not alive, f"workers {alive} outlived their parent"


def test_zero_valued_keys_are_rows_like_any_other(tmp_path):
    """``comm_radius = 0`` (NoCom) is a key value, not an empty field."""
    nocom = [EpisodeTask("random", "20x20", 2, 5 + k, overrides={"max_steps": 10, "comm_radius": 0.0})
             for k in range(2)]
    out = tmp_path / "ep.csv"
    assert run_tasks(nocom, out, jobs=1) == 2
    assert run_tasks(nocom, out, jobs=1) == 0
    assert (read_rows(out).comm_radius == 0).all()


def test_a_file_of_random_bytes_is_refused_untouched_and_named(tmp_path):
    out = tmp_path / "ep.csv"
    data = np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    out.write_bytes(data)
    with pytest.raises(HarnessError, match=f"{out} is not an episodes file"):
        run_tasks(tasks(), out, jobs=1)
    assert out.read_bytes() == data  # not cut before it is refused
    assert not (tmp_path / ".ep.csv.lock").exists()


def test_an_invalid_utf8_byte_is_one_damaged_row_reported_by_line(tmp_path, capsys):
    out = tmp_path / "ep.csv"
    run_tasks(tasks(), out, jobs=1)
    lines = out.read_bytes().split(b"\n")
    lines[2] = lines[2].replace(b"random", b"rand\xffom", 1)  # one byte in one key of row 3
    out.write_bytes(b"\n".join(lines))
    capsys.readouterr()
    assert run_tasks(tasks(), out, jobs=1) == 1  # that episode runs again, nothing else
    assert "damaged row(s) ignored (line 3)" in capsys.readouterr().err
    assert len(read_rows(out, warn=False)) == 8


def test_no_lock_file_or_header_only_file_is_left_behind(tmp_path):
    out = tmp_path / "ep.csv"
    with pytest.raises(ValueError):  # a failing run before its first row
        with RowWriter(out):
            raise ValueError("boom")
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    run_tasks(tasks(), out, jobs=1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep.csv"]
    run_tasks(tasks(), out, jobs=1)  # a rerun with nothing to do keeps the rows
    assert len(read_rows(out)) == 8 and sorted(p.name for p in tmp_path.iterdir()) == ["ep.csv"]


def test_seeds_beyond_2_to_the_53_are_integers_end_to_end(tmp_path):
    out = tmp_path / "ep.csv"
    big = 2**63 - 2
    work = [EpisodeTask("random", "20x20", 2, big + k, overrides={"max_steps": 5}) for k in range(2)]
    assert run_tasks(work, out, jobs=1) == 2
    df = read_rows(out)
    assert sorted(df.seed.tolist()) == [big, big + 1]
    assert run_tasks(work, out, jobs=1) == 0  # found again: nothing appended
    assert len(summarize(rows_of(work, df))) == 1


def test_workers_are_capped_at_the_work_and_the_cores(monkeypatch):
    import os

    seen = {}

    class Pool:
        def __init__(self, max_workers, initializer):
            seen["workers"] = max_workers
            raise RuntimeError("stop")

    from uav_marl.bench import runner

    monkeypatch.setattr(runner, "ProcessPoolExecutor", Pool)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2, 3})
    with pytest.raises(RuntimeError):
        list(runner.parallel_map(abs, [1, 2, 3], jobs=500))
    assert seen["workers"] == 3
    with pytest.raises(RuntimeError):
        list(runner.parallel_map(abs, list(range(10)), jobs=500))
    assert seen["workers"] == 4
    assert list(runner.parallel_map(abs, [-1], jobs=500)) == [(-1, 1)]  # one item: in this process


BAD_ACTIONS = {"fractional": 2.7, "too large": 9, "negative": -1, "nan": float("nan"), "text": "E",
               "too many": "extra"}


@pytest.mark.parametrize("kind", list(BAD_ACTIONS))
def test_a_controller_returning_bad_actions_is_named_not_truncated(kind, tmp_path):
    from baselines.base import Controller
    from uav_marl.methods import registry

    value = BAD_ACTIONS[kind]

    class Bad(Controller):
        name = "bad-actions"

        def act(self, knowledge, deterministic):
            if value == "extra":
                return np.zeros(knowledge.n_uavs + 2, dtype=int)
            return [value] * knowledge.n_uavs

    registry.register("bad-actions", kind="heuristic", predictor=Bad, params="baselines.base:NoParams")
    try:
        out = tmp_path / "ep.csv"
        with pytest.raises(ValueError, match="bad-actions.act\\(\\) output must be"):
            run_tasks([EpisodeTask("bad-actions", "20x20", 2, 0, overrides={"max_steps": 3})], out, jobs=1)
        assert not out.exists()  # no row written, no header left behind
    finally:
        registry.unregister("bad-actions")


def test_fields_added_later_leave_a_models_params_tag_as_it_was(tmp_path):
    """A model trained now (its params hold every TrainParams field) pools with the shipped seeds of
    its configuration, trained before the imitation fields and the distillation floor existed."""
    import dataclasses
    import json

    from uav_marl.bench.harness import IMITATION_DEFAULTS, LATER_DEFAULTS, model_identity
    from uav_marl.learn.runs import TrainParams

    defaults = dataclasses.asdict(TrainParams())
    assert {k: defaults[k] for k in {**IMITATION_DEFAULTS, **LATER_DEFAULTS}} == {**IMITATION_DEFAULTS,
                                                                                 **LATER_DEFAULTS}
    for method in ("mappo-tuned", "mappo-kick"):
        shipped = default_models(method)[0]
        info = json.loads(shipped.read_text())
        now = dict(info, params={**defaults, **info["params"]})  # the same run with today's fields
        path = tmp_path / f"{method}.json"
        path.write_text(json.dumps(now))
        assert model_identity(path)[0] == model_identity(shipped)[0]
        changed = dict(now, params={**now["params"], "distill_floor": 0.25})
        path.write_text(json.dumps(changed))
        assert model_identity(path)[0] != model_identity(shipped)[0]
