"""Every episode seed range of the suite, in one place (``tests/test_seeds.py`` checks that no two
overlap, for every run seed up to ``MAX_RUN_SEED``).

An episode's seed fixes its world (``World.reset``); a controller's randomness is derived from the
method's name and the episode seed (``rollout.controller_seed``), and a training env copy ``i`` of
run seed ``s`` draws its episodes from the stream seeded ``s + i``, so neither is a range here.
"""

from __future__ import annotations

#: Benchmark, ``evaluate`` and tuning episodes: ``BENCHMARK_SEED_BASE + k``.
BENCHMARK_SEED_BASE = 10_000
#: Learning-curve evaluation seeds of a run: ``EVAL_SEED_BASE + k`` (fixed, disjoint from the rest).
EVAL_SEED_BASE = 20_000
#: A run's final evaluation: ``FINAL_SEED_BASE + k``.
FINAL_SEED_BASE = 21_000
#: The tuner's held-out episodes: ``HELDOUT_SEED_BASE + k``.
HELDOUT_SEED_BASE = 30_000
#: ``experiment ceiling``: ``CEILING_SEED_BASE + k``; its confirmation set ``CONFIRM_SEED_BASE + k``.
CEILING_SEED_BASE = 200_000
CONFIRM_SEED_BASE = 300_000
#: Demonstrations of run seed ``s``: ``DEMO_SEED_BASE + DEMO_SEED_STRIDE * s + k``, ``k < DEMO_SEED_STRIDE``.
DEMO_SEED_BASE = 1_000_000
DEMO_SEED_STRIDE = 100_000
#: The fitted-critic step's labelled episodes of run seed ``s``: ``IMPROVE_SEED_BASE + IMPROVE_SEED_STRIDE * s + k``.
IMPROVE_SEED_BASE = 5_000_000
IMPROVE_SEED_STRIDE = 100_000
#: The largest run seed whose demonstration seeds stay out of the labelling range. Above it (tuning
#: trials past the 40th, whose run seed is the trial number) they meet it: both are training data,
#: and every training seed is above every evaluation range, for any run seed.
MAX_RUN_SEED = (IMPROVE_SEED_BASE - DEMO_SEED_BASE) // DEMO_SEED_STRIDE - 1
#: Training seeds (demonstrations, labels) start here, above every evaluation range.
TRAINING_SEED_FLOOR = DEMO_SEED_BASE


def seed_ranges() -> dict[str, range]:
    """Each named range as the suite uses it by default (the widths its commands allow)."""
    out = {
        "benchmark, evaluate, tuning": range(BENCHMARK_SEED_BASE, EVAL_SEED_BASE),
        "learning-curve evaluation": range(EVAL_SEED_BASE, FINAL_SEED_BASE),
        "final evaluation": range(FINAL_SEED_BASE, HELDOUT_SEED_BASE),
        "tuning held-out": range(HELDOUT_SEED_BASE, HELDOUT_SEED_BASE + 10_000),
        "ceiling": range(CEILING_SEED_BASE, CONFIRM_SEED_BASE),
        "ceiling confirmation": range(CONFIRM_SEED_BASE, CONFIRM_SEED_BASE + 100_000),
    }
    for s in range(MAX_RUN_SEED + 1):
        first = DEMO_SEED_BASE + DEMO_SEED_STRIDE * s
        out[f"demonstrations of run seed {s}"] = range(first, first + DEMO_SEED_STRIDE)
        first = IMPROVE_SEED_BASE + IMPROVE_SEED_STRIDE * s
        out[f"labelled episodes of run seed {s}"] = range(first, first + IMPROVE_SEED_STRIDE)
    return out
