"""Every episode seed range of the suite is its own (``uav_marl.common.seeds``)."""

import itertools

from uav_marl.common import seeds


def test_no_two_seed_ranges_overlap_and_no_training_seed_is_an_evaluation_seed():
    ranges = seeds.seed_ranges()
    assert len(ranges) == 6 + 2 * (seeds.MAX_RUN_SEED + 1)
    for (a, ra), (b, rb) in itertools.combinations(sorted(ranges.items(), key=lambda kv: kv[1].start), 2):
        assert ra.stop <= rb.start or rb.stop <= ra.start, f"{a} {ra} overlaps {b} {rb}"
    evaluation = [r for name, r in ranges.items() if "run seed" not in name]
    assert max(r.stop for r in evaluation) <= seeds.TRAINING_SEED_FLOOR  # whatever the run seed


def test_the_modules_draw_their_seeds_from_the_ranges():
    from tuning.study import HELDOUT_SEED_BASE
    from uav_marl.bench.harness import SEED_BASE
    from uav_marl.experiments.ceiling import CEILING_SEED_BASE
    from uav_marl.learn.imitation import demo_seeds
    from uav_marl.learn.improve import IMPROVE_SEED_BASE
    from uav_marl.learn.runs import EVAL_SEED_BASE, FINAL_SEED_BASE

    assert (SEED_BASE, EVAL_SEED_BASE, FINAL_SEED_BASE, HELDOUT_SEED_BASE, CEILING_SEED_BASE, IMPROVE_SEED_BASE) == (
        seeds.BENCHMARK_SEED_BASE, seeds.EVAL_SEED_BASE, seeds.FINAL_SEED_BASE, seeds.HELDOUT_SEED_BASE,
        seeds.CEILING_SEED_BASE, seeds.IMPROVE_SEED_BASE)
    ranges = seeds.seed_ranges()
    last = seeds.MAX_RUN_SEED
    assert set(demo_seeds(last, seeds.DEMO_SEED_STRIDE)) <= set(ranges[f"demonstrations of run seed {last}"])
    assert min(demo_seeds(1000, 1)) >= seeds.TRAINING_SEED_FLOOR
