#!/usr/bin/env python
"""Benchmark of the global planner (riskmap.navigation.GridPlanner) on one core against
scipy's Dijkstra on the same graph, in the same run.

Map: a synthetic warehouse on a --cells x --cells grid of --resolution m (default 400 x 400
of 5 cm, 20 m x 20 m), seeded: outer walls and rack rows (static), boxes (dynamic), walking
people as two legs each (human: 2 m margins and proxemic costs), an unknown patch in one
corner; the semantic costmap of riskmap.costmap (semantic_costmap), so the costs are real
costmap costs. Problems: --problems start/goal pairs 4-9 m apart, both on free cells (cost
0), the start uniform over them, the goal uniform over those at that distance.

Timed per problem, interleaved (the order alternates per problem):
  planner  - GridPlanner(costmap, resolution, params).plan_one(start, goal) as a whole:
             traversal weights, building the MCP_Geometric, the search (it stops once the
             goal is settled) and the traceback: the honest cost of one problem;
  baseline - scipy.sparse.csgraph.dijkstra(graph, indices=start, min_only=True,
             limit=the goal's optimal cost x (1 + 1e-9)) on the same 8-connected graph
             (edge a->b of length L m weighs L (w_a + w_b) / 2, MCP's rule): the limit stops
             it once every node nearer than the goal is settled, as a search with the goal
             as target would (an oracle stop, the most favourable to the baseline);
             the graph (CSR, built once per map) is timed apart;
  baseline, whole map - the same without limit (every reachable node), for context.
Both must find the same optimal cost per problem (to 1e-6 relative; exit 1 otherwise).
Runs pinned to one CPU with the thread pools at 1. Prints median and p90 ms per problem
(wall and CPU time) and the ratio baseline / planner of the medians.

Example:
    python tools/bench_planner.py --problems 50 --json planner.json
"""

import functools
import math
import os
import sys
import time

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[var] = "1"

from riskmap.utils.cli import fail, run_guarded  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

import numpy as np  # noqa: E402
from scipy.sparse import csr_matrix  # noqa: E402
from scipy.sparse.csgraph import dijkstra  # noqa: E402

from riskmap.costmap.geometry import MAX_CELLS, GridSpec  # noqa: E402
from riskmap.costmap.layers.obstacle import ObstacleGrid  # noqa: E402
from riskmap.costmap.master import semantic_costmap  # noqa: E402
from riskmap.costmap.params import RESOLUTION_M, CostmapParams  # noqa: E402
from riskmap.costmap.pipeline.benchmark import one_core  # noqa: E402
from riskmap.costmap.types import Human  # noqa: E402
from riskmap.navigation import GridPlanner, PlannerParams, draw_goals  # noqa: E402
from riskmap.navigation.planner import cell_centre, traversal_weights  # noqa: E402
from riskmap.utils.atomic import write_json  # noqa: E402
from riskmap.utils.help_format import parser  # noqa: E402

TARGET_MS = 50.0  # median per problem at 20 m x 20 m, 5 cm
DISTANCE_M = (4.0, 9.0)
MIN_SIDE_M = 3.0  # the smallest warehouse: its walls and a box inside them
RTOL = 1e-6
# 8 neighbours (drow, dcol); each gives the edges cell -> cell + offset
OFFSETS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


def _rect(mask, grid, x0, y0, x1, y1):
    """Mark the cells whose centres lie in [x0, x1] x [y0, y1] (m)."""
    xs, ys = grid.cell_centres()
    mask[np.ix_((ys >= y0) & (ys <= y1), (xs >= x0) & (xs <= x1))] = True


def _disc(mask, grid, x, y, radius):
    xs, ys = grid.cell_centres()
    mask |= (xs[None, :] - x) ** 2 + (ys[:, None] - y) ** 2 <= radius ** 2


def warehouse(grid: GridSpec, seed: int = 0) -> np.ndarray:
    """The semantic costmap (uint8) of a seeded warehouse scaled to the grid (see --help)."""
    rng = np.random.default_rng(seed)
    size = min(grid.width, grid.height) * grid.resolution
    obs = ObstacleGrid.empty(grid)
    static = np.zeros(grid.shape, bool)
    for x0, y0, x1, y1 in ((0, 0, size, 0.2), (0, size - 0.2, size, size),
                           (0, 0, 0.2, size), (size - 0.2, 0, size, size)):
        _rect(static, grid, x0, y0, x1, y1)
    # Rack rows 1 m deep every 4.5 m (3.5 m aisles), a 2.5 m cross aisle in the middle.
    y = 3.0
    while y + 1.0 <= size - 2.5:
        for x0, x1 in ((2.5, size / 2 - 1.25), (size / 2 + 1.25, size - 2.5)):
            if x1 > x0:
                _rect(static, grid, x0, y, x1, y + 1.0)
        y += 4.5
    obs.add_mask("static", static)
    dynamic = np.zeros(grid.shape, bool)
    for _ in range(max(1, round(size ** 2 / 50))):  # boxes and pallets
        x, y = rng.uniform(1.0, size - 1.6, 2)
        _rect(dynamic, grid, x, y, x + 0.6, y + 0.4)
    obs.add_mask("dynamic", dynamic)
    human = np.zeros(grid.shape, bool)
    humans = []
    for _ in range(max(1, round(size ** 2 / 100))):
        x, y = rng.uniform(1.0, size - 1.0, 2)
        heading = rng.uniform(-np.pi, np.pi)
        side = np.array([-np.sin(heading), np.cos(heading)]) * 0.12
        _disc(human, grid, x + side[0], y + side[1], 0.07)
        _disc(human, grid, x - side[0], y - side[1], 0.07)
        speed = rng.uniform(0.3, 1.4)
        humans.append(Human(x, y, speed * np.cos(heading), speed * np.sin(heading)))
    obs.add_mask("human", human)
    unknown = np.zeros(grid.shape, bool)
    _rect(unknown, grid, 0.2, 0.2, 0.2 + size / 10, 0.2 + size / 10)
    return semantic_costmap(obs, CostmapParams(), humans, unknown)


def mcp_graph(weights: np.ndarray, resolution: float) -> csr_matrix:
    """The 8-connected graph of finite-weight cells, node = row * W + col; edge a -> b of
    length L m weighs L (w_a + w_b) / 2 (MCP_Geometric's rule)."""
    h, w = weights.shape
    idx = np.arange(h * w).reshape(h, w)
    src, dst, wt = [], [], []
    for dr, dc in OFFSETS:
        a = (slice(max(0, -dr), h - max(0, dr)), slice(max(0, -dc), w - max(0, dc)))
        b = (slice(max(0, dr), h - max(0, -dr)), slice(max(0, dc), w - max(0, -dc)))
        wa, wb = weights[a], weights[b]
        ok = np.isfinite(wa) & np.isfinite(wb)
        length = resolution * (math.sqrt(2.0) if dr and dc else 1.0)
        src.append(idx[a][ok])
        dst.append(idx[b][ok])
        wt.append(length * (wa[ok] + wb[ok]) / 2)
    return csr_matrix((np.concatenate(wt), (np.concatenate(src), np.concatenate(dst))),
                      shape=(h * w, h * w))


def draw_problems(costmap: np.ndarray, grid: GridSpec, n: int, seed: int):
    """``n`` (start, goal) cell pairs on free cells, DISTANCE_M apart; None if none exist."""
    rng = np.random.default_rng(seed)
    rows, cols = np.nonzero(costmap == 0)
    out = []
    for _ in range(100 * n):
        if len(out) == n or not len(rows):
            break
        i = int(rng.integers(len(rows)))
        start = (int(rows[i]), int(cols[i]))
        goals = draw_goals(costmap, grid, cell_centre(grid, start), 0.0, rng, 1,
                           DISTANCE_M, ahead_deg=180.0)
        if goals:
            out.append((start, goals[0]))
    return out if len(out) == n else None


def timed(fn):
    """(result, wall ms, CPU ms) of one call."""
    t0, c0 = time.perf_counter(), time.thread_time()
    out = fn()
    return out, (time.perf_counter() - t0) * 1e3, (time.thread_time() - c0) * 1e3


def figures(ms: np.ndarray) -> dict:
    return {"median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90))}


def main(argv=None) -> int:
    p = parser(__doc__)
    p.add_argument("--problems", type=int, default=50, help="start/goal pairs timed")
    p.add_argument("--seed", type=int, default=0, help="seed of the map and the problems")
    p.add_argument("--cells", type=int, default=400, help="grid side in cells")
    p.add_argument("--resolution", type=float, default=RESOLUTION_M, help="cell size (m)")
    p.add_argument("--cpu", type=int, default=None,
                   help="CPU to pin to (default: the first allowed one)")
    p.add_argument("--json", default=None, metavar="OUT", help="also write the figures here")
    args = p.parse_args(argv)
    if args.problems < 1:
        return fail(f"--problems must be >= 1, got {args.problems}")
    if args.cells < 2:
        return fail(f"--cells must be >= 2, got {args.cells}")
    if not (math.isfinite(args.resolution) and args.resolution > 0):
        return fail(f"--resolution must be a finite number of metres > 0, got {args.resolution}")
    if args.cells * args.resolution < MIN_SIDE_M or args.cells ** 2 > MAX_CELLS:
        return fail(f"--cells {args.cells} x --resolution {args.resolution:g}: the warehouse "
                    f"needs a side of at least {MIN_SIDE_M:g} m (its walls, racks and aisles) "
                    f"and at most {MAX_CELLS:.0e} cells")
    if args.cpu is not None and args.cpu < 0:
        return fail(f"--cpu must be a CPU number >= 0, got {args.cpu}")
    try:
        pinned = one_core(args.cpu)
    except OSError as e:
        return fail(f"--cpu {args.cpu}: cannot pin to it ({e.strerror}); allowed CPUs: "
                    f"{sorted(os.sched_getaffinity(0))}")
    params = PlannerParams()
    grid = GridSpec(args.cells, args.cells, args.resolution, 0.0, 0.0)
    costmap = warehouse(grid, args.seed)
    problems = draw_problems(costmap, grid, args.problems, args.seed)
    if problems is None:
        return fail(f"found no {args.problems} start/goal pairs on free cells "
                    f"{DISTANCE_M[0]:g}-{DISTANCE_M[1]:g} m apart on a {args.cells} x "
                    f"{args.cells} grid of {args.resolution:g} m: use a larger grid")
    side = args.cells * args.resolution
    print(f"grid {args.cells}x{args.cells} cells of {args.resolution:g} m ({side:g} m x "
          f"{side:g} m), seed {args.seed}: {np.mean(costmap == 0):.1%} free, "
          f"{np.mean((costmap > 0) & (costmap < 253)):.1%} costed, "
          f"{np.mean(costmap >= 253) - np.mean(costmap == 255):.1%} inscribed/lethal, "
          f"{np.mean(costmap == 255):.1%} unknown; planner cost_travel_multiplier "
          f"{params.cost_travel_multiplier:g}, allow_unknown {params.allow_unknown}; "
          f"{len(problems)} problems {DISTANCE_M[0]:g}-{DISTANCE_M[1]:g} m apart; one core "
          f"(pinned: {pinned})")
    builds = [timed(lambda: mcp_graph(traversal_weights(costmap, params), args.resolution))
              for _ in range(3)]
    graph = builds[0][0]
    build_wall, build_cpu = (float(np.median([b[k] for b in builds])) for k in (1, 2))
    print(f"baseline graph (CSR, once per map, not in the per-problem times): {graph.nnz} "
          f"edges, median of 3 builds {build_wall:.1f} ms wall, {build_cpu:.1f} ms CPU")
    w = grid.width

    def planner(start, goal):
        return GridPlanner(costmap, args.resolution, params).plan_one(start, goal)

    def baseline(start, limit):
        return dijkstra(graph, directed=True, indices=start[0] * w + start[1], min_only=True,
                        limit=limit)

    planner(*problems[0])  # warm-up: imports, first allocations
    baseline(problems[0][0], np.inf)
    times = {k: ([], []) for k in ("planner", "baseline", "whole map")}
    differ, unreachable, lengths = [], 0, []
    for i, (start, goal) in enumerate(problems):
        g = goal[0] * w + goal[1]
        full, wall, cpu = timed(functools.partial(baseline, start, np.inf))
        times["whole map"][0].append(wall)
        times["whole map"][1].append(cpu)
        best = float(full[g])
        limit = best * (1 + 1e-9) if np.isfinite(best) else np.inf
        runs = {"planner": functools.partial(planner, start, goal),
                "baseline": functools.partial(baseline, start, limit)}
        for k in (runs if i % 2 == 0 else reversed(runs)):
            out, wall, cpu = timed(runs[k])
            times[k][0].append(wall)
            times[k][1].append(cpu)
            if k == "planner":
                path = out
            else:
                limited = float(out[g])
        cost = path.cost if path is not None else math.inf
        unreachable += path is None
        if path is not None:
            lengths.append(path.length_m)
        same = (cost == best == limited if not np.isfinite(best)
                else abs(cost - best) <= RTOL * best and abs(limited - best) <= RTOL * best)
        if not same:
            differ.append(f"problem {i} {start}->{goal}: planner {cost!r}, baseline "
                          f"{limited!r}, whole map {best!r}")
    ms = {k: (np.array(v[0]), np.array(v[1])) for k, v in times.items()}
    print(f"paths: {len(lengths)} found (median length {np.median(lengths) if lengths else 0:.2f}"
          f" m), {unreachable} unreachable")
    result = {"cells": args.cells, "resolution": args.resolution, "problems": len(problems),
              "seed": args.seed, "graph_build_ms": build_wall, "unreachable": unreachable,
              "cpu": pinned, "baseline_call": "dijkstra(indices=start, min_only=True, "
                                              "limit=optimal cost x (1 + 1e-9))"}
    for k, label in (("planner", "planner (weights + MCP build + search + traceback)"),
                     ("baseline", "baseline: scipy dijkstra, limit = goal's cost"),
                     ("whole map", "baseline: scipy dijkstra, whole map")):
        wall, cpu = ms[k]
        fw, fc = figures(wall), figures(cpu)
        print(f"  {label:52s} wall median {fw['median_ms']:7.2f} ms, p90 {fw['p90_ms']:7.2f};"
              f" CPU median {fc['median_ms']:7.2f} ms, p90 {fc['p90_ms']:7.2f}")
        result[k] = {"wall": fw, "cpu": fc}
    for k in ("baseline", "whole map"):
        rw = np.median(ms[k][0]) / np.median(ms["planner"][0])
        rc = np.median(ms[k][1]) / np.median(ms["planner"][1])
        print(f"ratio {k} / planner (medians): {rw:.2f}x wall, {rc:.2f}x CPU")
        result[f"ratio_{k.replace(' ', '_')}"] = {"wall": float(rw), "cpu": float(rc)}
    fresh = build_cpu + np.median(ms["whole map"][1])
    print(f"context: the baseline on a fresh map (graph build + whole-map search, CPU) "
          f"{fresh:.2f} ms, {fresh / np.median(ms['planner'][1]):.2f}x the planner")
    result["baseline_fresh_map_cpu_ms"] = float(fresh)
    med = float(np.median(ms["planner"][1]))
    met = med <= TARGET_MS
    print(f"target: median <= {TARGET_MS:g} ms per problem at 20 m x 20 m, 5 cm (planner, CPU "
          f"median): {'met' if met else 'MISSED'} ({med:.2f} ms"
          + ("" if (args.cells, args.resolution) == (400, RESOLUTION_M)
             else ", on another grid") + ")")
    print(f"same optimal cost in every problem: {'yes' if not differ else 'NO'}")
    result.update(target_ms=TARGET_MS, target_met=met, costs_equal=not differ)
    if args.json:
        write_json(args.json, result, indent=1)
    for line in differ:
        print(line, file=sys.stderr)
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
