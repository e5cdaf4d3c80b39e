"""Optuna tuning: shared studies, resume after a killed worker, pruning, storage errors."""

import json
import os
import signal
import subprocess
import sys
import time

import optuna
import pytest

from tuning.samplers import params_of
from uav_marl.methods import registry

QUICK = ["--scenario", "train", "--uavs", "2", "--episodes", "1"]


def tune(tmp_path, *args, wait=True, timeout=300):
    cmd = [sys.executable, "-m", "uav_marl", "tune", *args]
    if not wait:
        return subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=timeout)


def load(url, name):
    return optuna.load_study(study_name=name, storage=url)


def finished(study):
    return [t for t in study.trials if t.state in (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)]


def test_every_method_has_a_sampler_whose_params_are_accepted():
    """Every contender (references show what is possible; they are not tuned)."""
    from uav_marl.bench.commands import check_method_params

    for method in (m for m in registry.names() if not registry.get(m).reference):
        study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
        trial = study.ask()
        params = registry.get(method).sample(trial)
        check_method_params(method, params)  # raises on a bad key or value
        study.tell(trial, 0.0)
        assert params_of(study.trials[0], method) == params


def test_two_workers_finish_the_study_exactly(tmp_path):
    url = f"sqlite:///{tmp_path}/s.db"
    r = tune(tmp_path, "--method", "greedy", "--trials", "8", "--jobs", "2", "--storage", url, "--study-name", "g",
             *QUICK)
    assert r.returncode == 0, r.stderr
    study = load(url, "g")
    done = finished(study)
    assert len(done) == 8
    assert len({t.number for t in done}) == 8
    assert len({json.dumps(t.params, sort_keys=True) for t in done}) == 8
    out = tmp_path / "runs" / "tuning" / "g"
    best = json.loads((out / "best_params.json").read_text())
    assert best["method"] == "greedy" and set(best["params"]) == {"w_track", "w_overlap"}
    assert (out / "trials.csv").exists() and (out / "history.png").exists()
    # A rerun with more trials completes only what is missing.
    r = tune(tmp_path, "--method", "greedy", "--trials", "10", "--jobs", "2", "--storage", url, "--study-name", "g",
             *QUICK)
    assert r.returncode == 0, r.stderr
    assert len(finished(load(url, "g"))) == 10


def test_killed_worker_is_completed_by_a_rerun(tmp_path):
    url = f"sqlite:///{tmp_path}/s.db"
    # 8 episodes a trial (about 1 s here): with 2 an idle machine ran all 6 trials (0.3 s each)
    # between two polls, and the test found no worker left to kill
    args = ["--method", "aco", "--trials", "6", "--storage", url, "--study-name", "k", "--heartbeat", "1",
            "--scenario", "train", "--uavs", "3", "--episodes", "8"]
    proc = tune(tmp_path, *args, wait=False)
    try:
        # The first line is printed once the study exists; only then open a second connection (two
        # processes creating the schema at once would race). A short lock timeout: a frozen worker
        # may hold SQLite's lock (on opening the study or reading its trials), and then we thaw it
        # and look again.
        assert proc.stdout.readline().startswith("study k on sqlite:///")
        poll = optuna.storages.RDBStorage(url, engine_kwargs={"connect_args": {"timeout": 0.5}})
        deadline = time.time() + 300  # a busy machine: the 6 trials take minutes, not seconds
        while time.time() < deadline and proc.poll() is None:
            time.sleep(0.1)
            os.kill(proc.pid, signal.SIGSTOP)  # frozen: the trial states cannot change under us
            try:
                study = optuna.load_study(study_name="k", storage=poll)
                states = [t.state for t in study.trials]
            except Exception:  # locked by the frozen worker
                os.kill(proc.pid, signal.SIGCONT)
                continue
            if len(finished(study)) >= 2 and optuna.trial.TrialState.RUNNING in states:
                break
            os.kill(proc.pid, signal.SIGCONT)
        assert proc.poll() is None, proc.stderr.read()
    finally:  # never leave the worker stopped or running, whatever failed above
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    study = load(url, "k")
    assert any(t.state == optuna.trial.TrialState.RUNNING for t in study.trials), "killed mid-trial"
    r = tune(tmp_path, *args)
    assert r.returncode == 0, r.stderr
    study = load(url, "k")
    assert len(finished(study)) == 6
    assert not any(t.state == optuna.trial.TrialState.RUNNING for t in study.trials)
    retry = optuna.storages.RetryHeartbeatStaleTrialCallback
    retried = [t for t in study.trials if retry.retried_trial_number(t) is not None]
    assert retried and retried[0].state == optuna.trial.TrialState.COMPLETE


def test_a_trial_that_never_sent_a_heartbeat_does_not_hang_the_study(tmp_path):
    """A worker killed between creating its trial and its first heartbeat leaves a RUNNING trial
    that Optuna alone never treats as stale; a rerun must still finish the study."""
    url = f"sqlite:///{tmp_path}/s.db"
    args = ["--method", "greedy", "--storage", url, "--study-name", "h", "--heartbeat", "1", "--scenario",
            "train", "--uavs", "2", "--episodes", "1"]
    assert tune(tmp_path, *args, "--trials", "2").returncode == 0
    orphan = load(url, "h").ask()  # RUNNING, no heartbeat, its process gone
    r = tune(tmp_path, *args, "--trials", "4", timeout=120)
    assert r.returncode == 0, r.stderr
    study = load(url, "h")
    assert len(finished(study)) == 4
    assert study.trials[orphan.number].state == optuna.trial.TrialState.FAIL


TINY_PPO = {"n_envs": 2, "n_steps": 8, "batch_size": 16, "n_epochs": 1, "features_dim": 16, "channels": 4,
            "hidden": 8, "lstm_hidden": 8}


class AlwaysPrune(optuna.pruners.BasePruner):
    def prune(self, study, trial):
        return True


def test_the_pruner_stops_training_through_the_trial_eval_callback(tmp_path):
    import pandas as pd

    from tuning import study as st

    objective = st.Objective("ippo", "train", [2], 1, "sum", False, 1, 64, 16, tmp_path)
    study = optuna.create_study(direction="maximize", pruner=AlwaysPrune())
    trial = study.ask()
    with pytest.raises(optuna.TrialPruned, match="stopped by a callback at 16 env steps"):
        objective._train(trial, dict(TINY_PPO))
    assert set(study.trials[0].intermediate_values) == {16}
    curve = pd.read_csv(next(tmp_path.glob("runs/*/train__ippo__0/learning_curve.csv")))
    assert curve.env_steps.max() == 16  # training stopped at the first report, not at 64


def test_nan_loss_prunes_the_trial(tmp_path, monkeypatch):
    from stable_baselines3 import PPO

    from tuning import study as st

    monkeypatch.setattr(PPO, "train", lambda self: self.logger.record("train/loss", float("nan")))
    objective = st.Objective("ippo", "train", [2], 1, "sum", False, 1, 64, 1000, tmp_path)
    study = optuna.create_study(direction="maximize")
    with pytest.raises(optuna.TrialPruned, match="nan"):
        objective._train(study.ask(), dict(TINY_PPO))


@pytest.mark.parametrize("args,needle", [
    (["--method", "nope"], "invalid choice: 'nope'"),
    (["--method", "aco", "--metric", "fun"], "invalid choice: 'fun'"),
    (["--method", "aco", "--storage", "postgresql://user:s3cret@127.0.0.1:1/nodb"], "cannot open storage"),
    (["--method", "aco", "--storage", "nosuchdb://x"], "cannot open storage"),
])
def test_bad_input_one_line_exit_2(tmp_path, args, needle):
    r = tune(tmp_path, *args, "--trials", "1")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "s3cret" not in r.stderr + r.stdout
    assert not (tmp_path / "runs").exists()


def test_bad_input_leaves_an_existing_study_intact(tmp_path):
    url = f"sqlite:///{tmp_path}/s.db"
    first = tune(tmp_path, "--method", "greedy", "--trials", "2", "--storage", url, "--study-name", "x", *QUICK)
    assert first.returncode == 0
    r = tune(tmp_path, "--method", "greedy", "--trials", "2", "--storage", url, "--study-name", "x", "--pareto", *QUICK)
    assert r.returncode == 2 and "study 'x'" in r.stderr
    assert len(finished(load(url, "x"))) == 2


def test_params_file_feeds_benchmark_and_rejects_unknown_keys(tmp_path):
    best = tmp_path / "best.json"
    best.write_text(json.dumps({"method": "greedy", "params": {"w_track": 1.0, "w_overlap": 0.5}}))
    r = subprocess.run([sys.executable, "-m", "uav_marl", "benchmark", "--methods", "greedy", "--scales", "20x20",
                        "--uavs", "2", "--episodes", "1", "--jobs", "1", "--params", str(best), "--out-dir", "b"],
                       cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    import pandas as pd

    rows = pd.read_csv(tmp_path / "b" / "episodes.csv")
    assert (rows.params != "default").all()
    best.write_text(json.dumps({"method": "greedy", "params": {"w_trak": 1.0}}))
    r = subprocess.run([sys.executable, "-m", "uav_marl", "benchmark", "--methods", "greedy", "--params", str(best),
                        "--out-dir", "c"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 2 and "w_trak" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "c").exists()


POSTGRES = os.environ.get("UAV_MARL_TEST_POSTGRES")


@pytest.mark.skipif(not POSTGRES, reason="UAV_MARL_TEST_POSTGRES not set (.ci/run starts a server and sets it)")
def test_postgres_study_from_two_processes(tmp_path):
    name = f"pg_{os.getpid()}_{int(time.time())}"
    r = tune(tmp_path, "--method", "lawnmower", "--trials", "6", "--jobs", "2", "--storage", POSTGRES,
             "--study-name", name, *QUICK)
    assert r.returncode == 0, r.stderr
    from tuning.storage import resolve_storage_url

    study = load(resolve_storage_url(POSTGRES), name)
    done = finished(study)
    assert len(done) == 6 and len({t.number for t in done}) == 6
    password = os.environ.get("UAV_MARL_DB_PASSWORD")
    if password:
        assert password not in r.stdout + r.stderr


def test_learned_trials_are_not_pruned_in_the_first_third_of_their_budget(tmp_path):
    from tuning.study import Objective, create_study

    objective = Objective("mappo", "train", [5], 2, "sum", False, 10, timesteps=30_000, eval_every=5_000,
                          out_dir=tmp_path)
    assert objective.warmup_steps == 10_000
    assert Objective("aco", "train", [5], 2, "sum", False, 10, 30_000, 5_000, tmp_path).warmup_steps == 0
    study = create_study(None, "warmup", False, objective.warmup_steps)
    for _ in range(3):  # the median rule starts after 3 finished trials
        trial = study.ask()
        for step in (5_000, 10_000, 15_000):
            trial.report(1.0, step)
        study.tell(trial, 1.0)
    trial = study.ask()
    trial.report(0.1, 5_000)
    assert not trial.should_prune()  # far below the median, but inside the warm-up
    trial.report(0.1, 10_000)
    assert trial.should_prune()


def test_a_short_password_is_masked_only_where_it_stands(tmp_path):
    """The password "p": masked in the URL, not in every word with a p (psycopg 3 is what a plain
    postgresql:// URL needs since SQLAlchemy 2.1; the test extra installs it)."""
    r = tune(tmp_path, "--method", "aco", "--trials", "1", "--storage", "postgresql://u:p@127.0.0.1:1/db")
    assert r.returncode == 2
    line = r.stderr.strip()
    assert "cannot open storage postgresql://u:***@127.0.0.1:1/db" in line and "***ort" not in line, line
    assert "Failed to import DB access module" not in line  # the driver is there
