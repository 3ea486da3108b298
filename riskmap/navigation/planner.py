"""A global planner on a costmap: Nav2 Smac Planner 2D's cost model, solved by scikit-image's
Cython Dijkstra (``skimage.graph.MCP_Geometric``).

Cells are ``(row, col)`` of ``costmap[row, col]`` (row 0 = lowest y, as Nav2's costmap);
costs are metres-equivalent: a step of L metres (one cell straight, √2 cells diagonal, times
the resolution) into a cell of cost c weighs L · (1 + m · c / 252), m =
``cost_travel_multiplier``. Cells of 253 (inscribed) and 254 (lethal) are never entered;
255 (unknown) only with ``allow_unknown``, and then costs like c = 255 (Smac's
``getTraversalCost``).

Smac charges each step the weight of the cell it enters; MCP_Geometric charges an edge the
mean of its two cells' weights, L · (w_a + w_b) / 2. MCP's total minus Smac's is
Σ L_i (w_{i-1} − w_i) / 2 over the steps i, which for steps of one length telescopes to
L (w_start − w_goal) / 2: half the start's and the goal's weights, not which cells are cheap
(where straight and diagonal steps mix over a cost gradient the two optima can differ
slightly). The planner minimises MCP's total (:attr:`PlannedPath.cost`); :func:`smac_cost`
gives Smac's of any path.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields

import numpy as np
from skimage.graph import MCP_Geometric

from riskmap.costmap.costs import INSCRIBED, MAX_NON_OBSTACLE, UNKNOWN
from riskmap.costmap.geometry import GridSpec

Cell = tuple[int, int]


class PlannerParamError(ValueError):
    """A bad planner parameter; the message names the key."""


@dataclass(frozen=True)
class PlannerParams:
    """Smac Planner 2D's cost parameters, under Nav2's names.

    ``cost_travel_multiplier``: m in L · (1 + m · c / 252); 2.0 as Smac's README recommends
    (its code's default is 1.0). ``allow_unknown``: whether 255 cells may be entered.
    """

    cost_travel_multiplier: float = 2.0
    allow_unknown: bool = True

    def check(self) -> PlannerParams:
        """Raise :class:`PlannerParamError` naming the key of a bad value; returns self."""
        m = self.cost_travel_multiplier
        # bool is an int: True would silently be a multiplier of 1
        if isinstance(m, bool) or not isinstance(m, (int, float, np.integer, np.floating)):
            raise PlannerParamError(f"planner.cost_travel_multiplier must be a number, got "
                                    f"{m!r} ({type(m).__name__})")
        if not math.isfinite(m) or m < 0:
            raise PlannerParamError(f"planner.cost_travel_multiplier must be finite and >= 0, "
                                    f"got {m!r}")
        if not isinstance(self.allow_unknown, (bool, np.bool_)):
            raise PlannerParamError(f"planner.allow_unknown must be true or false, got "
                                    f"{self.allow_unknown!r} ({type(self.allow_unknown).__name__})")
        return self

    @classmethod
    def from_mapping(cls, data: Mapping | None) -> PlannerParams:
        """Params from a mapping such as the YAML section ``planner: {cost_travel_multiplier:
        2.0, allow_unknown: true}`` (its value); None gives the defaults. Unknown keys are
        refused, listing the valid ones."""
        if data is None:
            return cls().check()
        if not isinstance(data, Mapping):
            raise PlannerParamError(f"planner: expected a mapping of parameters, got {data!r}")
        valid = [f.name for f in fields(cls)]
        stray = [str(k) for k in data if k not in valid]
        if stray:
            raise PlannerParamError(f"planner: unknown key(s) {', '.join(stray)}; valid: "
                                    f"{', '.join(valid)}")
        return cls(**data).check()


# Frozen, so one instance serves as every default.
DEFAULT_PARAMS = PlannerParams()


def traversal_weights(costmap: np.ndarray, params: PlannerParams = DEFAULT_PARAMS
                      ) -> np.ndarray:
    """Per-cell weight (float64, the costmap's shape) of entering it: 1 + m · c / 252, inf for
    253/254, and for 255 unless ``allow_unknown`` (then 1 + m · 255 / 252)."""
    costmap = check_costmap(costmap)
    params.check()
    table = 1.0 + params.cost_travel_multiplier * np.arange(256, dtype=np.float64) \
        / MAX_NON_OBSTACLE
    table[INSCRIBED:] = np.inf
    if params.allow_unknown:
        table[UNKNOWN] = 1.0 + params.cost_travel_multiplier * UNKNOWN / MAX_NON_OBSTACLE
    return table[costmap]


@dataclass
class PlannedPath:
    """A path: ``cells`` (N, 2) int64 (row, col), start first, goal last; ``length_m`` its
    length (m); ``cost`` the planner's total (MCP's edge rule, metres-equivalent)."""

    cells: np.ndarray
    length_m: float
    cost: float


def step_lengths(cells: np.ndarray, resolution: float) -> np.ndarray:
    """Length (m) of each step of a path of cells (N, 2): resolution or √2 · resolution.

    ValueError if a step is not a move to one of the 8 neighbours."""
    cells = np.asarray(cells, np.int64).reshape(-1, 2)
    d = np.abs(np.diff(cells, axis=0))
    bad = (d.max(axis=1, initial=0) > 1) | (d.sum(axis=1) == 0)
    if bad.any():
        i = int(np.argmax(bad))
        a, b = (tuple(int(v) for v in cells[k]) for k in (i, i + 1))
        raise ValueError(f"path step {i}: {a} -> {b} is not a move to one of the 8 neighbours")
    return np.where(d.sum(axis=1) == 2, math.sqrt(2.0), 1.0) * resolution


def smac_cost(cells: np.ndarray, costmap: np.ndarray, params: PlannerParams,
              resolution: float) -> float:
    """Smac Planner 2D's cost of a path (metres-equivalent): the sum over its steps of
    L · (1 + m · c_child / 252), L the step's length (m) and c_child the cost of the cell it
    enters; the start cell is not charged. inf if the path enters a cell the planner may not
    (253/254, or 255 without ``allow_unknown``); 0 for a path of one cell."""
    cells = np.asarray(cells, np.int64).reshape(-1, 2)
    _check_cells(cells, np.shape(costmap))
    entered = np.asarray(costmap)[cells[1:, 0], cells[1:, 1]]
    w = traversal_weights(entered[None, :], params)[0]
    return float(np.sum(step_lengths(cells, resolution) * w))


class GridPlanner:
    """8-connected Dijkstra from a start cell to goal cells on one costmap (uint8 (H, W),
    cells of ``resolution`` m): the weights and the MCP are built once, each
    :meth:`plan` is one search."""

    def __init__(self, costmap: np.ndarray, resolution: float,
                 params: PlannerParams = DEFAULT_PARAMS):
        if (isinstance(resolution, bool) or not isinstance(resolution, (int, float, np.floating))
                or not (math.isfinite(resolution) and resolution > 0)):
            raise ValueError(f"resolution must be a finite number > 0 m, got {resolution!r}")
        self.params = params.check()
        self.resolution = float(resolution)
        self.costmap = check_costmap(costmap)
        self.weights = traversal_weights(self.costmap, params)
        self._mcp = MCP_Geometric(self.weights, fully_connected=True,
                                  sampling=(self.resolution, self.resolution))

    @property
    def shape(self) -> tuple[int, int]:
        return self.costmap.shape

    def plan(self, start: Cell, goals: Iterable[Cell]) -> list[PlannedPath | None]:
        """One path per goal (same order), None for a goal that is blocked or unreachable;
        all None when the start cell is blocked (Smac's "start occupied"). One search from
        the start, stopped once every reachable goal is settled."""
        start = as_cell(start, self.shape)
        goals = [as_cell(g, self.shape) for g in goals]
        out: list[PlannedPath | None] = [None] * len(goals)
        if not np.isfinite(self.weights[start]):
            return out
        # A blocked goal is never reached: asked for, it would make the search cover every
        # cell it can reach before it gives up.
        ends = sorted({g for g in goals if np.isfinite(self.weights[g])})
        if not ends:
            return out
        cum, _ = self._mcp.find_costs([start], ends, find_all_ends=True)
        for i, g in enumerate(goals):
            if not np.isfinite(cum[g]):
                continue
            cells = np.asarray(self._mcp.traceback(g), np.int64).reshape(-1, 2)
            length = float(step_lengths(cells, self.resolution).sum())
            out[i] = PlannedPath(cells, length, float(cum[g]))
        return out

    def plan_one(self, start: Cell, goal: Cell) -> PlannedPath | None:
        """The path from ``start`` to ``goal``, or None (blocked start or goal, unreachable)."""
        return self.plan(start, [goal])[0]


def world_to_cell(grid: GridSpec, x: float, y: float) -> Cell:
    """The (row, col) of world point (x, y) (m) on ``grid``; ValueError if it is off the grid."""
    row, col = (int(v) for v in grid.world_to_cell(x, y))
    return as_cell((row, col), grid.shape, where=f"world point ({x:g}, {y:g}) m")


def cell_centre(grid: GridSpec, cell: Cell) -> tuple[float, float]:
    """World (x, y) (m) of a cell's centre."""
    x, y = grid.centre_xy(*as_cell(cell, grid.shape))
    return float(x), float(y)


def check_costmap(costmap: np.ndarray) -> np.ndarray:
    """``costmap`` as an array; ValueError unless it is 2D uint8 (H, W)."""
    costmap = np.asarray(costmap)
    if costmap.ndim != 2 or costmap.dtype != np.uint8:
        raise ValueError(f"costmap must be a 2D uint8 array (H, W), got {costmap.dtype} "
                         f"{costmap.shape}")
    return costmap


def as_cell(cell, shape: tuple[int, int], where: str | None = None) -> Cell:
    """``cell`` as a (row, col) tuple of ints; ValueError naming it and the grid size if it
    lies outside a grid of ``shape`` (rows, columns)."""
    try:
        row, col = (int(v) for v in cell)
    except (TypeError, ValueError):
        raise ValueError(f"a cell is (row, col), got {cell!r}") from None
    if not (0 <= row < shape[0] and 0 <= col < shape[1]):
        what = where or f"cell (row {row}, col {col})"
        raise ValueError(f"{what} is outside the grid of {shape[0]} rows x {shape[1]} columns")
    return row, col


def _check_cells(cells: np.ndarray, shape: tuple[int, ...]) -> None:
    if len(shape) != 2:
        raise ValueError(f"costmap must be 2D (H, W), got shape {shape}")
    bad = ~((cells[:, 0] >= 0) & (cells[:, 0] < shape[0]) & (cells[:, 1] >= 0)
            & (cells[:, 1] < shape[1]))
    if bad.any():
        as_cell(cells[int(np.argmax(bad))], shape)
