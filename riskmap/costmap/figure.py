"""The comparison figure (the paper's Fig. 2): classic vs semantic costmap, side by side."""

from __future__ import annotations

import io
import math
import os
from pathlib import Path

import numpy as np

from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.io import atomic_write_bytes


def _rgb(costs: np.ndarray) -> np.ndarray:
    """costmap_2d costs -> RGB float image: free white, decay via a colour map, lethal black,
    inscribed dark red, unknown grey."""
    from matplotlib import colormaps

    cmap = colormaps["YlOrRd"]
    rgb = cmap(np.clip(costs.astype(np.float64) / 252.0, 0, 1))[..., :3]
    rgb[costs == 0] = 1.0
    rgb[costs == 253] = (0.45, 0.0, 0.1)
    rgb[costs == 254] = 0.0
    rgb[costs == 255] = 0.6
    return rgb


def write_comparison_figure(path: str | os.PathLike, grid: GridSpec, classic: np.ndarray,
                            semantic: np.ndarray, robot=None, humans=(), title: str = ""
                            ) -> Path:
    """PNG of the classic (left) and semantic (right) costmaps with the robot as '+'.

    ``robot``: (x, y, yaw) in world metres/radians or None; ``humans``: objects with x, y and
    optional motion (drawn as arrows).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 5.4), constrained_layout=True)
    for ax, costs, name in ((axes[0], classic, "classic: one margin for every obstacle"),
                            (axes[1], semantic, "semantic: margin per safety class")):
        ax.imshow(_rgb(costs), origin="lower", extent=grid.extent, interpolation="nearest")
        if robot is not None:
            x, y, yaw = robot
            ax.plot([x], [y], marker="+", color="tab:blue", markersize=16, mew=3)
            ax.arrow(x, y, 0.5 * math.cos(yaw), 0.5 * math.sin(yaw), color="tab:blue",
                     width=0.03, length_includes_head=True)
        for h in humans:
            ax.plot([h.x], [h.y], marker="o", color="tab:purple", markersize=5)
            m = h.motion(1.0) if hasattr(h, "motion") else None
            if m is not None and m[0] > 0:
                speed, hd = m
                ax.arrow(h.x, h.y, 0.6 * math.cos(hd), 0.6 * math.sin(hd), color="tab:purple",
                         width=0.03, length_includes_head=True)
        ax.set_title(name)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    if title:
        fig.suptitle(title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
