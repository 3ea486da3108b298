#!/usr/bin/env python
"""Benchmark of the semantic costmap update on one core against two baselines in the same run.

Scenes on a 2000x2000 grid of 5 cm cells (100 m x 100 m), largest radius 2 m (humans):
  hall    - the benchmarks' one warehouse (riskmap.costmap.pipeline.benchmark, the hall
            tools/bench_fusion.py drives through) at t = 0: walls, rack rows, pillars and
            boxes (static), pallets and carts (dynamic), 42 walking people (human, with
            velocities: proxemic costs), laser clutter without class (default), a 2 m
            unknown border;
  clutter - every class scattered at random over the whole map (0.2 % of cells each),
            people too: no free space for the windowing to skip (a hard case).
Two updates are timed, each reported on its own:
  semantic update - ``semantic_costmap``: every class layer, master maximum, proxemic costs
            and unknown handling, from the obstacle bit grid;
  one 2 m layer   - one inflation layer over all obstacles, no classes (what Nav2 measures).
Each is timed three ways, interleaved (one run of each per round, so that load from others
hits all alike) and with the same number of rounds:
  ours   - the windowed numba inflation;
  opencv - the baseline of the new Nav2 inflation layer's algorithm family: one exact
           Euclidean distance transform over the whole grid (cv2.distanceTransform, DIST_L2,
           DIST_MASK_PRECISE) + a cost lookup table per layer, then the maximum;
  scipy  - the straightforward reference: one scipy.ndimage.distance_transform_edt per layer
           + the cost formula.
All three must give equal costs (the script stops with exit 1 otherwise). Runs pinned to one
CPU with every thread pool (numba, OpenCV, BLAS) at 1. Prints cells/s (wall, best and
median), the CPU time of the best round, and the speed-ups over both baselines. Nav2's
published 81.8 M cells/s is printed as context only: it was measured on another machine.

Example:
    python tools/bench_costmap.py --repeat 20
"""

import argparse
import functools
import os
import sys
import time

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[var] = "1"


from riskmap.utils.cli import run_guarded  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from riskmap.costmap.geometry import GridSpec  # noqa: E402
from riskmap.costmap.inflation import (  # noqa: E402
    cost_of_distance,
    inflate_layers,
    layer_kernel,
    opencv_inflate_layers,
    reference_inflate_layers,
)
from riskmap.costmap.layers.obstacle import ObstacleGrid  # noqa: E402
from riskmap.costmap.master import semantic_costmap  # noqa: E402
from riskmap.costmap.params import CostmapParams  # noqa: E402
from riskmap.costmap.pipeline.benchmark import (  # noqa: E402
    Hall,
    add_grid_options,
    hall_scene,
    one_core,
)
from riskmap.costmap.types import Human  # noqa: E402

# cells/s, Nav2's new inflation layer, one thread, 2000x2000, 2 m; published for another
# machine (16 cores, 5 GHz), so context only, never a ratio.
NAV2_ANCHOR = 81.8e6


def clutter_scene(grid: GridSpec, seed: int = 0, density: float = 0.002):
    """Every class at random over the whole map (``density`` of the cells each) and 30
    people with velocities; nothing unknown."""
    rng = np.random.default_rng(seed)
    obs = ObstacleGrid.empty(grid)
    for name in obs.names:
        obs.add_mask(name, rng.random(grid.shape) < density)
    sx, sy = grid.width * grid.resolution, grid.height * grid.resolution
    humans = [Human(float(rng.uniform(0, sx)), float(rng.uniform(0, sy)),
                    float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1))) for _ in range(30)]
    return obs, humans, None


def timed_interleaved(fns: dict, repeat: int):
    """Run every callable once per round, ``repeat`` rounds; name -> (result, wall s, CPU s)."""
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    out = {}
    for _ in range(repeat):
        for k, fn in fns.items():
            t0, c0 = time.perf_counter(), time.thread_time()
            out[k] = fn()
            wall[k].append(time.perf_counter() - t0)
            cpu[k].append(time.thread_time() - c0)
    return {k: (out[k], np.array(wall[k]), np.array(cpu[k])) for k in fns}


def report(name: str, cells: int, wall: np.ndarray, cpu: np.ndarray) -> None:
    """One line: wall best/median and CPU time best, each as ms and M cells/s."""
    best, med, c = wall.min(), np.median(wall), cpu.min()
    print(f"  {name:34s} wall best {best * 1e3:8.2f} ms ({cells / best / 1e6:6.1f} M cells/s), "
          f"median {med * 1e3:8.2f} ms ({cells / med / 1e6:6.1f}); CPU time best "
          f"{c * 1e3:8.2f} ms ({cells / c / 1e6:6.1f} M cells/s)")


def speedups(runs: dict, cells: int) -> bool:
    """Print ours vs each baseline (best wall, median wall, best CPU); False if costs differ."""
    fast, wall, cpu = runs["ours"]
    equal = True
    for k in ("opencv", "scipy"):
        other, owall, ocpu = runs[k]
        same = np.array_equal(fast, other)
        equal &= same
        print(f"  speed-up vs {k}: {owall.min() / wall.min():5.1f}x (best wall), "
              f"{np.median(owall) / np.median(wall):5.1f}x (median wall), "
              f"{ocpu.min() / cpu.min():5.1f}x (CPU time); costs equal: "
              f"{'yes' if same else f'NO, {int((fast != other).sum())} cells differ'}")
    return equal


def formula_check(single: np.ndarray, radius: float, k: float, inscribed: float,
                  res: float, table_costs: np.ndarray) -> None:
    """Costs from OpenCV's float32 distances through the formula instead of the table.

    Prints how many cells differ from ``table_costs`` and how many of those lie at a distance
    exactly on the inflation or inscribed radius (untimed; a check of the distances).
    """
    d = cv2.distanceTransform((single == 0).view(np.uint8), cv2.DIST_L2,
                              cv2.DIST_MASK_PRECISE).astype(np.float64)
    costs = cost_of_distance(d * res, inscribed, radius, k)
    diff = costs != table_costs
    d2 = np.rint(d[diff] ** 2)
    on_radius = np.isclose(np.sqrt(d2) * res, radius) | np.isclose(np.sqrt(d2) * res, inscribed)
    print(f"  OpenCV float32 distances through the formula (no table): {int(diff.sum())} cells "
          f"differ from ours, {int(on_radius.sum())} of them exactly on a radius")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    add_grid_options(p)
    p.add_argument("--repeat", type=int, default=20,
                   help="timed rounds (one run of each implementation per round)")
    p.add_argument("--reference-repeat", type=int, default=None,
                   help="timed rounds of the scipy reference (default: --repeat); the "
                        "reference runs interleaved in the first rounds")
    p.add_argument("--scenes", nargs="+", default=["hall", "clutter"],
                   choices=["hall", "clutter"])
    args = p.parse_args(argv)
    ref_repeat = args.repeat if args.reference_repeat is None else args.reference_repeat
    if args.repeat < 1 or not 1 <= ref_repeat <= args.repeat:
        p.error("--repeat must be >= 1 and --reference-repeat in 1..--repeat")
    one_core(args.cpu)
    params = CostmapParams()
    grid = GridSpec(args.cells, args.cells, args.resolution, 0.0, 0.0)
    n = grid.width * grid.height
    print(f"grid {grid.width}x{grid.height} cells of {grid.resolution} m, radii (m): "
          + ", ".join(f"{k} {v.inflation_radius}" for k, v in params.classes.items())
          + f"; inscribed {params.inscribed_radius}; one core (pinned), numba and OpenCV "
          f"threads 1; {args.repeat} rounds ({ref_repeat} with scipy)")
    print(f"context only (published for another machine, not measured here): Nav2's new "
          f"inflation layer, {NAV2_ANCHOR / 1e6:.1f} M cells/s for one 2 m layer on 2000x2000")
    for scene in args.scenes:
        obs, humans, unknown = hall_scene(Hall(grid)) if scene == "hall" else clutter_scene(grid)
        counts = ", ".join(f"{name} {int(obs.mask(name).sum())}" for name in obs.names)
        print(f"\n[{scene}] obstacle cells: {counts}; people with velocity: {len(humans)}")
        update = functools.partial(semantic_costmap, obs, params, humans, unknown)
        # Nav2's anchor is one inflation layer: every obstacle, 2 m, no classes.
        single = (obs.bits != 0).astype(np.uint8)
        radius, k = 2.0, 3.0
        kern = [layer_kernel(0, params.inscribed_radius, radius, k, grid.resolution)]
        cases = {
            "semantic update": {
                "ours": functools.partial(update, method="fast"),
                "opencv": functools.partial(update, method="opencv"),
                "scipy": functools.partial(update, method="scipy")},
            "one 2 m layer, all obstacles": {
                "ours": functools.partial(inflate_layers, single, kern),
                "opencv": functools.partial(opencv_inflate_layers, single, kern),
                "scipy": functools.partial(reference_inflate_layers, single,
                                           [(0, radius, k)], params.inscribed_radius,
                                           grid.resolution)},
        }
        for case, fns in cases.items():
            for fn in fns.values():
                fn()  # compile / warm up
            runs = timed_interleaved(fns, ref_repeat)
            if args.repeat > ref_repeat:
                rest = timed_interleaved({k: fns[k] for k in ("ours", "opencv")},
                                         args.repeat - ref_repeat)
                runs.update({k: (rest[k][0], np.concatenate([runs[k][1], rest[k][1]]),
                                 np.concatenate([runs[k][2], rest[k][2]])) for k in rest})
            print(f" {case}:")
            report("ours", n, *runs["ours"][1:])
            report("opencv EDT + cost table (baseline)", n, *runs["opencv"][1:])
            report("scipy EDT + formula (reference)", n, *runs["scipy"][1:])
            if not speedups(runs, n):
                print(f"{scene}, {case}: costs DIFFER between implementations", file=sys.stderr)
                return 1
            if case.startswith("one"):
                formula_check(single, radius, k, params.inscribed_radius, grid.resolution,
                              runs["ours"][0])
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
