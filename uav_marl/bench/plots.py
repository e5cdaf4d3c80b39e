"""Fig. 7 and the figure writer shared by every command that plots."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from uav_marl.bench.harness import PAPER_SCALES
from uav_marl.methods import registry
from uav_marl.sim.config import SCENARIOS
from uav_marl.sim.rollout import NATIVE_MODE


def method_label(method: str, params: str, action_mode: str) -> str:
    """``method``, ``method [mode]`` for learned methods; tuned parameters add their tag."""
    shipped = params.startswith(("train-", "zip-", "model-"))
    label = method if params == "default" or shipped else f"{method} ({params})"
    return label if action_mode == NATIVE_MODE else f"{label} [{action_mode}]"


def plot_fig7(summary, path: str | Path, scales: Sequence[str] = PAPER_SCALES) -> Path:
    """Fig. 7: observation and exploration rate against UAV count, one line per method (and
    action mode), 95% interval bands, ticks at the UAV counts that were run. The privileged
    references (registry kind ``reference``) are drawn apart: grey dotted lines without bands, the
    per-step bound black."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scales = [s for s in scales if s in set(summary["scenario"])]
    fig, axes = plt.subplots(2, max(len(scales), 1), figsize=(4.2 * max(len(scales), 1) + 2.2, 6.6), squeeze=False)
    handles: dict[str, Any] = {}
    # One colour per line across the panels (tab20 beyond ten); heuristics solid squares, learned dashed circles.
    def kind(method: str) -> str:
        return registry.get(method).kind if method in registry.REGISTRY else "heuristic"

    labels = list(dict.fromkeys(method_label(m, p, a) for m, p, a in
                                zip(summary["method"], summary["params"], summary["action_mode"])
                                if kind(m) != "reference"))
    cmap = plt.get_cmap("tab10" if len(labels) <= 9 else "tab20")
    palette = [cmap(k) for k in range(cmap.N) if k not in ((7,) if cmap.N == 10 else (14, 15))]  # grey: references'
    colors = {label: palette[k % len(palette)] for k, label in enumerate(labels)}
    references = list(dict.fromkeys(m for m in summary["method"] if kind(m) == "reference"))
    greys = {m: (0.0, 0.0, 0.0) if m == "ref-bound" else plt.get_cmap("Greys")(0.75 - 0.4 * k / max(len(references), 1))
             for k, m in enumerate(references)}
    for col, scale in enumerate(scales):
        sub = summary[summary["scenario"] == scale]
        for row, metric in enumerate(("observation_rate", "exploration_rate")):
            ax = axes[row, col]
            for (method, params, mode), g in sub.groupby(["method", "params", "action_mode"], sort=False):
                g = g.sort_values("n_uavs")
                label = method_label(method, params, mode)
                if kind(method) == "reference":
                    if g[f"{metric}_mean"].notna().any():
                        (line,) = ax.plot(g["n_uavs"], g[f"{metric}_mean"], marker="^", linestyle=":",
                                          label=label, color=greys[method], linewidth=1.6)
                        handles.setdefault(label, line)
                    continue
                learned = kind(method) == "learned"
                (line,) = ax.plot(g["n_uavs"], g[f"{metric}_mean"], marker="o" if learned else "s",
                                  linestyle="--" if learned else "-", label=label, color=colors[label])
                ax.fill_between(g["n_uavs"], g[f"{metric}_ci_low"], g[f"{metric}_ci_high"], alpha=0.15,
                                color=line.get_color())
                handles.setdefault(label, line)
            cfg = SCENARIOS[scale]
            ax.set_title(f"{cfg.width}x{cfg.height}, {cfg.n_targets} targets", fontsize=10)
            ax.set_xticks(sorted(set(sub["n_uavs"])))
            ax.set_xlabel("number of UAVs")
            ax.set_ylabel("average observation rate" if row == 0 else "average exploration rate")
            ax.grid(alpha=0.3)
    fig.legend(list(handles.values()), list(handles), loc="center right", fontsize=8, frameon=False,
               handlelength=3, title="solid: heuristics\ndashed: learned\ndotted: references\n(read the truth)",
               title_fontsize=8)
    fig.suptitle("Fig. 7: mean over episodes (and training seeds), bands = 95% bootstrap intervals", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1 - 2.0 / fig.get_figwidth(), 0.96))
    return save_figure(fig, path, dpi=110)


def save_figure(fig, path: str | Path, dpi: int = 100) -> Path:
    """Save a matplotlib figure to a temporary file beside ``path``, rename it into place, close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
    tmp.replace(path)
    return path
