"""``uav-marl experiment ceiling``: every method beside the privileged references and the per-step
bound, on episodes no tuning has seen (beyond the paper).

Two grids on the seeds ``CEILING_SEED_BASE + k`` (used by no tuning, training or cloning): the
training scenario (``--train-episodes``, default 100) and Fig. 7's twelve points
(``--fig7-episodes``, default 30). Each writes ``episodes.csv`` (one row per episode, resumable),
``summary.csv`` and, for Fig. 7, ``fig7.png`` with the references drawn apart; ``tables.md`` holds
(``ceiling_tables``):

- per method: what it reads, both rates [95% interval], the share of the headroom it closes,
  ``(method - random) / (bound - random)`` on the observation rate, and its paired differences
  (same seeds) against A-CMOMMT and ACO;
- per Fig. 7 point: the bound, the references, the best contenders and their paired differences.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from uav_marl.bench.harness import PAPER_SCALES, PAPER_UAVS, HarnessError, available_methods, default_models
from uav_marl.common.seeds import CEILING_SEED_BASE  # noqa: E402  (every seed range: uav_marl.common.seeds)
from uav_marl.methods import registry
from uav_marl.sim.metrics import EXPLORATION_RATE, OBSERVATION_RATE
from uav_marl.sim.rollout import NATIVE_MODE

#: The paper's heuristics every method is paired with.
PAPER_HEURISTICS = ("acmommt", "aco")
RATES = (OBSERVATION_RATE, EXPLORATION_RATE)
#: What each built-in reference knows (any other reference: "the truth").
REFERENCE_READS = {"ref-bound": "the true targets, discs placed anew each step", "ref-truth": "the true targets",
                   "ref-indisc": "targets in the discs, perfect detection, 10-step memory",
                   "ref-indisc-m0": "targets in the discs now, perfect detection"}


def default_methods(learned: Sequence[str]) -> list[str]:
    """Every heuristic and reference, and the ``learned`` methods that have shipped models."""
    missing = [m for m in learned if not default_models(m)]
    if missing:
        raise HarnessError(f"no shipped model for {', '.join(missing)}; train one with 'uav-marl train --ship'")
    return [m for m in available_methods() if not registry.get(m).learned] + list(learned)


def what_it_reads(method: str) -> str:
    """A few words on the knowledge a method decides from (the tables' second column)."""
    spec = registry.get(method)
    if spec.reference:
        return f"PRIVILEGED: {REFERENCE_READS.get(method, 'the truth')}"
    overrides = spec.eval_overrides()
    belief = overrides.get("belief_filter", "none")
    if belief != "none" and (spec.defaults.get("belief") == "filter" or not spec.learned or
                             overrides.get("obs_filter")):
        return f"filtered belief ({belief})" + (", earlier neighbours' claims" if overrides.get("obs_claims") else "")
    return "the paper's maps" + (" (window)" if spec.learned else "")


def _label(method: str, mode: str) -> str:
    return method if mode == NATIVE_MODE else f"{method} [{mode}]"


def _fmt(value: float, digits: int = 3, sign: bool = False) -> str:
    import math

    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:+.{digits}f}" if sign else f"{value:.{digits}f}"


def _paired(rows, label: str, other: str, metric: str) -> dict:
    from uav_marl.bench.stats import paired_difference

    return paired_difference(rows[rows.label == label], rows[rows.label == other], metric)


def _diff_cell(d: dict) -> str:
    return f"{_fmt(d['difference'], sign=True)} [{_fmt(d['ci_low'], sign=True)}, {_fmt(d['ci_high'], sign=True)}]"


def _labelled(df):
    df = df.copy()
    df["label"] = [_label(m, a) for m, a in zip(df.method, df.action_mode)]
    return df


def training_table(rows, summary, focus: str = "planner-filter") -> list[str]:
    """Per method on the training scenario: reads, rates, headroom closed, paired differences
    against A-CMOMMT, ACO and ``focus`` (the best-observing heuristic) where it was run."""
    from uav_marl.bench.stats import markdown_table

    rows, s = _labelled(rows), _labelled(summary)
    by = {r.label: r for _, r in s.iterrows()}
    others = (*PAPER_HEURISTICS, focus) if focus in by else PAPER_HEURISTICS
    bound = by.get("ref-bound")
    floor = by.get("random")
    order = sorted(by, key=lambda lab: (not registry.get(by[lab].method).reference,
                                        -by[lab][f"{OBSERVATION_RATE}_mean"]))
    table = []
    for lab in order:
        r = by[lab]
        cells = [lab, what_it_reads(r.method), int(r.episodes)]
        for metric in RATES:
            cells.append("-" if r[f"{metric}_mean"] != r[f"{metric}_mean"] else  # NaN: not defined (ref-bound)
                         f"{_fmt(r[f'{metric}_mean'])} [{_fmt(r[f'{metric}_ci_low'])}, {_fmt(r[f'{metric}_ci_high'])}]")
        if bound is not None and floor is not None:
            span = bound[f"{OBSERVATION_RATE}_mean"] - floor[f"{OBSERVATION_RATE}_mean"]
            cells.append(_fmt((r[f"{OBSERVATION_RATE}_mean"] - floor[f"{OBSERVATION_RATE}_mean"]) / span, 2))
        else:
            cells.append("-")
        for other in others:
            for metric in RATES:
                cells.append("-" if lab == other or other not in by or lab == "ref-bound"
                             else _diff_cell(_paired(rows, lab, other, metric)))
        table.append(cells)
    header = ["method", "reads", "episodes", "observation rate", "exploration rate", "headroom closed",
              *[f"{'obs.' if m == OBSERVATION_RATE else 'expl.'} - {o}" for o in others for m in RATES]]
    return markdown_table(table, header)


def fig7_verdicts(rows, focus: str | None = None) -> list[dict]:
    """Per contender (no reference) and Fig. 7 point: its paired differences against A-CMOMMT and ACO
    on both rates; ``above``: every interval above 0, ``at_or_above``: every mean difference >= 0;
    the same against ``focus`` too (``focus_at_or_above``, ``focus_above``; the focus itself: None)."""
    rows = _labelled(rows)
    out = []
    labels = [lab for lab in dict.fromkeys(rows.label) if not registry.get(lab.split(" [")[0]).reference]
    for (scale, n), g in rows.groupby(["scenario", "n_uavs"], sort=True):
        for lab in labels:
            if lab in PAPER_HEURISTICS or lab not in set(g.label):
                continue
            diffs = {(o, m): _paired(g, lab, o, m) for o in PAPER_HEURISTICS if o in set(g.label) for m in RATES}
            verdict = {"scenario": scale, "n_uavs": int(n), "label": lab, "diffs": diffs,
                       "above": all(d["ci_low"] > 0 for d in diffs.values()),
                       "at_or_above": all(d["difference"] >= 0 for d in diffs.values()),
                       "focus_above": None, "focus_at_or_above": None}
            if focus is not None and focus in set(g.label) and lab != focus:
                against = [_paired(g, lab, focus, m) for m in RATES]
                verdict["focus_above"] = verdict["above"] and all(d["ci_low"] > 0 for d in against)
                verdict["focus_at_or_above"] = verdict["at_or_above"] and all(d["difference"] >= 0 for d in against)
            out.append(verdict)
    return out


def fig7_tables(rows, summary, focus: str = "planner-filter") -> list[str]:
    """Per Fig. 7 point: the bound, the references, ``focus`` and the paper's heuristics; then, per
    contender, at how many points it is at or above both paper heuristics on both rates."""
    from uav_marl.bench.stats import markdown_table

    s = _labelled(summary)
    show = [lab for lab in ("ref-bound", "ref-truth", "ref-indisc", "ref-indisc-m0", focus, *PAPER_HEURISTICS)
            if lab in set(s.label)]
    verdicts = fig7_verdicts(rows, focus)
    table = []
    for (scale, n), g in s.groupby(["scenario", "n_uavs"], sort=True):
        by = {r.label: r for _, r in g.iterrows()}
        cells = [scale, int(n)]
        for lab in show:
            r = by.get(lab)
            cells.append("-" if r is None else
                         f"{_fmt(r[f'{OBSERVATION_RATE}_mean'])} / {_fmt(r[f'{EXPLORATION_RATE}_mean'])}")
        v = next((v for v in verdicts if v["label"] == focus and v["scenario"] == scale and v["n_uavs"] == n), None)
        for o in PAPER_HEURISTICS:
            cells.append("-" if v is None or (o, OBSERVATION_RATE) not in v["diffs"] else
                         f"{_fmt(v['diffs'][(o, OBSERVATION_RATE)]['difference'], sign=True)} / "
                         f"{_fmt(v['diffs'][(o, EXPLORATION_RATE)]['difference'], sign=True)}")
        table.append(cells)
    lines = markdown_table(table, ["scale", "UAVs", *[f"{lab}: obs. / expl." for lab in show],
                                   *[f"{focus} - {o}: obs. / expl." for o in PAPER_HEURISTICS]])
    counts = {}
    for v in verdicts:
        c = counts.setdefault(v["label"], [0, 0, 0, 0, 0])
        c[0] += v["above"]
        c[1] += v["at_or_above"]
        c[2] += 1
        c[3] += bool(v["focus_at_or_above"])
        c[4] += bool(v["focus_above"])
    lines += ["", "Per contender, the Fig. 7 points where it is at or above both A-CMOMMT and ACO on both rates "
              f"(paired by seed): every mean difference >= 0, and every 95% interval above 0; then the same "
              f"against {focus} as well:", ""]

    def versus_focus(lab, c, k):
        return "-" if lab == focus else f"{c[k]} / {c[2]}"

    lines += markdown_table([[lab, f"{c[1]} / {c[2]}", f"{c[0]} / {c[2]}", versus_focus(lab, c, 3),
                              versus_focus(lab, c, 4)] for lab, c in
                             sorted(counts.items(), key=lambda kv: (-kv[1][1], -kv[1][0]))],
                            ["method", "at or above (means)", "above (intervals)", f"and {focus} (means)",
                             f"and {focus} (intervals)"])
    return lines


def ceiling_tables(root: Path, focus: str = "planner-filter") -> list[str]:
    """``tables.md`` of a ceiling run folder (``train/`` and ``fig7/``)."""
    import pandas as pd

    from uav_marl.bench.store import read_rows

    lines = ["<!-- generated by uav-marl experiment ceiling -->", ""]
    if (root / "train" / "summary.csv").exists():
        lines += ["### Training scenario (20x20, 5 UAVs, 7 targets)", "",
                  "Mean [95% interval]; headroom closed = (method - random) / (ref-bound - random) on the "
                  "observation rate; differences paired by episode seed, mean [95% bootstrap interval].", ""]
        lines += training_table(read_rows(root / "train" / "episodes.csv"), pd.read_csv(root / "train" / "summary.csv"))
        lines.append("")
    if (root / "fig7" / "summary.csv").exists():
        lines += ["### Fig. 7's twelve points: observation / exploration rate", ""]
        lines += fig7_tables(read_rows(root / "fig7" / "episodes.csv"), pd.read_csv(root / "fig7" / "summary.csv"),
                             focus)
        lines.append("")
    return lines


def ceiling_section(root: Path) -> list[str]:
    """``results/README.md``'s section: the training scenario's table (``training_table``) and a
    link to the whole of ``ceiling/tables.md``."""
    import pandas as pd

    from uav_marl.bench.store import read_rows

    lines = ["## Beyond the paper: the ceiling (privileged references and the per-step bound)", ""]
    train = root / "ceiling" / "train"
    if not (train / "summary.csv").exists():
        return lines + ["Not run yet (`uav-marl experiment ceiling --out results/ceiling`).", ""]
    lines += ["Training scenario, seeds no tuning has seen. References (`ref-*`) read the truth and are not "
              "contenders; headroom closed = (method - random) / (ref-bound - random) on the observation rate; "
              "differences against A-CMOMMT, ACO and planner-filter (the best-observing heuristic) are paired "
              "by episode seed, mean [95% bootstrap interval].", ""]
    lines += training_table(read_rows(train / "episodes.csv"), pd.read_csv(train / "summary.csv"))
    lines += ["", "Fig. 7's twelve points with the references: [ceiling/tables.md](ceiling/tables.md), "
              "![Fig. 7 with the references](ceiling/fig7/fig7.png)", ""]
    return lines


def ceiling_command(args) -> None:
    from uav_marl.bench.commands import check_episode_flags, method_tasks
    from uav_marl.bench.plots import plot_fig7
    from uav_marl.bench.runner import run_tasks
    from uav_marl.bench.stats import summarize
    from uav_marl.bench.store import read_rows, rows_of, write_atomic
    from uav_marl.sim.config import SCENARIOS

    for flag, episodes in (("--train-episodes", args.train_episodes), ("--fig7-episodes", args.fig7_episodes)):
        if episodes < 0:
            raise HarnessError(f"{flag} must be >= 0 (0: skip that grid), got {episodes}")
        if episodes:
            check_episode_flags(episodes, args.seed, args.jobs)
    methods = args.methods or default_methods(args.learned)
    out = Path(args.out)
    grids = {"train": (["train"], [SCENARIOS["train"].n_uavs], args.train_episodes),
             "fig7": (list(args.scales), list(args.uavs), args.fig7_episodes)}
    for name, (scales, uavs, episodes) in grids.items():
        if episodes == 0:
            continue
        tasks = [t for m in methods for s in scales
                 for t in method_tasks(m, s, uavs, episodes, args.seed, action_modes=args.action_modes)]
        csv = out / name / "episodes.csv"
        run_tasks(tasks, csv, jobs=args.jobs, desc=f"ceiling {name}", scheduler=args.scheduler)
        summary = summarize(rows_of(tasks, read_rows(csv)))
        write_atomic(out / name / "summary.csv", summary.to_csv(index=False, float_format="%.6g", lineterminator="\n"))
        if name == "fig7":
            plot_fig7(summary, out / name / "fig7.png", scales=scales)
    write_atomic(out / "tables.md", "\n".join(ceiling_tables(out)) + "\n")
    print(f"wrote {out / 'tables.md'}")


def add_arguments(p) -> None:
    from uav_marl.bench.commands import add_scheduler_flag
    from uav_marl.sim.rollout import ACTION_MODES

    learned = registry.names("learned")
    p.add_argument("--methods", nargs="+", default=None, choices=registry.names(),
                   help="default: every heuristic and reference, and --learned")
    p.add_argument("--learned", nargs="+", default=["mappo-fpi-aco"], choices=learned,
                   help="learned methods added to the default methods (their shipped seeds)")
    p.add_argument("--action-modes", nargs="+", default=["spread"], choices=ACTION_MODES,
                   help="how learned methods pick actions")
    p.add_argument("--train-episodes", type=int, default=100, help="episodes on the training scenario (0: none)")
    p.add_argument("--fig7-episodes", type=int, default=30, help="episodes per Fig. 7 point (0: none)")
    p.add_argument("--scales", nargs="+", default=list(PAPER_SCALES), choices=list(PAPER_SCALES),
                   help="Fig. 7's scales")
    p.add_argument("--uavs", type=int, nargs="+", default=list(PAPER_UAVS), help="Fig. 7's UAV counts")
    p.add_argument("--seed", type=int, default=CEILING_SEED_BASE, help="first episode seed")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (capped at the cores)")
    p.add_argument("--out", default="runs/ceiling", help="the committed results: results/ceiling")
    add_scheduler_flag(p)
    p.set_defaults(func=ceiling_command)
