#!/usr/bin/env python
"""Benchmark of the fused costmap's incremental per-frame update on one core, against the
full recompute of the same state in the same run.

Scene: the benchmarks' one synthetic hall (``riskmap.costmap.pipeline.benchmark.Hall``; metres
scale with the grid: the default 2000 x 2000 cells of 5 cm is 100 m x 100 m) with outer
walls, two blocks of rack rows, pillars and boxes (static); parked pallets (dynamic) and carts
driving up and down the aisles (dynamic, discs of 0.4 m radius); people walking along and
across the aisles (human, discs of 0.25 m, 1.0-1.4 m/s; two of them walk towards the robot's
start, so even 100 frames see people). A robot drives at 1 m/s along the aisles (0.1 m per
frame, 10 Hz) with a forward-facing depth camera as the renderer's sequences have it
(CAMERA_HEIGHT_M above the floor, pitched CAMERA_PITCH_DEG): ``--image`` pixels (default
640x480) over a ``--fov`` (default 90 deg) horizontal field of view, readings up to
``--range`` m (default 5) in the floor plane. Each frame's planar depth image and instance
masks (one per class, one per person) are rendered from the ground truth of that instant
(untimed; they stand for the camera and the detector): each pixel's ray runs over the hall's
raster and discs and stops at the first thing it meets below that thing's height, else on
the floor, else it has no reading.

Timed per frame: ``FusedCostmap.update_frame`` as a whole: every valid-depth pixel
back-projected into the world and kept in the height band (all of them obstacles, the masks'
ones labelled), at most ``--max-rays`` rays
(default ``MAX_RAYS``, 20000) back-projected, the points projected to cells, decay, ray-trace
clearing, marking, the people tracker, every class layer re-inflated in its changed windows, and the
semantic and classic masters. Every ``--full-every`` frames the
full recompute of the same state (every layer over the whole grid, proxemic costs, unknown
cells, both masters) is timed too and must equal the incremental costmaps cell for cell (the
script exits 1 otherwise). Pinned to one CPU with numba, OpenCV and BLAS threads at 1.
Prints wall and CPU milliseconds (median, 90th percentile, max), the update rate, and the
full recompute's median and its ratio to the update's.

Example:
    python tools/bench_fusion.py --frames 300
"""

import argparse
import math
import os
import sys
import time

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[var] = "1"

from riskmap.utils.cli import run_guarded  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

import numpy as np  # noqa: E402

from riskmap.costmap.fusion import FusedCostmap  # noqa: E402
from riskmap.costmap.geometry import GridSpec  # noqa: E402
from riskmap.costmap.labels import observe  # noqa: E402
from riskmap.costmap.params import MAX_RAYS, CostmapParams  # noqa: E402
from riskmap.costmap.pipeline.benchmark import (  # noqa: E402
    CAMERA_HEIGHT_M,
    CAMERA_PITCH_DEG,
    DepthCamera,
    Hall,
    add_grid_options,
    hall_frame,
    one_core,
    robot_path,
)

TARGET_HZ = 10.0


def stats(ms: np.ndarray) -> str:
    return (f"median {np.median(ms):7.2f} ms, p90 {np.percentile(ms, 90):7.2f}, "
            f"max {ms.max():7.2f}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    add_grid_options(p)
    for flag, default, what in (
            ("--frames", 300, "frames driven, 0.1 s apart"),
            ("--fov", 90.0, "the camera's horizontal field of view, degrees"),
            ("--range", 5.0, "the camera's range in the floor plane, m"),
            ("--max-rays", MAX_RAYS, "depth rays per frame for clearing"),
            ("--full-every", 10, "time (and check) the full recompute every N frames")):
        p.add_argument(flag, type=type(default), default=default, help=f"{what} (default "
                                                                       f"{default:g})")
    p.add_argument("--image", default="640x480", metavar="WxH",
                   help="the depth image's size in pixels (default 640x480)")
    p.add_argument("--rolling", action="store_true",
                   help="a robot-centred rolling window of the same size, not a world-fixed map")
    args = p.parse_args(argv)
    try:
        width, height = (int(v) for v in args.image.lower().split("x"))
    except ValueError:
        p.error(f"--image must be WIDTHxHEIGHT in pixels, got {args.image!r}")
    if args.frames < 1 or args.full_every < 1 or args.max_rays < 1 or min(width, height) < 1:
        p.error("--frames, --full-every, --max-rays and the --image size must be >= 1")
    one_core(args.cpu)
    params = CostmapParams()
    grid = GridSpec(args.cells, args.cells, args.resolution, 0.0, 0.0)
    hall = Hall(grid)
    dt, speed = 0.1, 1.0
    path = robot_path(hall, args.frames, speed, dt)
    cam = DepthCamera(width, height, math.radians(args.fov))
    print(f"grid {grid.width}x{grid.height} cells of {grid.resolution} m "
          f"({'rolling window' if args.rolling else 'world-fixed'}); hall with "
          f"{int((hall.raster == 1).sum())} static and {int((hall.raster == 2).sum())} dynamic "
          f"cells, {int((hall.movers0[:, 5] == 2).sum())} moving carts, "
          f"{int((hall.movers0[:, 5] == 3).sum())} people; robot at {speed} m/s, "
          f"{args.frames} frames {dt} s apart; depth camera {width}x{height} px over {args.fov:g} "
          f"deg, {CAMERA_HEIGHT_M} m up, pitch {CAMERA_PITCH_DEG:g} deg, {args.range:g} m, at "
          f"most {args.max_rays} rays per frame; obstacle_max_range {params.obstacle_max_range} m, "
          f"raytrace_max_range {params.raytrace_max_range} m; persistence (s): "
          + ", ".join(f"{k} {v.persistence_s:g}" for k, v in params.classes.items())
          + "; one core (pinned), numba and OpenCV threads 1")
    # Compile every kernel on a small map first, so that no frame pays for it.
    x0, y0 = path[0][0] - 100 * args.resolution, path[0][1] - 100 * args.resolution
    warm = FusedCostmap(params, GridSpec(200, 200, args.resolution, x0, y0),
                        rolling=args.rolling)
    for i in range(3):
        camera, depth, dets = hall_frame(hall, cam, path[0], i * dt, args.range)
        warm.update_frame(dets, depth, camera, i * dt, path[0], args.max_rays)
    warm.full_recompute()
    fusion = FusedCostmap(params, grid, rolling=args.rolling)
    wall, cpu, proj, full_wall, full_cpu, cells, boxes, tracked = ([] for _ in range(8))
    equal = True
    for i, pose in enumerate(path):
        t = i * dt
        camera, depth, dets = hall_frame(hall, cam, pose, t, args.range)
        # update_frame's two steps, timed apart: the frame's projection, then the fusion.
        t0, c0 = time.perf_counter(), time.thread_time()
        obs = observe(dets, depth, camera, params, args.max_rays)
        c1 = time.thread_time()
        upd = fusion.update(obs.points, obs.sensor_xy, obs.ray_ends_xy, t, pose, obs.humans,
                            obs.obstacles)
        t2, c2 = time.perf_counter(), time.thread_time()
        wall.append(t2 - t0)
        cpu.append(c2 - c0)
        proj.append(c1 - c0)
        cells.append(sum((b[1] - b[0]) * (b[3] - b[2]) for b in upd.windows))
        boxes.append(len(upd.windows))
        tracked.append(len(fusion.humans))
        if (i + 1) % args.full_every == 0 or i == len(path) - 1:
            t0, c0 = time.perf_counter(), time.thread_time()
            semantic, classic = fusion.full_recompute()
            full_wall.append(time.perf_counter() - t0)
            full_cpu.append(time.thread_time() - c0)
            same = (np.array_equal(semantic, fusion.semantic)
                    and np.array_equal(classic, fusion.classic))
            if not same:
                print(f"frame {i}: incremental costmaps DIFFER from the full recompute "
                      f"({int((semantic != fusion.semantic).sum())} semantic, "
                      f"{int((classic != fusion.classic).sum())} classic cells)",
                      file=sys.stderr)
            equal &= same
    wall, cpu = np.array(wall) * 1e3, np.array(cpu) * 1e3
    full_wall, full_cpu = np.array(full_wall) * 1e3, np.array(full_cpu) * 1e3
    known = float(fusion.seen.mean())
    print(f"after {len(path)} frames: {known:.1%} of the cells known, "
          f"{int((fusion.bits != 0).sum())} obstacle cells; people tracked in "
          f"{sum(n > 0 for n in tracked)} frames (at most {max(tracked)} at once); "
          f"recomputed per update: median {int(np.median(cells))} cells in "
          f"{np.median(boxes):g} windows ({np.median(cells) / grid.width / grid.height:.2%} "
          "of the grid)")
    print(f"incremental update (wall): {stats(wall)} -> {1e3 / np.median(wall):.1f} Hz")
    print(f"incremental update (CPU):  {stats(cpu)} -> {1e3 / np.median(cpu):.1f} Hz")
    proj = np.array(proj) * 1e3
    print(f"  of which projection (CPU): {stats(proj)}; fusion (CPU): "
          f"{stats(cpu - proj)}")
    print(f"full recompute (wall):     {stats(full_wall)} ({len(full_wall)} times)")
    print(f"full recompute (CPU):      {stats(full_cpu)}")
    print("full recompute / incremental update, medians: "
          f"{np.median(full_wall) / np.median(wall):.1f}x wall, "
          f"{np.median(full_cpu) / np.median(cpu):.1f}x CPU")
    hz = 1e3 / np.median(cpu)
    print(f"target >= {TARGET_HZ:g} Hz (<= {1e3 / TARGET_HZ:g} ms per update, CPU median): "
          f"{'met' if hz >= TARGET_HZ else 'MISSED'} ({hz:.1f} Hz)")
    print(f"incremental equals full recompute at every check: {'yes' if equal else 'NO'}")
    return 0 if equal else 1


if __name__ == "__main__":
    sys.exit(run_guarded(main))
