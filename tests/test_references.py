"""Privileged references (``baselines.references``), the planner and the per-step bound."""

import itertools

import numpy as np
import pytest

from baselines.planner import PlannerParams, disc_sums, plan_moves
from baselines.references import coverage_bound, reachable
from uav_marl.methods import registry
from uav_marl.sim.config import get_scenario
from uav_marl.sim.grid import disc_offsets
from uav_marl.sim.rollout import run_episodes
from uav_marl.sim.world import TeamKnowledge, WorldCopy

REFERENCES = registry.names("reference")


def test_references_are_their_own_kind_and_never_teachers():
    assert set(REFERENCES) == {"ref-truth", "ref-indisc", "ref-indisc-m0", "ref-bound"}
    assert not set(REFERENCES) & set(registry.names("heuristic"))
    from uav_marl.learn.runs import TrainParams

    with pytest.raises(ValueError, match="teacher"):
        TrainParams(teacher="ref-truth")


def test_only_kind_reference_may_read_the_truth():
    class Spy:
        privileged = True

        def __init__(self, params):
            pass

    registry.register("spy-heuristic", kind="heuristic", predictor=Spy, params="baselines.base:NoParams")
    registry.register("honest-ref", kind="reference", predictor="baselines.base:RandomController",
                      params="baselines.base:NoParams")
    try:
        with pytest.raises(ValueError, match="privileged"):
            registry.get("spy-heuristic").make_predictor()
        with pytest.raises(ValueError, match="privileged"):
            registry.get("honest-ref").make_predictor()
    finally:
        registry.unregister("spy-heuristic")
        registry.unregister("honest-ref")


@pytest.mark.parametrize("method", ["acmommt", "planner-filter", "ref-truth"])
def test_the_rollout_hands_the_truth_to_references_only(method, monkeypatch):
    spec = registry.get(method)
    predictor = spec.make_predictor()
    seen = []
    original = predictor.predict

    def spy(observation, *args, **kwargs):
        seen.append(type(observation))
        return original(observation, *args, **kwargs)

    monkeypatch.setattr(predictor, "predict", spy)
    config = get_scenario("train").replace(**spec.eval_overrides())
    run_episodes(predictor, config, [1], method, steps=3)
    assert seen == [WorldCopy if spec.reference else TeamKnowledge] * 3


def _brute_force(reach, targets, radius):
    n, w, h = reach.shape
    cells = [list(zip(*np.nonzero(reach[u]))) for u in range(n)]
    best = 0
    for combo in itertools.product(*cells):
        c = np.array(combo)
        d2 = ((c[:, None, :] - targets[None]) ** 2).sum(-1)
        best = max(best, int((d2 <= radius * radius + 1e-9).any(0).sum()))
    return best


@pytest.mark.parametrize("case", range(12))
def test_coverage_bound_is_exact(case):
    rng = np.random.default_rng(case)
    n, w, h = int(rng.integers(1, 4)), int(rng.integers(4, 8)), int(rng.integers(4, 8))
    reach = rng.random((n, w, h)) < 0.35
    reach[np.arange(n), rng.integers(0, w, n), rng.integers(0, h, n)] = True
    targets = np.stack([rng.integers(0, w, 6), rng.integers(0, h, 6)], 1)
    radius = float(rng.choice([1.0, 1.5, 2.0]))
    assert coverage_bound(reach, targets, radius) == _brute_force(reach, targets, radius)


def test_coverage_bound_solves_where_greedy_falls_short(monkeypatch):
    """Radius 1 (a cross of 5 cells), two UAVs anywhere on 7x7, five targets: the greedy lower bound
    holds 3, the integer programme finds 4, as the brute force does."""
    import baselines.references as references

    solved = []
    original = references._milp_cover
    monkeypatch.setattr(references, "_milp_cover", lambda *a: solved.append(a[-1]) or original(*a))
    targets = np.array([[3, 2], [4, 2], [6, 2], [0, 4], [3, 0]])
    reach = np.ones((2, 7, 7), dtype=bool)
    assert coverage_bound(reach, targets, 1.0) == 4 == _brute_force(reach, targets, 1.0)
    assert solved == [3]  # the greedy lower bound it improved on


def test_reachable_is_chebyshev():
    r = reachable(np.array([[0, 0], [3, 3]]), 1, (5, 5))
    assert r[0].sum() == 4 and r[1].sum() == 9


@pytest.mark.parametrize("scenario,n_uavs", [("train", None), ("30x30", 4)])
def test_the_bound_is_above_every_controller_episode_by_episode(scenario, n_uavs):
    config = get_scenario(scenario, n_uavs)
    seeds = [21, 22, 23]
    bound = run_episodes(registry.get("ref-bound").make_predictor(), config, seeds, "ref-bound", steps=40)
    assert all(np.isnan(r["exploration_rate"]) for r in bound)
    for method in ("ref-truth", "acmommt", "random"):
        spec = registry.get(method)
        rows = run_episodes(spec.make_predictor(), config.replace(**spec.eval_overrides()), seeds, method, steps=40)
        for b, r in zip(bound, rows):
            assert r["observation_rate"] <= b["observation_rate"] + 1e-12, method


def test_truth_reference_beats_the_paper_heuristics():
    config = get_scenario("train")
    seeds = list(range(40, 44))
    truth = run_episodes(registry.get("ref-truth").make_predictor(), config, seeds, "ref-truth", steps=100)
    aco = run_episodes(registry.get("aco").make_predictor(), config, seeds, "aco", steps=100)
    assert np.mean([r["observation_rate"] for r in truth]) > np.mean([r["observation_rate"] for r in aco]) + 0.1


def test_disc_sums_match_a_direct_sum():
    rng = np.random.default_rng(0)
    maps = rng.random((2, 8, 6))
    out = disc_sums(maps, 2.0)
    offsets = disc_offsets(2.0)
    for x, y in [(0, 0), (3, 2), (7, 5)]:
        cells = [(x + dx, y + dy) for dx, dy in offsets if 0 <= x + dx < 8 and 0 <= y + dy < 6]
        assert out[1, x, y] == pytest.approx(sum(maps[1, a, b] for a, b in cells))


def test_planner_claims_send_the_second_uav_elsewhere():
    """Two UAVs in one cell, one target east of them: the first goes for it; the second, seeing the
    claim, is left only the stale cells, which lie west."""
    mass = np.zeros((2, 15, 5))
    mass[:, 9, 2] = 1.0
    staleness = np.zeros((2, 15, 5))
    staleness[:, :3] = 1.0
    own = np.array([[7, 2], [7, 2]])
    masks = np.ones((2, 9), dtype=np.int8)
    params = PlannerParams(gamma=0.8, w_future=1.0, w_explore=0.5)
    shares = np.ones((2, 2), dtype=bool)
    fixed = [np.zeros((0, 2), dtype=np.int64)] * 2
    actions = plan_moves(mass, staleness, own, masks, shares, fixed, 1.5, params, np.random.default_rng(0))
    assert actions[0] in (2, 3, 4)  # NE, E, SE: toward the target
    assert actions[1] in (6, 7, 8)  # SW, W, NW: toward the stale cells
    alone = plan_moves(mass, staleness, own, masks, np.zeros((2, 2), dtype=bool), fixed, 1.5, params,
                       np.random.default_rng(0))
    assert alone[1] in (2, 3, 4)  # without the claim it follows the target too


def test_planner_spends_more_on_staleness_as_the_episode_ends():
    """One UAV between a target (east) and stale cells (west): early it follows the target; with
    ``w_finish`` at the end of the episode the stale cells win (the exploration rate counts the last
    refresh of each cell)."""
    mass = np.zeros((1, 15, 5))
    mass[0, 10, 2] = 1.0
    staleness = np.zeros((1, 15, 5))
    staleness[0, :4] = 1.0
    args = (np.array([[7, 2]]), np.ones((1, 9), dtype=np.int8), np.ones((1, 1), dtype=bool),
            [np.zeros((0, 2), dtype=np.int64)], 1.5)
    params = PlannerParams(gamma=0.8, w_future=1.0, w_explore=0.5, w_finish=20.0, finish_power=4.0)
    early = plan_moves(mass, staleness, *args, params, np.random.default_rng(0), clock=0.1)
    late = plan_moves(mass, staleness, *args, params, np.random.default_rng(0), clock=1.0)
    assert early[0] in (2, 3, 4) and late[0] in (6, 7, 8)
    with pytest.raises(ValueError, match="finish_power"):
        PlannerParams(finish_power=0.0)


def test_experiment_ceiling_writes_its_tables_and_resumes(tmp_path, capsys):
    from uav_marl.cli import main

    args = ["experiment", "ceiling", "--methods", "random", "acmommt", "aco", "planner-filter", "ref-bound",
            "--train-episodes", "2", "--fig7-episodes", "1", "--scales", "20x20", "--uavs", "4", "--jobs", "1",
            "--out", str(tmp_path / "c")]
    assert main(args) == 0
    tables = (tmp_path / "c" / "tables.md").read_text()
    assert "| ref-bound | PRIVILEGED" in tables and "headroom closed" in tables
    assert "| planner-filter | filtered belief (local) | 2 |" in tables
    from uav_marl.experiments.ceiling import what_it_reads

    assert what_it_reads("mappo-bc-planner-claims") == "filtered belief (local), earlier neighbours' claims"
    assert what_it_reads("mappo-bc-planner") == "filtered belief (local)"
    assert (tmp_path / "c" / "fig7" / "fig7.png").exists()
    capsys.readouterr()
    main(args)  # everything there: nothing runs again
    assert "already there, running 0" in capsys.readouterr().out
    assert main(args[:-2] + ["--train-episodes", "-1", "--out", str(tmp_path / "d")]) == 2
    assert "--train-episodes must be >= 0" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
