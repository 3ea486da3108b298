"""The global planner (riskmap.navigation): optimal against a brute-force Dijkstra, Smac's cost
model, scoring on a truth that differs from the planned map, goal draws, parameters, and the
benchmark at a tiny size (no timing is asserted)."""

import heapq
import math

import numpy as np
import pytest
from inprocess import run_python

from riskmap.costmap.geometry import GridSpec
from riskmap.navigation import (
    GridPlanner,
    PlannedPath,
    PlannerParamError,
    PlannerParams,
    TruthScene,
    draw_goals,
    passes_person,
    score_path,
    smac_cost,
    traversal_weights,
)

NEIGHBOURS = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]


def brute_force(weights: np.ndarray, start, res: float) -> np.ndarray:
    """Cost from ``start`` to every cell, heapq Dijkstra with MCP's edge rule
    L · (w_a + w_b) / 2 (L in m), never entering an inf cell."""
    h, w = weights.shape
    best = np.full(weights.shape, np.inf)
    best[start] = 0.0
    heap = [(0.0, start)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if d > best[r, c]:
            continue
        for dr, dc in NEIGHBOURS:
            rr, cc = r + dr, c + dc
            if not (0 <= rr < h and 0 <= cc < w) or not np.isfinite(weights[rr, cc]):
                continue
            nd = d + res * math.hypot(dr, dc) * (weights[r, c] + weights[rr, cc]) / 2
            if nd < best[rr, cc]:
                best[rr, cc] = nd
                heapq.heappush(heap, (nd, (rr, cc)))
    return best


def mcp_cost(cells: np.ndarray, weights: np.ndarray, res: float) -> float:
    a, b = cells[:-1], cells[1:]
    L = res * np.hypot(*(b - a).T)
    return float(np.sum(L * (weights[a[:, 0], a[:, 1]] + weights[b[:, 0], b[:, 1]]) / 2))


def random_costmap(rng, h, w) -> np.ndarray:
    cm = rng.integers(0, 253, (h, w)).astype(np.uint8)
    cm[rng.random((h, w)) < 0.4] = 0
    cm[rng.random((h, w)) < 0.15] = 254
    cm[rng.random((h, w)) < 0.05] = 253
    cm[rng.random((h, w)) < 0.1] = 255
    return cm


@pytest.mark.parametrize("allow_unknown", [True, False])
def test_planner_is_optimal_and_never_enters_invalid_cells(allow_unknown):
    rng = np.random.default_rng(3)
    params = PlannerParams(allow_unknown=allow_unknown)
    checked = 0
    for _ in range(25):
        h, w = (int(v) for v in rng.integers(4, 16, 2))
        res = float(rng.choice([0.05, 0.1]))
        cm = random_costmap(rng, h, w)
        weights = traversal_weights(cm, params)
        free = np.argwhere(np.isfinite(weights))
        if not len(free):
            continue
        start = tuple(int(v) for v in free[rng.integers(len(free))])
        goals = [tuple(int(v) for v in rng.integers(0, (h, w))) for _ in range(5)]
        truth = brute_force(weights, start, res)
        for goal, path in zip(goals, GridPlanner(cm, res, params).plan(start, goals)):
            if not np.isfinite(truth[goal]):
                assert path is None, (start, goal)
                continue
            assert path is not None, (start, goal)
            assert tuple(path.cells[0]) == start and tuple(path.cells[-1]) == goal
            values = cm[path.cells[:, 0], path.cells[:, 1]]
            assert (values < 253).all() or allow_unknown
            assert ((values < 253) | (values == 255)).all()
            assert path.cost == pytest.approx(truth[goal], rel=1e-9, abs=1e-12)
            assert mcp_cost(path.cells, weights, res) == pytest.approx(path.cost, rel=1e-9,
                                                                       abs=1e-12)
            steps = np.hypot(*np.diff(path.cells, axis=0).T)
            assert path.length_m == pytest.approx(res * steps.sum())
            checked += 1
    assert checked > 30


def test_unknown_is_entered_only_when_allowed():
    cm = np.zeros((7, 9), np.uint8)
    cm[:, 4] = 255  # a band of unknown between start and goal
    assert GridPlanner(cm, 0.1, PlannerParams(allow_unknown=False)).plan_one((3, 0), (3, 8)) \
        is None
    path = GridPlanner(cm, 0.1, PlannerParams(allow_unknown=True)).plan_one((3, 0), (3, 8))
    assert path is not None and 255 in cm[path.cells[:, 0], path.cells[:, 1]]
    # a start on unknown is blocked without allow_unknown ("start occupied")
    assert GridPlanner(cm, 0.1, PlannerParams(allow_unknown=False)).plan_one((3, 4), (3, 8)) \
        is None
    assert GridPlanner(cm, 0.1).plan_one((3, 4), (3, 8)) is not None
    w = traversal_weights(cm, PlannerParams(allow_unknown=True))
    assert w[0, 4] == pytest.approx(1 + 2 * 255 / 252) and w[0, 0] == 1.0
    assert np.isinf(traversal_weights(cm, PlannerParams(allow_unknown=False))[0, 4])
    lethal = np.array([[0, 100, 252, 253, 254]], np.uint8)
    assert traversal_weights(lethal).tolist() == [[1.0, 1 + 200 / 252, 3.0, np.inf, np.inf]]


def test_blocked_start_enclosed_goal_and_cells_outside():
    cm = np.zeros((10, 10), np.uint8)
    cm[2, 2] = 254
    cm[6:9, 6:9] = 253
    cm[7, 7] = 0  # a free cell inside a ring of inscribed cells
    planner = GridPlanner(cm, 0.05)
    assert planner.plan((2, 2), [(0, 0), (5, 5)]) == [None, None]  # Smac's "start occupied"
    found, enclosed, blocked = planner.plan((0, 0), [(9, 9), (7, 7), (2, 2)])
    assert isinstance(found, PlannedPath) and enclosed is None and blocked is None
    with pytest.raises(ValueError, match=r"row 10, col 3.*10 rows x 10 columns"):
        planner.plan_one((0, 0), (10, 3))
    with pytest.raises(ValueError, match=r"row -1"):
        planner.plan_one((-1, 0), (3, 3))
    assert planner.plan_one((4, 4), (4, 4)).length_m == 0.0


def test_smac_cost_of_straight_lines():
    res, n = 0.05, 12
    cm = np.zeros((3, n + 1), np.uint8)
    line = np.stack([np.ones(n + 1, int), np.arange(n + 1)], axis=1)  # n steps, n + 1 cells
    assert smac_cost(line, cm, PlannerParams(), res) == pytest.approx(n * res)
    cm[1, :] = 90
    assert smac_cost(line, cm, PlannerParams(), res) == pytest.approx(n * res * (1 + 2 * 90 / 252))
    cm[1, 0] = 254  # the start is not charged
    assert smac_cost(line, cm, PlannerParams(), res) == pytest.approx(n * res * (1 + 2 * 90 / 252))
    cm[1, 5] = 254
    assert smac_cost(line, cm, PlannerParams(), res) == math.inf
    diag = np.stack([np.arange(3), np.arange(3)], axis=1)
    assert smac_cost(diag, np.zeros((3, 3), np.uint8), PlannerParams(), res) \
        == pytest.approx(2 * math.sqrt(2) * res)
    with pytest.raises(ValueError, match="8 neighbours"):
        smac_cost(np.array([[0, 0], [0, 2]]), cm, PlannerParams(), res)


def _truth(cm, obstacles=None, persons=None, statics=None, res=0.1):
    empty = np.zeros(cm.shape, bool)
    return TruthScene(cm, empty if obstacles is None else obstacles,
                      empty if persons is None else persons,
                      empty if statics is None else statics, res)


def test_collision_is_counted_on_the_truth_not_the_planned_map():
    planned = np.zeros((11, 30), np.uint8)
    path = GridPlanner(planned, 0.1).plan_one((5, 0), (5, 29))
    assert (path.cells[:, 0] == 5).all()  # the only optimal path is straight
    truth_cm = planned.copy()
    truth_cm[5, 10] = 254
    obstacles = truth_cm == 254
    s = score_path(path, _truth(truth_cm, obstacles))
    assert s.found and s.collision and not s.success and s.truth_cost == math.inf
    clean = score_path(path, _truth(planned))
    assert clean.success and not clean.collision
    assert clean.truth_cost == pytest.approx(2.9) and clean.min_person_m == math.inf
    # an inscribed cell of the truth fails the path without a collision
    truth_cm[5, 10] = 253
    s = score_path(path, _truth(truth_cm))
    assert not s.success and not s.collision
    lost = score_path(None, _truth(planned))
    assert not lost.found and not lost.success and not lost.collision
    assert math.isnan(lost.min_person_m) and math.isnan(lost.within_10_m)


def test_person_and_static_distances_along_a_path():
    res = 0.1
    cm = np.zeros((15, 30), np.uint8)
    persons = np.zeros(cm.shape, bool)
    persons[10, 10] = True
    statics = np.zeros(cm.shape, bool)
    statics[0, 25] = True
    path = GridPlanner(cm, res).plan_one((5, 0), (5, 29))
    s = score_path(path, _truth(cm, persons=persons, statics=statics, res=res))
    assert s.min_person_m == pytest.approx(0.5, abs=res)
    assert s.min_static_m == pytest.approx(0.5, abs=res)
    # entered cells (5, c) with (c - 10)² + 25 <= 100: c in 2..18, 17 steps of 0.1 m
    assert s.within_10_m == pytest.approx(1.7, abs=res)
    assert s.within_05_m == pytest.approx(0.1, abs=res)
    assert s.length_m == pytest.approx(2.9)


def test_passes_person():
    cm = np.zeros((30, 30), np.uint8)
    persons = np.zeros(cm.shape, bool)
    persons[10, 10] = True
    truth = _truth(cm, persons=persons, res=0.1)
    assert passes_person((0, 0), (20, 20), truth)  # straight through the person
    assert passes_person((3, 0), (3, 29), truth, within_m=1.0)  # 0.7 m at its closest
    assert not passes_person((3, 0), (3, 29), truth, within_m=0.5)
    assert not passes_person((25, 0), (25, 29), truth)
    assert not passes_person((0, 0), (20, 20), _truth(cm))  # no people at all


def test_draw_goals_respects_distance_bearing_and_free_known_cells():
    rng = np.random.default_rng(0)
    grid = GridSpec(60, 50, 0.1, -1.0, 2.0)
    cm = np.zeros(grid.shape, np.uint8)
    cm[rng.random(grid.shape) < 0.2] = 254
    cm[rng.random(grid.shape) < 0.2] = 255
    cm[rng.random(grid.shape) < 0.2] = 40
    robot = (2.0, 4.5)
    xs, ys = grid.cell_centres()
    for yaw, ahead in ((math.pi / 2, 45.0), (math.pi, 30.0)):
        goals = draw_goals(cm, grid, robot, yaw, np.random.default_rng(7), 40, (1.0, 2.5), ahead)
        assert len(goals) == 40 == len(set(goals))
        dys = []
        for r, c in goals:
            dx, dy = xs[c] - robot[0], ys[r] - robot[1]
            assert cm[r, c] == 0
            assert 1.0 <= math.hypot(dx, dy) <= 2.5
            off = (math.atan2(dy, dx) - yaw + math.pi) % (2 * math.pi) - math.pi
            assert abs(off) <= math.radians(ahead) + 1e-9
            dys.append(dy)
        if yaw == math.pi:  # facing -x: the draw straddles the ±pi wrap
            assert min(dys) < 0 < max(dys)
        again = draw_goals(cm, grid, robot, yaw, np.random.default_rng(7), 40, (1.0, 2.5), ahead)
        assert again == goals
        other = draw_goals(cm, grid, robot, yaw, np.random.default_rng(8), 40, (1.0, 2.5), ahead)
        assert other != goals
    d = np.hypot(xs[None, :] - robot[0], ys[:, None] - robot[1])
    qualifying = int(((cm == 0) & (d >= 1.0) & (d <= 1.5)).sum())
    every = draw_goals(cm, grid, robot, 0.0, rng, 10_000, (1.0, 1.5), 180.0)
    assert len(every) == len(set(every)) == qualifying > 0
    assert draw_goals(np.full(grid.shape, 254, np.uint8), grid, robot, 0.0, rng, 5) == []


@pytest.mark.parametrize("value, key", [
    (dict(cost_travel_multiplier=float("nan")), "cost_travel_multiplier"),
    (dict(cost_travel_multiplier=float("inf")), "cost_travel_multiplier"),
    (dict(cost_travel_multiplier=-1.0), "cost_travel_multiplier"),
    (dict(cost_travel_multiplier="2.0"), "cost_travel_multiplier"),
    (dict(cost_travel_multiplier=True), "cost_travel_multiplier"),
    (dict(allow_unknown="yes"), "allow_unknown"),
    (dict(allow_unknown=1), "allow_unknown"),
])
def test_params_refuse_bad_values_naming_the_key(value, key):
    with pytest.raises(PlannerParamError, match=key):
        PlannerParams(**value).check()
    with pytest.raises(PlannerParamError, match=key):
        PlannerParams.from_mapping(value)
    with pytest.raises(PlannerParamError, match=key):
        GridPlanner(np.zeros((3, 3), np.uint8), 0.05, PlannerParams(**value))


def test_params_from_a_yaml_section():
    import yaml

    section = yaml.safe_load("planner: {cost_travel_multiplier: 3, allow_unknown: false}")
    p = PlannerParams.from_mapping(section["planner"])
    assert p == PlannerParams(cost_travel_multiplier=3, allow_unknown=False)
    assert PlannerParams.from_mapping(None) == PlannerParams(2.0, True)
    with pytest.raises(PlannerParamError, match=r"cost_travel_multipler.*valid: "
                                                r"cost_travel_multiplier, allow_unknown"):
        PlannerParams.from_mapping({"cost_travel_multipler": 2.0})
    with pytest.raises(PlannerParamError, match="mapping"):
        PlannerParams.from_mapping([2.0])


# A process of its own: the benchmark pins itself to one CPU with the thread pools at 1.
BENCH = "tools/bench_planner.py"


def test_benchmark_runs_tiny_and_prints_the_ratio(tmp_path):
    out = tmp_path / "planner.json"
    p = run_python(BENCH, "--cells", 120, "--problems", 3, "--json", out, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "ratio baseline / planner" in p.stdout
    assert "same optimal cost in every problem: yes" in p.stdout
    import json

    figures = json.loads(out.read_text())
    assert figures["problems"] == 3 and figures["costs_equal"]
    assert figures["ratio_baseline"]["cpu"] > 0


@pytest.mark.parametrize("option", [("--problems", 0), ("--cells", -5), ("--resolution", 0)])
def test_benchmark_refuses_bad_options_in_one_line(option):
    p = run_python(BENCH, *option, timeout=300)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and option[0] in lines[0]
