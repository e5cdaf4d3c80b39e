"""A clone of planner-filter that reads the claims, on demonstrations from Fig. 7's points as well.

``python research/ceiling/mixed_clone.py OUT_DIR [--seed S] [--train-episodes 640] [--point-episodes 20]
[--epochs 16]`` clones ``mappo-bc-planner-claims``'s network (its registered settings) on
``planner-filter``'s demonstrations of the training scenario (``--train-episodes``, the run seed's
first demonstration seeds, as ``uav-marl train`` takes them) and of each of Fig. 7's twelve points
(``--point-episodes`` each, the seeds after those), and writes ``OUT_DIR/policy.{pt,json}`` in the
shipped format and ``OUT_DIR/imitation.json`` (the clone's statistics, the teacher's rates per
setting, the seconds). Evaluate it with ``uav-marl evaluate --method mappo-bc-planner-claims --model
OUT_DIR/policy.json``.

The settings differ in their UAV counts, so the demonstrations are cloned as UAV episodes (each UAV's
200 steps of one episode, the order of the UAV episodes shuffled by the seed before the last tenth is
held out); the windows are the same size everywhere. Everything is held in memory (about 3 GB with
the defaults). Its rows and record are in ``results/ceiling/pilots/mixed-clone/``.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

METHOD = "mappo-bc-planner-claims"


def main() -> int:
    ap = argparse.ArgumentParser(description="clone planner-filter (claims read) on the training scenario and "
                                             "Fig. 7's twelve points")
    ap.add_argument("out", metavar="OUT_DIR", help="where policy.{pt,json} and imitation.json go")
    ap.add_argument("--seed", type=int, default=0, help="run seed: the demonstration seeds and the network's")
    ap.add_argument("--train-episodes", type=int, default=640, help="demonstrations of the training scenario")
    ap.add_argument("--point-episodes", type=int, default=20, help="demonstrations of each Fig. 7 point")
    ap.add_argument("--epochs", type=int, default=16, help="cloning epochs")
    a = ap.parse_args()
    for name in ("train_episodes", "point_episodes", "epochs"):
        if getattr(a, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(a, name)}")

    import dataclasses

    from uav_marl.bench.harness import PAPER_SCALES, PAPER_UAVS
    from uav_marl.common.threads import limit_threads
    from uav_marl.learn.imitation import Demonstrations, clone, collect_demonstrations, demo_seeds
    from uav_marl.learn.runs import RunSpec
    from uav_marl.learn.train import build_model, check_train_params, make_training_env, run_policy_meta
    from uav_marl.methods import registry
    from uav_marl.policy.predictors import export_policy
    from uav_marl.sim.config import SCENARIOS

    limit_threads(1)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    spec = RunSpec(METHOD, "train", seed=a.seed, timesteps=0, out=str(out))
    params = check_train_params(METHOD, {})
    config = spec.config()
    observe = registry.get(METHOD).eval_overrides()
    settings = [("train", config)] + [(f"{s}/{n}", SCENARIOS[s].replace(n_uavs=n, **observe))
                                      for s in PAPER_SCALES for n in PAPER_UAVS]
    counts = [a.train_episodes] + [a.point_episodes] * (len(settings) - 1)
    seeds = demo_seeds(a.seed, sum(counts))
    started = time.perf_counter()
    parts, teacher, first = [], {}, 0
    for (name, c), k in zip(settings, counts):
        demos = collect_demonstrations(params.teacher, c, seeds[first:first + k], progress=True)
        teacher[name] = {**demos.summary(), "episodes": k, "seeds": [seeds[first], seeds[first + k - 1]]}
        first += k
        e, t, n = demos.actions.shape  # (E, T, n, ...) -> UAV episodes (E n, T, 1, ...)
        parts.append(tuple(np.ascontiguousarray(np.swapaxes(x, 1, 2)).reshape(e * n, t, 1, *x.shape[3:])
                           for x in (demos.observations, demos.masks, demos.actions)))
        del demos
    demo_seconds = time.perf_counter() - started
    order = np.random.default_rng(a.seed).permutation(sum(len(p[2]) for p in parts))
    arrays = [np.concatenate([p[j] for p in parts])[order] for j in range(3)]
    del parts
    mixed = Demonstrations(params.teacher, list(range(len(order))), *arrays, seconds=demo_seconds)
    venv = make_training_env(config, METHOD, params)
    model = build_model(METHOD, venv, params, seed=a.seed)
    stats = clone(model.policy, mixed, a.epochs, params.bc_batch_size, params.bc_learning_rate, seed=a.seed,
                  progress=True)
    venv.close()
    meta = run_policy_meta(spec, config,
                           dataclasses.replace(params, bc_episodes=int(sum(counts)), bc_epochs=a.epochs), {})
    meta["run"] = (f"mixed-clone seed {a.seed}: {a.train_episodes} training-scenario and {a.point_episodes} "
                   "per Fig. 7 point demonstrations")
    export_policy(model.policy, out / "policy", meta)
    record = {"teacher": params.teacher, "settings": teacher, "demo_seconds": demo_seconds,
              "uav_episodes": int(len(order)), "clone": stats}
    (out / "imitation.json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {out / 'policy.json'}: held-out agreement {stats.get('val_accuracy', float('nan')):.3f}, "
          f"{demo_seconds:.0f} s of demonstrations, {stats['seconds']:.0f} s of cloning")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
