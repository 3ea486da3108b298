"""Global planning on a costmap and scoring of the paths on the ground truth.

:mod:`~riskmap.navigation.planner` plans 8-connected shortest paths with Nav2 Smac Planner
2D's cost model (costmap_2d values, ``cost_travel_multiplier`` 2.0); :mod:`~riskmap.navigation.
scoring` scores a path on the true costmap and true person / static cells of a frame. Cells
are (row, col) of ``grid[row, col]`` (row 0 = lowest y); lengths, distances and path costs
are metres (a cost is metres weighted by the cells' costs).
"""

from riskmap.navigation.planner import (
    GridPlanner,
    PlannedPath,
    PlannerParamError,
    PlannerParams,
    cell_centre,
    smac_cost,
    traversal_weights,
    world_to_cell,
)
from riskmap.navigation.scoring import (
    PathScore,
    TruthScene,
    draw_goals,
    passes_person,
    score_path,
)

__all__ = [
    "GridPlanner",
    "PathScore",
    "PlannedPath",
    "PlannerParamError",
    "PlannerParams",
    "TruthScene",
    "cell_centre",
    "draw_goals",
    "passes_person",
    "score_path",
    "smac_cost",
    "traversal_weights",
    "world_to_cell",
]
