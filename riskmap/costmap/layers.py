"""Class obstacle layers, the semantic master costmap and the classic single-radius baseline.

Obstacle cells come from depth alone (:mod:`riskmap.costmap.labels`); detections only label
them. :func:`label_bits` is the one rule that turns labels and obstacle cells into class bits:
labels count on obstacle cells only, and an obstacle cell without a label is ``default``.

The semantic costmap inflates each safety class's obstacles with that class's radius and
scaling, takes the maximum over the classes, adds the humans' proxemic costs (max) and keeps
unknown cells unknown (255) unless they are inscribed or lethal. The classic costmap inflates
every obstacle alike with ``params.classic`` (the paper's Fig. 2a). Values follow costmap_2d:
254 lethal, 253 inscribed, 1..252 decaying, 0 free, 255 unknown.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from riskmap.costmap.geometry import GridSpec, mark_cells
from riskmap.costmap.inflation import (
    apply_unknown,
    inflate_layers,
    layer_kernel,
    opencv_inflate_layers,
    reference_inflate_layers,
)
from riskmap.costmap.params import DEFAULT_CLASS, CostmapParams, check_class_name, valid_class_names
from riskmap.costmap.social import add_social_costs


@dataclass
class ObstacleGrid:
    """Obstacle cells per class: ``bits[r, c]`` has bit i set where class ``names[i]`` is."""

    grid: GridSpec
    bits: np.ndarray
    names: tuple[str, ...]

    @classmethod
    def empty(cls, grid: GridSpec) -> ObstacleGrid:
        names = valid_class_names()
        if len(names) > 8:
            raise ValueError(f"at most 8 obstacle classes fit a uint8 layer grid, got {names}")
        return cls(grid, np.zeros(grid.shape, np.uint8), names)

    def bit(self, class_name: str | None) -> int:
        name = DEFAULT_CLASS if class_name is None else class_name
        check_class_name(name)
        return self.names.index(name)

    def add_points(self, class_name: str | None, xy: np.ndarray) -> None:
        """Mark the cells hit by world points (N, >=2, metres) as obstacles of a class."""
        mark_cells(self.grid, np.asarray(xy, dtype=np.float64), self.bits,
                   1 << self.bit(class_name))

    def add_mask(self, class_name: str | None, mask: np.ndarray) -> None:
        """Mark the cells of a bool grid mask as obstacles of a class."""
        if mask.shape != self.bits.shape:
            raise ValueError(f"mask is {mask.shape}, grid is {self.bits.shape}")
        self.bits[mask] |= np.uint8(1 << self.bit(class_name))

    def mask(self, class_name: str | None) -> np.ndarray:
        return (self.bits & np.uint8(1 << self.bit(class_name))) != 0

    @classmethod
    def from_points(cls, grid: GridSpec, obstacles_xy: np.ndarray,
                    labelled: list[tuple[str | None, np.ndarray]]) -> ObstacleGrid:
        """Every point of ``obstacles_xy`` (N, >=2, world m) marks an obstacle cell; each
        (class, points) of ``labelled`` labels the obstacle cells its points fall in (None:
        no label; its points are obstacles all the same). Cells where several classes meet
        keep every class, so the largest margin wins in the master's maximum; obstacle cells
        without a label are ``default`` (:func:`label_bits`)."""
        out = cls.empty(grid)
        geometry = mark_cells(grid, np.asarray(obstacles_xy, np.float64).reshape(-1, 2)
                              if len(obstacles_xy) else np.empty((0, 2)))
        for name, xy in labelled:
            xy = np.asarray(xy, np.float64)
            mark_cells(grid, xy, geometry)
            if name is not None and name != DEFAULT_CLASS:
                out.add_points(name, xy)
        out.bits = label_bits(out.bits, geometry, out.default_mask)
        return out

    @property
    def default_mask(self) -> np.uint8:
        return np.uint8(1 << self.names.index(DEFAULT_CLASS))

    def labels(self, params: CostmapParams) -> np.ndarray:
        """One class index (into ``names``) per cell, -1 where no obstacle: of a cell's
        classes the one with the widest margin (radius, then the slower decay)."""
        order = sorted(range(len(self.names)), key=lambda i: (
            params.classes[self.names[i]].inflation_radius,
            -params.classes[self.names[i]].cost_scaling_factor))
        out = np.full(self.bits.shape, -1, np.int8)
        for i in order:  # the widest margin last, so it wins
            out[(self.bits & np.uint8(1 << i)) != 0] = i
        return out


def label_bits(labels: np.ndarray, geometry: np.ndarray, default_mask) -> np.ndarray:
    """Class bits (uint8, same shape) of obstacle cells: the bits of ``labels`` where
    ``geometry`` (uint8, non-zero = obstacle) holds an obstacle, none elsewhere, and
    ``default_mask`` alone on obstacle cells without another label."""
    dm = np.uint8(default_mask)
    out = np.where(geometry != 0, labels & ~dm, 0).astype(np.uint8)
    out[(geometry != 0) & (out == 0)] = dm
    return out


def _layers(params: CostmapParams, names: tuple[str, ...]):
    return [(i, params.classes[n].inflation_radius, params.classes[n].cost_scaling_factor)
            for i, n in enumerate(names)]


def semantic_costmap(obstacles: ObstacleGrid, params: CostmapParams, humans=(),
                     unknown: np.ndarray | None = None, reference: bool = False,
                     method: str = "fast") -> np.ndarray:
    """The semantic master costmap (H, W) uint8 of an obstacle grid.

    ``humans``: :class:`~riskmap.costmap.social.Human` list (those with known motion get the
    proxemic cost); ``unknown``: bool grid of unobserved cells, or None. ``method`` picks the
    class-layer inflation, all with the same result: "fast" (windowed numba), "scipy" (the
    straightforward reference, also ``reference=True``) or "opencv" (one exact OpenCV EDT +
    cost table per class over the whole grid: the Nav2-family speed baseline).
    """
    if method not in ("fast", "scipy", "opencv"):
        raise ValueError(f"method must be 'fast', 'scipy' or 'opencv', got {method!r}")
    res = obstacles.grid.resolution
    layers = _layers(params, obstacles.names)
    if reference or method == "scipy":
        out = reference_inflate_layers(obstacles.bits, layers, params.inscribed_radius, res)
    else:
        kernels = [layer_kernel(b, params.inscribed_radius, r, k, res) for b, r, k in layers]
        inflate = opencv_inflate_layers if method == "opencv" else inflate_layers
        out = inflate(obstacles.bits, kernels)
    add_social_costs(obstacles.grid, humans, params.social, out)
    return apply_unknown(obstacles.bits, unknown, out)


def classic_costmap(obstacles: ObstacleGrid, params: CostmapParams,
                    unknown: np.ndarray | None = None, reference: bool = False) -> np.ndarray:
    """The classic costmap: every obstacle inflated with ``params.classic``, no classes."""
    bits = (obstacles.bits != 0).astype(np.uint8)
    res = obstacles.grid.resolution
    c = params.classic
    if reference:
        out = reference_inflate_layers(bits, [(0, c.inflation_radius, c.cost_scaling_factor)],
                                       params.inscribed_radius, res)
    else:
        out = inflate_layers(bits, [layer_kernel(0, params.inscribed_radius, c.inflation_radius,
                                                 c.cost_scaling_factor, res)])
    return apply_unknown(bits, unknown, out)
