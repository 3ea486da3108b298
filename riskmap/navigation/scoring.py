"""A planned path scored on the ground truth, never on the map it was planned on, and the
draw of goal cells for planning trials.

The truth is a frame's true semantic costmap with its true obstacle, person and static-class
cells, on the planned map's grid. Distances are exact Euclidean, metres, from a cell's centre
to the nearest centre of a masked cell (0 on the masked cells themselves).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from riskmap.costmap.costs import INSCRIBED, LETHAL
from riskmap.costmap.geometry import GridSpec
from riskmap.navigation.planner import (
    DEFAULT_PARAMS,
    Cell,
    PlannedPath,
    PlannerParams,
    as_cell,
    check_costmap,
    smac_cost,
    step_lengths,
)

# Distances are multiples like 10 · 0.05 = 0.5000000000000001; a cell exactly at a radius
# counts as within it.
_EPS = 1e-9


def distance_to(mask: np.ndarray, resolution: float) -> np.ndarray:
    """Per cell the distance (m) from its centre to the nearest cell of bool ``mask``; inf
    everywhere when the mask is empty."""
    mask = np.asarray(mask, bool)
    if not mask.any():
        return np.full(mask.shape, np.inf)
    return distance_transform_edt(~mask, sampling=(resolution, resolution))


class TruthScene:
    """The ground truth of one frame, prepared for scoring many paths.

    ``costmap``: the true semantic costmap (uint8 (H, W)); ``obstacles``, ``persons``,
    ``statics``: bool (H, W) of the true obstacle (lethal) cells, person cells and
    static-class cells; ``resolution``: cell size (m).
    """

    def __init__(self, costmap: np.ndarray, obstacles: np.ndarray, persons: np.ndarray,
                 statics: np.ndarray, resolution: float):
        self.costmap = check_costmap(costmap)
        for name, mask in (("obstacles", obstacles), ("persons", persons),
                           ("statics", statics)):
            if np.shape(mask) != self.costmap.shape:
                raise ValueError(f"truth {name} mask is {np.shape(mask)}, costmap "
                                 f"{self.costmap.shape}: build both on one grid")
        if not (math.isfinite(resolution) and resolution > 0):
            raise ValueError(f"resolution must be > 0 m, got {resolution!r}")
        self.resolution = float(resolution)
        self.obstacles = np.asarray(obstacles, bool)
        self.persons = np.asarray(persons, bool)
        self.statics = np.asarray(statics, bool)
        self.person_m = distance_to(self.persons, self.resolution)
        self.static_m = distance_to(self.statics, self.resolution)

    @property
    def shape(self) -> tuple[int, int]:
        return self.costmap.shape


@dataclass
class PathScore:
    """One path on the truth. ``success``: found, and no cell it enters (the start excepted)
    is inscribed or lethal in the truth (253, 254; a cell the truth does not know either, 255,
    is not held against the path); ``collision``: a cell it enters is
    a true obstacle. Distances (m) are the minimum over the cells it enters (the start alone
    for a path of one cell), inf without people / statics; ``within_05_m`` / ``within_10_m``:
    metres of the path whose step enters a cell within 0.5 / 1.0 m of a true person;
    ``truth_cost``: :func:`~riskmap.navigation.planner.smac_cost` on the true costmap (inf
    when it enters a cell Smac may not). An unfound path: NaN for all of those."""

    found: bool
    success: bool
    collision: bool
    min_person_m: float
    length_m: float
    within_05_m: float
    within_10_m: float
    min_static_m: float
    truth_cost: float


def score_path(path: PlannedPath | None, truth: TruthScene,
               params: PlannerParams = DEFAULT_PARAMS) -> PathScore:
    """Score ``path`` (planned on any map of the truth's grid) against ``truth``."""
    if path is None:
        nan = math.nan
        return PathScore(False, False, False, nan, nan, nan, nan, nan, nan)
    cells = np.asarray(path.cells, np.int64).reshape(-1, 2)
    if not len(cells):
        raise ValueError("a found path has at least its start cell")
    for cell in (cells[0], cells[-1]):
        as_cell(cell, truth.shape)
    cost = smac_cost(cells, truth.costmap, params, truth.resolution)  # checks every cell
    # The robot stands on the start: what counts is what it drives into.
    entered = cells[1:] if len(cells) > 1 else cells
    r, c = entered[:, 0], entered[:, 1]
    person = truth.person_m[r, c]
    steps = step_lengths(cells, truth.resolution)
    stepped = truth.person_m[cells[1:, 0], cells[1:, 1]]
    moved = len(cells) > 1
    return PathScore(
        found=True,
        success=bool(not moved or not np.isin(truth.costmap[r, c], (INSCRIBED, LETHAL)).any()),
        collision=bool(moved and truth.obstacles[r, c].any()),
        min_person_m=float(person.min()),
        length_m=float(steps.sum()),
        within_05_m=float(steps[stepped <= 0.5 + _EPS].sum()),
        within_10_m=float(steps[stepped <= 1.0 + _EPS].sum()),
        min_static_m=float(truth.static_m[r, c].min()),
        truth_cost=cost,
    )


def passes_person(start_cell: Cell, goal_cell: Cell, truth: TruthScene,
                  within_m: float = 1.0) -> bool:
    """Whether the straight segment between two cell centres comes within ``within_m`` (m) of
    a true person: the segment sampled at least every half cell, each sample reading the
    person distance of the cell it falls in (so to about half a cell)."""
    a = np.asarray(as_cell(start_cell, truth.shape), np.float64)
    b = np.asarray(as_cell(goal_cell, truth.shape), np.float64)
    if not np.isfinite(truth.person_m).any():
        return False
    n = int(np.ceil(np.hypot(*(b - a)) / 0.5)) + 1
    t = np.linspace(0.0, 1.0, max(n, 2))[:, None]
    # Cell (r, c) covers [r - 0.5, r + 0.5) around its centre at r in these coordinates.
    pts = np.floor(a + t * (b - a) + 0.5).astype(np.int64)
    return bool(truth.person_m[pts[:, 0], pts[:, 1]].min() <= within_m + _EPS)


def draw_goals(truth_costmap: np.ndarray, grid: GridSpec, robot_xy: tuple[float, float],
               robot_yaw: float, rng: np.random.Generator, n: int,
               distance_m: tuple[float, float] = (4.0, 9.0), ahead_deg: float = 90.0
               ) -> list[Cell]:
    """Up to ``n`` distinct goal cells (row, col), drawn uniformly without replacement by
    ``rng`` among the truth's known free cells (cost 0) whose centre's floor distance from
    world ``robot_xy`` (m) lies in ``distance_m`` (inclusive) and whose bearing lies within
    ±``ahead_deg`` of ``robot_yaw`` (rad, world frame, 0 = +x, counter-clockwise); fewer when
    fewer cells qualify. The same generator state gives the same goals."""
    truth_costmap = check_costmap(truth_costmap)
    if truth_costmap.shape != grid.shape:
        raise ValueError(f"truth costmap is {truth_costmap.shape}, grid {grid.shape}")
    lo, hi = distance_m
    if not (0 <= lo <= hi) or n < 0 or not ahead_deg >= 0:
        raise ValueError(f"draw_goals needs 0 <= distance_m[0] <= distance_m[1], n >= 0 and "
                         f"ahead_deg >= 0, got {distance_m}, {n}, {ahead_deg}")
    xs, ys = grid.cell_centres()
    dx = xs[None, :] - robot_xy[0]
    dy = ys[:, None] - robot_xy[1]
    d = np.hypot(dx, dy)
    # bearing relative to the yaw, wrapped to [-pi, pi)
    rel = (np.arctan2(dy, dx) - robot_yaw + np.pi) % (2 * np.pi) - np.pi
    ok = ((truth_costmap == 0) & (d >= lo - _EPS) & (d <= hi + _EPS)
          & (np.abs(rel) <= math.radians(ahead_deg) + _EPS))
    rows, cols = np.nonzero(ok)
    pick = rng.choice(len(rows), size=min(int(n), len(rows)), replace=False)
    return [(int(rows[i]), int(cols[i])) for i in pick]
