#!/usr/bin/env python
"""Benchmark of the fused costmap's incremental per-frame update on one core, against the
full recompute of the same state in the same run.

Scene (metres scale with the grid: the default 2000 x 2000 cells of 5 cm is 100 m x 100 m):
a hall with outer walls, two blocks of rack rows, pillars and boxes (static); parked pallets
(dynamic) and carts driving up and down the aisles (dynamic, discs of 0.4 m radius); people
walking along and across the aisles (human, discs of 0.25 m, 1.0-1.4 m/s; two of them walk
towards the robot's start, so even 100 frames see people); things stand
STATIC_M, DYNAMIC_M and HUMAN_M high. A robot drives at 1 m/s along the aisles (0.1 m per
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
(default 20000) back-projected, the points projected to cells, decay, ray-trace clearing,
marking, the people tracker, every class layer re-inflated in its changed windows, and the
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
from numba import njit  # noqa: E402

from riskmap.costmap.fusion import FusedCostmap, frame_observation  # noqa: E402
from riskmap.costmap.geometry import Camera, GridSpec  # noqa: E402
from riskmap.costmap.params import CostmapParams  # noqa: E402
from riskmap.costmap.pipeline.benchmark import add_grid_options, one_core  # noqa: E402
from riskmap.costmap.types import Detection  # noqa: E402

CLASSES = ("static", "dynamic", "human")  # ground-truth ids 1, 2, 3
# Heights (m) of the raster's classes 1, 2 and of people: racks and walls are taller than
# the band's 2 m top, pallets and carts about 1 m, people 1.7 m.
STATIC_M, DYNAMIC_M, HUMAN_M = 3.0, 1.0, 1.7
# The renderer's sequence camera (riskmap.render.sequence): 1.2 m up, 5 deg down.
CAMERA_HEIGHT_M, CAMERA_PITCH_DEG = 1.2, -5.0
TARGET_HZ = 10.0


class Hall:
    """Ground truth: a uint8 raster of fixed things (class id per cell) and moving discs."""

    def __init__(self, grid: GridSpec, seed: int = 0):
        self.grid = grid
        rng = np.random.default_rng(seed)
        sx, sy = grid.width * grid.resolution, grid.height * grid.resolution
        self.size = (sx, sy)
        self.raster = np.zeros(grid.shape, np.uint8)
        fill = self.fill
        for box in ((0, 0, sx, 0.2), (0, sy - 0.2, sx, sy), (0, 0, 0.2, sy), (sx - 0.2, 0, sx, sy)):
            fill(1, *box)
        # Rack rows 1.1 m deep with 3.5 m aisles, in two blocks left and right of a 8 m
        # cross aisle, in the lower and the upper half; pillars along the middle.
        self.aisles = []
        for half in (0.0, 0.46 * sy):
            for row in range(8):
                y = 0.08 * sy + half + row * 4.6
                for x0 in (0.06 * sx, 0.54 * sx):
                    fill(1, x0, y, x0 + 0.4 * sx, y + 1.1)
                if row < 7:
                    self.aisles.append(y + 1.1 + 1.75)
        for x in np.arange(5.0, sx - 1, 12.0):
            for y in (0.45 * sy, 0.5 * sy):
                fill(1, x, y, x + 0.4, y + 0.4)
        # Boxes (static) and pallets (dynamic, parked) against the racks along the aisles.
        for cls, n, (w, h) in ((1, 150, (0.6, 0.6)), (2, 120, (1.2, 0.8))):
            for _ in range(n):
                y = rng.choice(self.aisles) + rng.choice([-1.0, 1.0]) * (1.75 - h / 2 - 0.05)
                x = rng.uniform(0.07 * sx, 0.93 * sx)
                fill(cls, x - w / 2, y - h / 2, x + w / 2, y + h / 2)
        # Moving discs: carts along aisles, people along aisles and across the cross aisle.
        # Some of each on the robot's way (aisles 1 and 8, the cross aisle), the rest anywhere.
        movers = []
        for aisle in (*[self.aisles[1]] * 3, *[self.aisles[8]] * 3, *rng.choice(self.aisles, 10)):
            movers.append((rng.uniform(0.1, 0.9) * sx, aisle + rng.uniform(-0.8, 0.8),
                           rng.choice([-0.6, 0.6]), 0.0, 0.4, 2))
        for i in range(40):
            speed = rng.uniform(1.0, 1.4) * rng.choice([-1.0, 1.0])
            if i < 12 or rng.random() < 0.7:
                aisle = self.aisles[(1, 8)[i % 2]] if i < 8 else rng.choice(self.aisles)
                movers.append((rng.uniform(0.1, 0.9) * sx, aisle + rng.uniform(-1.0, 1.0),
                               speed, 0.0, 0.25, 3))
            else:
                movers.append((0.5 * sx + rng.uniform(-3, 3), rng.uniform(0.1, 0.9) * sy,
                               0.0, speed, 0.25, 3))
        # Two people walking towards the robot's start, 4 and 7 m ahead in its first aisle,
        # so that even a short run (--frames 100) times the tracker and the human layer.
        for ahead, side in ((4.0, 0.8), (7.0, -0.9)):
            movers.append((0.04 * sx + ahead, self.aisles[1] + side, -1.1, 0.0, 0.25, 3))
        self.movers0 = np.array(movers, np.float64)

    def fill(self, cls: int, x0: float, y0: float, x1: float, y1: float) -> None:
        """Class ``cls`` on the cells whose centres lie in [x0, x1] x [y0, y1] (m)."""
        g = self.grid
        c0, c1 = (int(math.ceil((v - g.origin_x) / g.resolution - 0.5)) for v in (x0, x1))
        r0, r1 = (int(math.ceil((v - g.origin_y) / g.resolution - 0.5)) for v in (y0, y1))
        c1, r1 = max(c1, c0 + 1), max(r1, r0 + 1)  # at least one cell
        self.raster[max(0, r0):max(0, r1), max(0, c0):max(0, c1)] = cls

    def movers(self, t: float) -> np.ndarray:
        """(K, 6) x, y, vx, vy, radius, class of the moving discs at time ``t`` (s); each
        goes back and forth along its line within the hall's inner 80 %."""
        m = self.movers0.copy()
        for axis, size in ((0, self.size[0]), (1, self.size[1])):
            lo, span = 0.1 * size, 0.8 * size
            p = (m[:, axis] - lo + m[:, 2 + axis] * t) % (2 * span)
            back = p > span
            m[:, axis] = lo + np.where(back, 2 * span - p, p)
            m[:, 2 + axis] *= np.where(back, -1.0, 1.0)
        return m


@njit(cache=True, nogil=True)
def _render(raster, ox, oy, res, sx, sy, cam_h, dirs, max_range, heights, discs, out_depth,
            out_cls, out_who):
    """Planar depth of each pixel's ray (camera frame z = 1 in ``dirs``, world axes), its
    class (0: floor or none) and disc (-1: none); no reading: inf."""
    h, w = raster.shape
    for i in range(dirs.shape[0]):
        out_depth[i], out_cls[i], out_who[i] = np.inf, 0, -1
        horiz = math.hypot(dirs[i, 0], dirs[i, 1])
        if horiz < 1e-9:
            continue
        dx, dy, tan_e = dirs[i, 0] / horiz, dirs[i, 1] / horiz, dirs[i, 2] / horiz
        s_floor = cam_h / -tan_e if tan_e < 0 else math.inf
        limit = min(max_range, s_floor)
        # Exact grid walk from the camera's cell; a thing is hit where the ray is below its
        # height on entering its cell.
        fx, fy = (sx - ox) / res, (sy - oy) / res
        cx, cy = int(math.floor(fx)), int(math.floor(fy))
        stx = 1 if dx > 0 else -1
        sty = 1 if dy > 0 else -1
        tdx = abs(res / dx) if dx != 0 else math.inf
        tdy = abs(res / dy) if dy != 0 else math.inf
        tmx = ((cx + (dx > 0)) - fx) * res / dx if dx != 0 else math.inf
        tmy = ((cy + (dy > 0)) - fy) * res / dy if dy != 0 else math.inf
        t_hit, cls, who = math.inf, 0, -1
        t = 0.0
        while t <= limit:
            if not (0 <= cx < w and 0 <= cy < h):
                break
            c = raster[cy, cx]
            if c and cam_h + t * tan_e <= heights[c]:
                t_hit, cls = t, c
                break
            if tmx < tmy:
                t, tmx, cx = tmx, tmx + tdx, cx + stx
            else:
                t, tmy, cy = tmy, tmy + tdy, cy + sty
        for k in range(discs.shape[0]):
            px, py = sx - discs[k, 0], sy - discs[k, 1]
            b = dx * px + dy * py
            disc = b * b - (px * px + py * py - discs[k, 4] ** 2)
            if disc >= 0:
                tk = -b - math.sqrt(disc)
                kc = int(discs[k, 5])
                if 0 < tk < min(t_hit, limit) and cam_h + tk * tan_e <= heights[kc]:
                    t_hit, cls, who = tk, kc, k
        if cls:
            t_hit += 0.25 * res  # just inside the thing hit
        elif s_floor <= max_range:
            t_hit = s_floor
        else:
            continue
        out_depth[i] = t_hit / horiz  # planar depth: the ray's camera z is 1 per unit
        out_cls[i] = cls
        out_who[i] = who


class DepthCamera:
    """The robot's forward camera: ``width`` x ``height`` px, horizontal field of view
    ``fov`` rad, square pixels, CAMERA_HEIGHT_M up, pitched CAMERA_PITCH_DEG."""

    def __init__(self, width: int, height: int, fov: float):
        f = width / 2 / math.tan(fov / 2)
        self.K = np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2],
                           [0.0, 0.0, 1.0]])
        v, u = np.mgrid[0:height, 0:width]
        self.rays = np.stack([(u - self.K[0, 2]) / f, (v - self.K[1, 2]) / f,
                              np.ones(u.shape)], axis=-1).reshape(-1, 3)
        self.width, self.height = width, height

    def at(self, x: float, y: float, yaw: float) -> Camera:
        """The camera on a robot at (x, y) m heading ``yaw`` rad (OpenCV camera axes)."""
        p = math.radians(CAMERA_PITCH_DEG)
        fwd = np.array([math.cos(p) * math.cos(yaw), math.cos(p) * math.sin(yaw), math.sin(p)])
        right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
        T = np.eye(4)
        T[:3, :3] = np.column_stack([right, np.cross(fwd, right), fwd])
        T[:3, 3] = (x, y, CAMERA_HEIGHT_M)
        return Camera(self.width, self.height, self.K, T)


def robot_path(hall: Hall, frames: int, speed: float, dt: float):
    """(x, y, yaw) per frame: along the second aisle, up the cross aisle, back along the
    second aisle of the upper half, and so on (a loop), at ``speed`` m/s."""
    sx, _ = hall.size
    a0, a1 = hall.aisles[1], hall.aisles[8]
    pts = np.array([(0.04 * sx, a0), (0.5 * sx, a0), (0.5 * sx, a1), (0.04 * sx, a1),
                    (0.04 * sx, a0)])
    seg = np.diff(pts, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    out = []
    for i in range(frames):
        s = (i * speed * dt) % lengths.sum()
        k = int(np.searchsorted(np.cumsum(lengths), s, side="right"))
        f = (s - lengths[:k].sum()) / lengths[k]
        x, y = pts[k] + f * seg[k]
        out.append((float(x), float(y), float(math.atan2(seg[k, 1], seg[k, 0]))))
    return out


def frame(hall: Hall, cam: DepthCamera, pose, t: float, max_range: float):
    """The camera's frame at pose (x, y, yaw), time t: its Camera, planar depth (H, W, m)
    and detections (one mask per class, one per person)."""
    camera = cam.at(*pose)
    dirs = cam.rays @ camera.world_from_camera[:3, :3].T
    movers = hall.movers(t)
    n = len(dirs)
    depth, cls, who = np.empty(n, np.float32), np.empty(n, np.uint8), np.empty(n, np.int64)
    g = hall.grid
    _render(hall.raster, g.origin_x, g.origin_y, g.resolution, pose[0], pose[1],
            CAMERA_HEIGHT_M, dirs, max_range, np.array([0.0, STATIC_M, DYNAMIC_M, HUMAN_M]),
            movers, depth, cls, who)
    shape = (cam.height, cam.width)
    cls, who = cls.reshape(shape), who.reshape(shape)
    dets = [Detection(cls == i + 1, name) for i, name in enumerate(CLASSES[:2])
            if (cls == i + 1).any()]
    dets += [Detection(who == k, "human") for k in np.unique(who[cls == 3])]
    return camera, depth.reshape(shape), dets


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
            ("--max-rays", 20000, "depth rays per frame for clearing"),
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
        camera, depth, dets = frame(hall, cam, path[0], i * dt, args.range)
        warm.update_frame(dets, depth, camera, i * dt, path[0], args.max_rays)
    warm.full_recompute()
    fusion = FusedCostmap(params, grid, rolling=args.rolling)
    wall, cpu, proj, full_wall, full_cpu, cells, boxes, tracked = ([] for _ in range(8))
    equal = True
    for i, pose in enumerate(path):
        t = i * dt
        camera, depth, dets = frame(hall, cam, pose, t, args.range)
        # update_frame's two steps, timed apart: the frame's projection, then the fusion.
        t0, c0 = time.perf_counter(), time.thread_time()
        obs = frame_observation(dets, depth, camera, params, args.max_rays)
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
