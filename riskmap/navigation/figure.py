"""The navigation figure: one planning problem's paths over several costmaps of one frame,
with the true people drawn (Table 4's example of a problem that passes a person).

Each panel shows one map in the costmap colours of :func:`riskmap.costmap.io.figure.cost_rgb`
(free white, decay yellow to red, inscribed dark red, lethal black, unknown grey), the path
planned on it, the start and the goal; the true people's cells are outlined in magenta on
every panel, so what each map made the planner do can be compared at a glance. Axes are world
metres; the view is cropped to the problem.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from riskmap.costmap.geometry import GridSpec  # noqa: E402
from riskmap.costmap.io.figure import cost_colorbar, cost_rgb  # noqa: E402
from riskmap.utils.atomic import atomic_path  # noqa: E402

PATH_COLOR = "tab:blue"
PERSON_EDGE = "magenta"


def write_paths_figure(path: str | os.PathLike, grid: GridSpec, maps: dict[str, np.ndarray],
                       paths: dict[str, np.ndarray | None], persons: np.ndarray,
                       start: tuple[int, int], goal: tuple[int, int], title: str = "",
                       margin_m: float = 2.5, distances: dict[str, float] | None = None
                       ) -> Path:
    """One panel per map (``maps``: name -> uint8 costmap on ``grid``) with the path planned
    on it (``paths``: name -> (N, 2) cells, None when none was found), the true people's
    cells (bool ``persons``), the start and goal cells; ``distances``: the minimum distance
    to a true person of each path (m), for the panel titles. A PNG, written atomically."""
    cells = [np.asarray(start), np.asarray(goal)]
    cells += [np.asarray(p) for p in paths.values() if p is not None]
    ys, xs = np.nonzero(persons)
    if len(ys):
        cells.append(np.column_stack([ys, xs]))
    allc = np.concatenate([c.reshape(-1, 2) for c in cells])
    pad = int(round(margin_m / grid.resolution))
    r0, c0 = np.maximum(allc.min(axis=0) - pad, 0)
    r1, c1 = np.minimum(allc.max(axis=0) + pad + 1, grid.shape)
    extent = grid.box_extent((r0, r1, c0, c1))

    def world(cells_rc):
        cells_rc = np.asarray(cells_rc, float).reshape(-1, 2)
        return grid.centre_xy(cells_rc[:, 0], cells_rc[:, 1])

    n = len(maps)
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n + 0.8, 4.0), dpi=120, squeeze=False)
    for ax, (name, costs) in zip(axes[0], maps.items()):
        ax.imshow(cost_rgb(costs[r0:r1, c0:c1]), origin="lower", extent=extent,
                  interpolation="nearest")
        if persons[r0:r1, c0:c1].any():
            ax.contour(np.linspace(extent[0], extent[1], c1 - c0),
                       np.linspace(extent[2], extent[3], r1 - r0),
                       persons[r0:r1, c0:c1].astype(float), levels=[0.5],
                       colors=PERSON_EDGE, linewidths=1.5)
        p = paths.get(name)
        if p is not None:
            x, y = world(p)
            ax.plot(x, y, "-", color=PATH_COLOR, lw=2)
        for cell, marker, label in ((start, "o", "start"), (goal, "*", "goal")):
            x, y = world([cell])
            ax.plot(x, y, marker, color=PATH_COLOR, mec="black", ms=9 if marker == "*" else 6,
                    label=label)
        sub = name if p is not None else f"{name}: no path"
        if distances and name in distances and np.isfinite(distances[name]):
            sub += f"\nmin. distance to a person {distances[name]:.2f} m"
        ax.set_title(sub, fontsize=9)
        ax.set_xlabel("x [m]", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("y [m]", fontsize=8)
    axes[0][0].plot([], [], "-", color=PERSON_EDGE, label="true person")
    axes[0][0].legend(fontsize=7, loc="upper left")
    cost_colorbar(fig, ax=list(axes[0]), fraction=0.025, pad=0.02, fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path
