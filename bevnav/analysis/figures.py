"""Figures of evaluation results (matplotlib, imported only when a figure is drawn)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from bevnav.evaluate import EpisodeResult


#: colours a figure's PNG keeps: plots of lines and flat areas lose nothing visible at 128, and
#: the file is about a quarter of matplotlib's RGBA PNG (the tracked figures are most of the tree)
PNG_COLOURS = 128


def save_png(fig, path, dpi: int = 100) -> None:
    """Write the matplotlib figure ``fig`` to ``path`` as a palette PNG of :data:`PNG_COLOURS`
    colours (Pillow's median cut, which matplotlib already depends on)."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    image = Image.open(buf).convert("RGB").quantize(colors=PNG_COLOURS, method=Image.Quantize.MEDIANCUT)
    image.save(path, format="PNG", optimize=True)


def plot_trajectories(episodes: list[EpisodeResult], world, path, title: str = "") -> None:
    """Top-down map of the world with every episode's path, coloured by outcome."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    from bevnav.sim.scenario import load_scenario  # the simulator, only for a trajectory figure

    sc = load_scenario(world)
    fig, ax = plt.subplots(figsize=(7, 7 * (sc.extent[3] - sc.extent[2]) / (sc.extent[1] - sc.extent[0]) + 0.5))
    def box_patch(b, **kw):
        c, s = math.cos(b[2]), math.sin(b[2])
        corners = [(b[0] + c * dx * b[3] - s * dy * b[4], b[1] + s * dx * b[3] + c * dy * b[4])
                   for dx, dy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        return Polygon(corners, closed=True, **kw)

    for b in sc.boxes:
        if b[5] < 0.4:  # what the robot can hit
            ax.add_patch(box_patch(b, color="0.35"))
    for cy in sc.cylinders:
        ax.add_patch(Circle(cy[:2], cy[2], color="0.35"))
    for e in episodes:  # every episode's random boxes, faintly
        for b in e.boxes or []:
            ax.add_patch(box_patch(b, color="tab:brown", alpha=0.15))
    colours = {"success": "tab:green", "collision": "tab:red", "timeout": "tab:orange"}
    for e in episodes:
        kind = "success" if e.success else "collision" if e.collision else "timeout"
        t = np.asarray(e.trajectory)
        if len(t):
            ax.plot(t[:, 0], t[:, 1], color=colours[kind], lw=1, alpha=0.7)
            ax.plot(*t[0], "o", color=colours[kind], ms=3)
            ax.plot(*t[-1], "x" if kind == "collision" else ".", color=colours[kind], ms=5)
        if e.goal is not None:  # the goal, joined to where the episode ended
            ax.plot(*e.goal, "*", color=colours[kind], ms=7, mec="k", mew=0.4)
            if len(t) and kind != "success":
                ax.plot([t[-1][0], e.goal[0]], [t[-1][1], e.goal[1]], ":", color=colours[kind], lw=0.6)
    for k, c in colours.items():
        ax.plot([], [], color=c, label=f"{k} ({sum(1 for e in episodes if (e.success if k == 'success' else e.collision if k == 'collision' else e.timeout))})")
    ax.set(xlim=sc.extent[:2], ylim=sc.extent[2:], aspect="equal", xlabel="x (m)", ylabel="y (m)", title=title)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    save_png(fig, path)
    plt.close(fig)
