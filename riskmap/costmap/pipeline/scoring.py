"""A costmap against its ground truth (Table 3): margin coverage, over-cost and the class
confusion of obstacle cells, by floor distance from the camera.

The ground-truth semantic costmap is built from the true masks (``labels.method`` ``mask``),
the model's from its detections, the classic one with one margin; all from the same depth, so
they share their obstacle and unknown cells and differ only in their margins. Per frame the
figures are counts (:class:`MapCounts`), so that frames pool and resample (bootstrap over
frames, :func:`pooled`).

- *Margin coverage* of class c: the share of known cells inside c's ground-truth margin
  (cost > 0 from c's layer alone) whose cost in the scored map is at least the ground
  truth's minus :data:`SLACK`. The safety figure: 1 means no margin is short.
- *Over-cost*: the share of known cells free in the ground truth (cost 0) that cost at least
  :data:`OVER_COST` in the scored map: space the robot loses.
- *Confusion*: obstacle cells by true class (rows) and the scored map's class (columns), each
  cell's class the one with the widest margin among its labels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from riskmap.costmap.costs import UNKNOWN
from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.layers.obstacle import ObstacleGrid
from riskmap.costmap.master import class_costs
from riskmap.costmap.params import CostmapParams

SLACK = 20
OVER_COST = 128
# Floor distance (m) from the camera, [lo, hi); index 0 of every count is all cells.
DISTANCE_BINS = ((0.0, 3.0), (3.0, 6.0), (6.0, 10.0))
BIN_NAMES = ("all", *(f"{lo:g}-{hi:g} m" for lo, hi in DISTANCE_BINS))


@dataclass
class MapCounts:
    """Counts of one scored map of one frame. ``coverage[c, b] = (hits, cells)`` per class
    of ``classes`` and distance bin (:data:`BIN_NAMES`); ``over[b] = (over-cost cells, free
    cells)``; ``confusion[b, i, j]`` obstacle cells of true class ``names[i]`` scored as
    ``names[j]`` (None for a map without classes)."""

    classes: tuple[str, ...]
    names: tuple[str, ...]
    coverage: np.ndarray
    over: np.ndarray
    confusion: np.ndarray | None


def distance_bins(grid: GridSpec, x: float, y: float) -> np.ndarray:
    """Per cell the index of its :data:`DISTANCE_BINS` bin by the floor distance of its centre
    from world (x, y) (m); -1 beyond the last."""
    xs, ys = grid.cell_centres()
    d = np.hypot(xs[None, :] - x, ys[:, None] - y)
    out = np.full(grid.shape, -1, np.int8)
    for i, (lo, hi) in enumerate(DISTANCE_BINS):
        out[(d >= lo) & (d < hi)] = i
    return out


def class_margins(obstacles: ObstacleGrid, params: CostmapParams,
                  classes: tuple[str, ...]) -> np.ndarray:
    """Bool [len(classes), H, W]: the cells that class c's layer alone gives a cost > 0."""
    return class_costs(obstacles, params, classes) > 0


def _by_bin(mask: np.ndarray, bins: np.ndarray) -> np.ndarray:
    """Counts of ``mask`` over all cells, then per bin."""
    return np.array([np.count_nonzero(mask),
                     *(np.count_nonzero(mask & (bins == b)) for b in range(len(DISTANCE_BINS)))],
                    np.int64)


class TruthMap:
    """The ground truth of one frame, prepared for scoring many maps against it."""

    def __init__(self, semantic: np.ndarray, obstacles: ObstacleGrid, params: CostmapParams,
                 camera_xy: tuple[float, float], classes: tuple[str, ...]):
        self.semantic = semantic
        self.obstacles = obstacles
        self.params = params
        self.classes = tuple(classes)
        self.bins = distance_bins(obstacles.grid, *camera_xy)
        known = semantic != UNKNOWN
        self.margins = class_margins(obstacles, params, self.classes) & known
        self.free = known & (semantic == 0)
        self.labels = obstacles.labels(params)
        self.floor = semantic.astype(np.int16) - SLACK

    def class_over(self, obstacles: ObstacleGrid) -> tuple[np.ndarray, np.ndarray]:
        """Per class of ``classes``: (cells free in the truth that the scored map's layer of
        that class alone costs >= OVER_COST, the truth's free cells): the space each class's
        labels cost the robot."""
        layers = class_costs(obstacles, self.params, self.classes) >= OVER_COST
        hits = (layers & self.free[None]).reshape(len(self.classes), -1).sum(axis=1)
        return hits, np.full(len(self.classes), np.count_nonzero(self.free))

    def score(self, costs: np.ndarray, obstacles: ObstacleGrid | None = None) -> MapCounts:
        """Counts of the map ``costs`` (uint8, the truth's grid), with its class labels from
        ``obstacles`` (None: a map without classes, no confusion)."""
        if costs.shape != self.semantic.shape:
            raise ValueError(f"scored map is {costs.shape}, ground truth {self.semantic.shape}: "
                             "build both on one grid")
        ok = costs.astype(np.int16) >= self.floor
        nb = len(BIN_NAMES)
        cov = np.zeros((len(self.classes), nb, 2), np.int64)
        for k in range(len(self.classes)):
            cov[k, :, 0] = _by_bin(self.margins[k] & ok, self.bins)
            cov[k, :, 1] = _by_bin(self.margins[k], self.bins)
        over = np.stack([_by_bin(self.free & (costs >= OVER_COST), self.bins),
                         _by_bin(self.free, self.bins)], axis=1)
        conf = None
        if obstacles is not None:
            names = self.obstacles.names
            n = len(names)
            truth, pred = self.labels, obstacles.labels(self.params)
            obst = truth >= 0
            conf = np.zeros((nb, n, n), np.int64)
            for b in range(nb):
                sel = obst if b == 0 else obst & (self.bins == b - 1)
                # a cell the truth holds is an obstacle of the scored map too (same depth)
                p = np.where(pred[sel] >= 0, pred[sel], names.index("default"))
                np.add.at(conf[b], (truth[sel], p), 1)
        return MapCounts(self.classes, self.obstacles.names, cov, over, conf)


def pooled(hits: np.ndarray, cells: np.ndarray, weights: np.ndarray | None = None
           ) -> np.ndarray:
    """Pooled share sum(hits) / sum(cells) over frames (last axis of ``hits``/``cells``), or
    per row of ``weights`` [resamples, frames] (bootstrap counts); NaN without cells."""
    h, c = np.asarray(hits, np.float64), np.asarray(cells, np.float64)
    if weights is None:
        num, den = h.sum(axis=-1), c.sum(axis=-1)
    else:
        num, den = h @ weights.T, c @ weights.T
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1), np.nan)
