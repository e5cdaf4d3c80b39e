"""Aggregates from the episode rows: IQM, bootstrap and two-stage (stratified) intervals, summaries."""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from uav_marl.bench.harness import GROUP_FIELDS, METRICS
from uav_marl.bench.store import write_atomic


# ---------------------------------------------------------------------------------- aggregates
def iqm(values: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% (rliable's recommendation)."""
    values = np.sort(np.asarray(values, dtype=np.float64))
    n = len(values)
    if n == 0:
        return float("nan")
    lo, hi = int(np.floor(0.25 * n)), int(np.ceil(0.75 * n))
    return float(values[lo:hi].mean()) if hi > lo else float(values.mean())


def stratified_interval(groups: Sequence[np.ndarray], level: float = 0.95, resamples: int = 2000,
                        seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean over runs (training seeds) and their episodes.

    Each resample draws the runs with replacement, then each drawn run's episodes with
    replacement (a two-stage bootstrap), so the interval carries the variance between runs as
    well as between episodes; with one run it is the plain bootstrap over episodes. rliable's
    ``StratifiedBootstrap`` resamples within tasks but has no second stage over runs, and scipy's
    ``bootstrap`` has no hierarchy; this is the few lines that do it, vectorised.
    """
    groups = [np.asarray(g, dtype=np.float64) for g in groups if len(g)]
    if not groups:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    n_runs = len(groups)
    sizes = np.array([len(g) for g in groups])
    width = sizes.max()
    table = np.full((n_runs, width), np.nan)
    for k, g in enumerate(groups):
        table[k, : len(g)] = g
    runs = rng.integers(0, n_runs, (resamples, n_runs))  # (R, n_runs)
    picks = (rng.random((resamples, n_runs, width)) * sizes[runs][..., None]).astype(np.int64)
    values = table[runs[..., None], picks]  # (R, n_runs, width): episodes of each drawn run
    means = values.mean(axis=(1, 2))  # runs weigh equally, whatever their episode counts
    alpha = (1 - level) / 2
    return float(np.quantile(means, alpha)), float(np.quantile(means, 1 - alpha))


def bootstrap_ci(values: np.ndarray, level: float = 0.95, resamples: int = 2000, seed: int = 0):
    """Percentile bootstrap interval of the mean (one run)."""
    return stratified_interval([np.asarray(values)], level, resamples, seed)


def paired_difference(a, b, metric: str, on: Sequence[str] = ("scenario", "n_uavs", "seed")) -> dict[str, float]:
    """``a - b`` on ``metric``, paired by episode (the ``on`` columns; every method meets the same
    episode on the same seed): each side's rows are first averaged over its runs (a learned
    method's training seeds), in order of first appearance. The mean of each side over the pairs,
    the mean difference and its 95% percentile bootstrap interval, the number of pairs."""
    on = list(on)
    left = a.groupby(on, sort=False)[metric].mean().reset_index()
    right = b.groupby(on, sort=False)[metric].mean().reset_index()
    paired = left.merge(right, on=on, suffixes=("_a", "_b")).dropna()
    diff = (paired[f"{metric}_a"] - paired[f"{metric}_b"]).to_numpy(dtype=np.float64)
    lo, hi = bootstrap_ci(diff) if len(diff) else (float("nan"), float("nan"))
    return {"a": float(paired[f"{metric}_a"].mean()), "b": float(paired[f"{metric}_b"].mean()),
            "difference": float(diff.mean()) if len(diff) else float("nan"), "ci_low": lo, "ci_high": hi,
            "pairs": len(diff)}


def summarize(df, metrics: Iterable[str] = METRICS):
    """One row per setting (``GROUP_FIELDS``): episodes, runs, then mean / std / ci_low / ci_high /
    iqm per metric. A learned method's rows are pooled over its runs (training seeds), the interval
    from the two-stage bootstrap; action modes are never mixed."""
    import pandas as pd

    groups = list(GROUP_FIELDS)
    out = []
    if df.empty:
        return pd.DataFrame(columns=groups + ["episodes", "runs"])
    for key, g in df.groupby(groups, sort=True):
        row = dict(zip(groups, key))
        row["episodes"] = len(g)
        row["runs"] = g["run"].nunique()
        by_run = [r for _, r in g.groupby("run")]
        for metric in metrics:
            v = g[metric].to_numpy(dtype=np.float64)
            ok = ~np.isnan(v)
            lo, hi = stratified_interval([r[metric].to_numpy(dtype=np.float64)[~np.isnan(r[metric].to_numpy(
                dtype=np.float64))] for r in by_run])
            row[f"{metric}_mean"] = v[ok].mean() if ok.any() else float("nan")
            row[f"{metric}_std"] = v[ok].std(ddof=1) if ok.sum() > 1 else 0.0
            row[f"{metric}_ci_low"] = lo
            row[f"{metric}_ci_high"] = hi
            row[f"{metric}_iqm"] = iqm(v[ok])
        out.append(row)
    return pd.DataFrame(out)


def markdown_table(rows: list[list], header: list[str]) -> list[str]:
    """A Markdown table (lines) of ``rows`` under ``header``."""
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + [
        "| " + " | ".join(str(v) for v in row) + " |" for row in rows]


def write_summary(df, path: str | Path) -> None:
    write_atomic(path, summarize(df).to_csv(index=False, float_format="%.6g", lineterminator="\n"))
