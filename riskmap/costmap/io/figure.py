"""The comparison figure (the paper's Fig. 2): classic vs semantic costmap, side by side.

Costs use one colour scale in both panels (colour bar: the inflation decay 1..252, free white,
inscribed dark red, unknown grey). Obstacle cells are filled with their safety class's colour
(:func:`riskmap.utils.colors.safety_colors`) and outlined in black; a line of the same
colour marks how far each class's margin reaches (its inflation radius in the semantic
map, the single classic radius in the classic map), so the class-dependent margins can be
told apart at a glance.
"""

from __future__ import annotations

import io
import math
import os
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from matplotlib import colormaps, patheffects
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.legend_handler import HandlerTuple
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from scipy.ndimage import distance_transform_edt

from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.master import class_costs
from riskmap.costmap.params import DEFAULT_CLASS
from riskmap.costmap.types import CostmapFrame, floor_pose
from riskmap.utils.atomic import write_bytes
from riskmap.utils.colors import safety_colors

COST_CMAP = "YlOrRd"
FREE_RGB = (1.0, 1.0, 1.0)
INSCRIBED_RGB = (0.45, 0.0, 0.1)
LETHAL_RGB = (0.0, 0.0, 0.0)  # obstacle cells without a class (e.g. laser points)
UNKNOWN_RGB = (0.6, 0.6, 0.6)
ROBOT_COLOR = "tab:blue"
PERSON_COLOR = "tab:purple"


def cost_rgb(costs: np.ndarray) -> np.ndarray:
    """costmap_2d costs -> RGB float image: free white, decay via the colour map, lethal black,
    inscribed dark red, unknown grey."""
    cmap = colormaps[COST_CMAP]
    rgb = cmap(np.clip(costs.astype(np.float64) / 252.0, 0, 1))[..., :3]
    rgb[costs == 0] = FREE_RGB
    rgb[costs == 253] = INSCRIBED_RGB
    rgb[costs == 254] = LETHAL_RGB
    rgb[costs == 255] = UNKNOWN_RGB
    return rgb


def cost_colorbar(fig, label: str = "cost: inflation 252·exp(−k·(d − r_inscribed)) "
                  "(costmap_2d)", fontsize: float | None = None, **where):
    """The colour bar of the inflation costs 1..252 (:func:`cost_rgb`'s scale) on ``fig``;
    ``where``: matplotlib's ``ax=``/``cax=`` and layout options."""
    sm = ScalarMappable(norm=Normalize(0, 252), cmap=colormaps[COST_CMAP])
    cbar = fig.colorbar(sm, **where)
    cbar.set_label(label, fontsize=fontsize)
    cbar.set_ticks([1, 50, 100, 150, 200, 252])
    if fontsize is not None:
        cbar.ax.tick_params(labelsize=fontsize - 1)
    return cbar


def class_colors(names) -> dict[str, tuple[float, float, float]]:
    """Obstacle class -> RGB (0-1): the gallery's safety colours; ``default`` stays black."""
    colors = safety_colors()
    return {n: tuple(colors.get(n, LETHAL_RGB)) for n in names}


def margin_region(mask: np.ndarray, radius: float, resolution: float) -> np.ndarray:
    """Cells whose centre is at most ``radius`` metres from a cell of ``mask`` (bool grid)."""
    if not mask.any():
        return np.zeros_like(mask, dtype=bool)
    return distance_transform_edt(~mask) * resolution <= radius + 1e-9


def _margin_label(name: str, params) -> str:
    if params is None or name not in params.classes:
        return name
    r = params.classes[name].inflation_radius
    extra = " + proxemic cost" if (params.social.enabled
                                   and name == params.social.human_class) else ""
    return f"{name}: margin {r:.1f} m{extra}"


def comparison_figure(grid: GridSpec, classic: np.ndarray, semantic: np.ndarray, robot=None,
                      humans=(), title: str = "", obstacles=None, params=None):
    """The matplotlib Figure of the classic (left) and semantic (right) costmaps.

    ``robot``: (x, y, yaw) in world metres/radians or None; ``humans``: objects with x, y and
    optional motion (drawn as arrows); ``obstacles``: the :class:`ObstacleGrid` whose cells are
    coloured by class (None: obstacles stay black); ``params``: the CostmapParams whose margins
    the legend names. Both panels show exactly the map's extent. A class's margin ring is
    drawn on the semantic map only where its label changes a cost (its layer alone is above
    every other's somewhere); a semantic map equal to the classic one says so in its title.
    """
    matplotlib.use("Agg")

    safety = [n for n in (obstacles.names if obstacles is not None else ()) if n != "default"]
    if obstacles is not None:
        colors = class_colors(obstacles.names)
        masks = {n: obstacles.mask(n) for n in obstacles.names}
        has_default = bool(masks[DEFAULT_CLASS].any())
    else:
        colors, masks, has_default = {}, {}, False
    xs, ys = grid.cell_centres()
    x0, x1, y0, y1 = grid.extent

    # A class's ring on the semantic map only where its label changes a cost: where its layer
    # alone is above every other class's (a person's cells also labelled static draw no
    # static ring; a rack's static label, narrower than default, does).
    rings = set(safety)
    if params is not None and obstacles is not None and safety:
        layers = class_costs(obstacles, params, tuple(obstacles.names))
        for k, n in enumerate(obstacles.names):
            others = np.delete(layers, k, axis=0).max(axis=0, initial=0)
            if n in rings and not (layers[k] > others).any():
                rings.discard(n)
    equal = np.array_equal(classic, semantic)
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 6.4), constrained_layout=True)
    classic_r = f" ({params.classic.inflation_radius:.1f} m)" if params is not None else ""
    sem_title = ("semantic: EQUAL to the classic map (no label changes a cost)" if equal
                 else "semantic: margin per safety class")
    for ax, costs, name in ((axes[0], classic, f"classic: one margin{classic_r} for every "
                             "obstacle"),
                            (axes[1], semantic, sem_title)):
        rgb = cost_rgb(costs)
        for n in safety:  # later classes (human last) win shared cells
            rgb[masks[n]] = colors[n]
        ax.imshow(rgb, origin="lower", extent=grid.extent, interpolation="nearest")
        for n in safety:
            if not masks[n].any() or min(grid.shape) < 2:  # a contour needs 2x2 cells
                continue
            ax.contour(xs, ys, masks[n].astype(np.float32), levels=[0.5], colors="k",
                       linewidths=0.7)
            if params is not None and (ax is axes[0] or n in rings):
                r = (params.classic if ax is axes[0] else params.classes[n]).inflation_radius
                within = margin_region(masks[n], r, grid.resolution)
                cs = ax.contour(xs, ys, within.astype(np.float32), levels=[0.5],
                                colors=[colors[n]], linewidths=1.6)
                cs.set_path_effects([patheffects.withStroke(linewidth=3.2, foreground="k")])
        if robot is not None:
            x, y, yaw = robot
            ax.plot([x], [y], marker="+", color=ROBOT_COLOR, markersize=16, mew=3)
            ax.arrow(x, y, 0.5 * math.cos(yaw), 0.5 * math.sin(yaw), color=ROBOT_COLOR,
                     width=0.03, length_includes_head=True)
        for h in humans:
            ax.plot([h.x], [h.y], marker="o", color=PERSON_COLOR, markersize=5,
                    markeredgecolor="w")
            m = h.motion(1.0) if hasattr(h, "motion") else None
            if m is not None and m[0] > 0:
                speed, hd = m
                ax.arrow(h.x, h.y, 0.6 * math.cos(hd), 0.6 * math.sin(hd), color=PERSON_COLOR,
                         width=0.03, length_includes_head=True)
        # People or arrows outside the map must not widen the view beyond it.
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_title(name)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")

    cost_colorbar(fig, ax=list(axes), shrink=0.85, pad=0.02)

    stroke = [patheffects.withStroke(linewidth=3.2, foreground="k")]
    handles = []
    for n in safety:
        patch = Patch(facecolor=colors[n], edgecolor="k")
        line = Line2D([], [], color=colors[n], linewidth=1.6, path_effects=stroke)
        handles.append((patch, line) if params is not None else patch)
    labels = [_margin_label(n, params) + ("" if n in rings or params is None
                                          else " (changes no cost here)") for n in safety]
    extra = []
    if has_default:
        extra.append((Patch(facecolor=LETHAL_RGB, edgecolor="k"),
                      _margin_label("default", params) + " (no class)"))
    extra += [(Patch(facecolor=INSCRIBED_RGB), "inscribed (253)"),
              (Patch(facecolor=FREE_RGB, edgecolor="0.5"), "free (0)"),
              (Patch(facecolor=UNKNOWN_RGB), "unknown (255)")]
    if robot is not None:
        extra.append((Line2D([], [], marker="+", color=ROBOT_COLOR, markersize=12, mew=3,
                             linestyle="none"), "robot (camera), heading"))
    if any(x0 <= h.x < x1 and y0 <= h.y < y1 for h in humans):
        extra.append((Line2D([], [], marker="o", color=PERSON_COLOR, markersize=6,
                             linestyle="none"), "person, motion"))
    handles += [h for h, _ in extra]
    labels += [t for _, t in extra]
    fig.legend(handles, labels, loc="outside lower center", ncol=min(4, len(handles)),
               fontsize=9, frameon=False, handler_map={tuple: HandlerTuple(ndivide=None)})
    if title:
        fig.suptitle(title)
    return fig


def write_comparison_figure(path: str | os.PathLike, frame: CostmapFrame, title: str = ""
                            ) -> Path:
    """PNG of :func:`comparison_figure` of a :class:`CostmapFrame` (its grid, costmaps, robot,
    people, obstacles and parameters), written atomically."""
    fig = comparison_figure(frame.grid, frame.classic, frame.semantic, floor_pose(frame.robot),
                            frame.humans, title, frame.obstacles, frame.params)
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=110)
    finally:
        plt.close(fig)
    return write_bytes(path, buf.getvalue())
