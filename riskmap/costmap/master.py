"""Single-frame semantic and classic costmaps: an obstacle grid through the layers of
:mod:`riskmap.costmap.layers`, combined by :func:`~riskmap.costmap.master.combine` over the
whole grid, the same rule as the fused map's.

Obstacle cells come from depth alone (:mod:`riskmap.costmap.labels`); detections only label
them (:class:`~riskmap.costmap.layers.obstacle.ObstacleGrid`, :func:`label_bits`). The semantic
costmap inflates each safety class's obstacles with that class's radius and scaling, takes the
maximum over the classes, adds the humans' proxemic costs (max) and keeps unknown cells unknown
(255) unless they are inscribed or lethal. The classic costmap inflates every obstacle alike
with ``params.classic`` (the paper's Fig. 2a). Values follow costmap_2d: 254 lethal, 253
inscribed, 1..252 decaying, 0 free, 255 unknown.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from riskmap.costmap.geometry import Box, whole
from riskmap.costmap.inflation import inflate_layers, layer_kernel
from riskmap.costmap.layers import build_layers
from riskmap.costmap.layers.base import Layer
from riskmap.costmap.layers.obstacle import ObstacleGrid, ObstacleLayer
from riskmap.costmap.params import CostmapParams


def _master(layers) -> np.ndarray:
    grid = layers[0].grid
    for layer in layers:
        layer.update_bounds(None)
    out = np.zeros(grid.shape, np.uint8)
    combine(layers, out, whole(grid))
    return out


def semantic_costmap(obstacles: ObstacleGrid, params: CostmapParams, humans=(),
                     unknown: np.ndarray | None = None, reference: bool = False,
                     method: str = "fast") -> np.ndarray:
    """The semantic master costmap (H, W) uint8 of an obstacle grid.

    ``humans``: :class:`~riskmap.costmap.types.Human` list (those with known motion get the
    proxemic cost); ``unknown``: bool grid of unobserved cells, or None. ``method`` picks the
    class-layer inflation, all with the same result: "fast" (windowed numba), "scipy" (the
    straightforward reference, also ``reference=True``) or "opencv" (one exact OpenCV EDT +
    cost table per class over the whole grid: the Nav2-family speed baseline).
    """
    method = "scipy" if reference else method
    obstacle = ObstacleLayer.of(obstacles, params, unknown)
    return _master(build_layers(params, obstacle, obstacles.grid, method=method,
                                humans=humans))


def classic_costmap(obstacles: ObstacleGrid, params: CostmapParams,
                    unknown: np.ndarray | None = None, reference: bool = False) -> np.ndarray:
    """The classic costmap (``params.classic_plugins``): every obstacle inflated with
    ``params.classic``, no classes."""
    obstacle = ObstacleLayer.of(obstacles, params, unknown)
    return _master(build_layers(params, obstacle, obstacles.grid, map="classic",
                                method="scipy" if reference else "fast"))


def combine(layers: Sequence[Layer], master: np.ndarray, box: Box) -> None:
    """The master costmap in ``box``: free, then every layer's costs in order."""
    master[box[0]:box[1], box[2]:box[3]] = 0
    for layer in layers:
        layer.update_costs(master, box)


def class_costs(obstacles: ObstacleGrid, params: CostmapParams,
                classes: tuple[str, ...]) -> np.ndarray:
    """uint8 [len(classes), H, W]: the costs of class c's inflation layer alone."""
    res = obstacles.grid.resolution
    out = np.zeros((len(classes), *obstacles.bits.shape), np.uint8)
    for k, name in enumerate(classes):
        i = obstacles.names.index(name)
        c = params.classes[name]
        kern = layer_kernel(i, c.inscribed(params.inscribed_radius), c.inflation_radius,
                            c.cost_scaling_factor, res)
        out[k] = inflate_layers(obstacles.bits & np.uint8(1 << i), [kern])
    return out
