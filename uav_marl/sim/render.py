"""Frames like the paper's Fig. 5: target-probability and search-status heatmaps, UAVs and targets.

The team view (``render_agent=None``) shows, per cell, ``P`` of the UAV whose information there
is the most recent, and the max over UAVs of ``E / t``; with ``render_agent="uav_k"`` the maps are
that UAV's own. UAVs are white triangles with
their sensing discs, targets red crosses; the title carries the step and the metrics so far.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np


def team_maps(world, agent: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(P, E / t)`` maps ``(W, H)``: one UAV's own (``agent``), or the team view: per cell the
    belief of the UAV that sensed it most recently, and the max over UAVs of ``E / t``."""
    t = max(world.t, 1)
    prob = world.probability()
    status = world.search_status / float(t)
    if agent is None:
        latest = np.argmax(world.search_status, axis=0)[None]
        return np.take_along_axis(prob, latest, 0)[0], status.max(axis=0)
    return prob[agent], status[agent]


class Renderer:
    """Frames of one episode: ``world`` is a ``uav_marl.sim.world.WorldCopy`` (the env's, or copy ``k``
    of the rollout's world); ``render_agent`` ``"uav_k"`` draws that UAV's own maps."""

    def __init__(self, world, render_agent: str | None = None, fps: int = 5):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.world, self.render_agent, self.fps = world, render_agent, fps
        self.agent = None if render_agent is None else int(render_agent.rsplit("_", 1)[1])
        c = world.config
        from matplotlib.lines import Line2D

        self.figure = Figure(figsize=(9.6, 4.9), dpi=80)
        self.canvas = FigureCanvasAgg(self.figure)
        self.axes = self.figure.subplots(1, 2, gridspec_kw={"wspace": 0.45})
        extent = (-0.5, c.width - 0.5, -0.5, c.height - 0.5)
        blank = np.zeros((c.height, c.width))
        self.images = []
        for ax, title, cmap in zip(
            self.axes, ("target probability P", "search status E / t"), ("viridis", "magma")
        ):
            img = ax.imshow(blank, origin="lower", extent=extent, vmin=0, vmax=1, cmap=cmap)
            bar = self.figure.colorbar(img, ax=ax, fraction=0.046, pad=0.03)
            bar.ax.tick_params(labelsize=7)
            ax.set_title(title, fontsize=9)
            ax.set_xlabel("x (cells)", fontsize=8)
            ax.set_ylabel("y (cells)", fontsize=8)
            ax.set_xlim(extent[0], extent[1])
            ax.set_ylim(extent[2], extent[3])
            ax.tick_params(labelsize=7)
            self.images.append(img)
        self._artists: list = []
        self._window = None
        handles = [Line2D([], [], marker="^", color="w", mec="k", ls="", ms=7, label="UAV"),
                   Line2D([], [], marker="x", color="r", mew=2, ls="", ms=7, label="target"),
                   Line2D([], [], color="0.55", lw=1.2, label="sensing disc")]
        if render_agent is not None:
            handles.insert(1, Line2D([], [], marker="^", color="c", mec="k", ls="", ms=9,
                                     label=f"{render_agent} (its maps)"))
        self.figure.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False,
                           facecolor="0.5")
        self.figure.subplots_adjust(bottom=0.2, top=0.86, left=0.07, right=0.95)

    def draw(self, caption: str | None = None) -> np.ndarray:
        """The frame of the world's current step (RGB ``uint8``); ``caption`` a line above it."""
        from matplotlib.patches import Circle

        world, agent, c = self.world, self.agent, self.world.config
        for artist in self._artists:
            artist.remove()
        self._artists = []
        prob, status = team_maps(world, agent)
        # Maps are indexed [x, y]; imshow wants [row = y, col = x].
        self.images[0].set_data(prob.T)
        self.images[1].set_data(status.T)
        uavs, targets = world.uav_positions, world.target_cells
        for ax in self.axes:
            self._artists += ax.plot(uavs[:, 0], uavs[:, 1], "w^", ms=7, mec="k")
            if agent is not None:
                self._artists += ax.plot(uavs[agent, 0], uavs[agent, 1], "c^", ms=9, mec="k")
            self._artists += ax.plot(targets[:, 0], targets[:, 1], "rx", ms=7, mew=2)
            for x, y in uavs:
                circle = Circle((x, y), c.sensing_radius, fill=False, ec="w", lw=0.6, alpha=0.7)
                ax.add_patch(circle)
                self._artists.append(circle)
        m = world.metrics()
        view = self.render_agent or "team view"
        caption = f"{caption}\n" if caption else ""
        self._artists.append(
            self.figure.suptitle(
                f"{caption}step {world.t}/{c.max_steps}   observation rate {m['observation_rate']:.3f}"
                f"   exploration rate {m['exploration_rate']:.3f}   [{view}]",
                fontsize=9,
            )
        )
        self.canvas.draw()
        frame = np.asarray(self.canvas.buffer_rgba())[..., :3].copy()
        return frame

    def show(self) -> None:
        """Human mode: a matplotlib window where an interactive backend exists, else nothing."""
        import matplotlib
        import matplotlib.pyplot as plt

        if "agg" in matplotlib.get_backend().lower():
            return
        if self._window is None:
            self._window = plt.figure("uav-marl")
        self._window.clf()
        self._window.figimage(np.asarray(self.canvas.buffer_rgba()))
        plt.pause(1.0 / self.fps)

    def close(self) -> None:
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window)
            self._window = None


def gif_frame(frame: np.ndarray):
    """One RGB frame as a 256-colour palette image (what a GIF stores): a third of the RGB array's
    memory, so an episode's frames can be held until they are written."""
    from PIL import Image

    return Image.fromarray(frame).quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)


def save_gif(frames: Sequence, path: str | Path, fps: int = 5) -> Path:
    """Write frames (uint8 ``(H, W, 3)`` arrays or ``gif_frame`` images) as an animated GIF, atomically."""
    from PIL import Image

    path = Path(path)
    if not frames:
        raise ValueError("no frames to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [f if isinstance(f, Image.Image) else Image.fromarray(f) for f in frames]
    tmp = path.with_name(path.name + ".tmp")
    images[0].save(
        tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0
    )
    tmp.replace(path)
    return path
