"""What the costmap benchmarks (``tools/bench_costmap.py``, ``tools/bench_fusion.py``)
share: the grid options, running on one core and the one synthetic hall.

The hall (:class:`Hall`, metres scale with the grid: 2000 x 2000 cells of 5 cm is 100 m x
100 m): outer walls, two blocks of rack rows, pillars and boxes (static); parked pallets
(dynamic) and carts driving up and down the aisles (dynamic, discs of 0.4 m radius); people
walking along and across the aisles (human, discs of 0.25 m, 1.0-1.4 m/s; two of them walk
towards the robot's start); things stand STATIC_M, DYNAMIC_M and HUMAN_M high.
``bench_fusion`` drives a robot through it (:func:`robot_path`) with a forward depth camera
(:class:`DepthCamera`) and renders each frame's depth and masks (:func:`hall_frame`);
``bench_costmap`` takes the whole hall at one instant as one obstacle grid
(:func:`hall_scene`).

BLAS and OpenMP read their thread counts when they load: the scripts set
``OMP_NUM_THREADS`` and the like to 1 before they import numpy.
"""

from __future__ import annotations

import argparse
import math
import os

import cv2
import numba
import numpy as np
from numba import njit

from riskmap.costmap.geometry import Camera, GridSpec
from riskmap.costmap.layers.obstacle import ObstacleGrid
from riskmap.costmap.params import RESOLUTION_M
from riskmap.costmap.types import Detection, Human

CLASSES = ("static", "dynamic", "human")  # the hall's class ids 1, 2, 3
# Heights (m) of the raster's classes 1, 2 and of people: racks and walls are taller than
# the band's 2 m top, pallets and carts about 1 m, people 1.7 m.
STATIC_M, DYNAMIC_M, HUMAN_M = 3.0, 1.0, 1.7
# The renderer's sequence camera (riskmap.render.sequence): 1.2 m up, 5 deg down.
CAMERA_HEIGHT_M, CAMERA_PITCH_DEG = 1.2, -5.0


def add_grid_options(parser: argparse.ArgumentParser) -> None:
    """``--cells`` (grid side, default 2000), ``--resolution`` (m, default RESOLUTION_M),
    ``--cpu``."""
    parser.add_argument("--cells", type=int, default=2000,
                        help="grid side in cells (default 2000)")
    parser.add_argument("--resolution", type=float, default=RESOLUTION_M,
                        help=f"cell size m (default {RESOLUTION_M:g})")
    parser.add_argument("--cpu", type=int, default=None,
                        help="CPU to pin to (default: the first allowed one)")


def one_core(cpu: int | None = None) -> int | None:
    """Pin this process to one CPU (default: the first allowed) and run numba's and OpenCV's
    thread pools with one thread; the CPU, or None where pinning is not supported."""
    pinned = None
    if hasattr(os, "sched_setaffinity"):
        pinned = cpu if cpu is not None else min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {pinned})
    numba.set_num_threads(1)
    cv2.setNumThreads(1)
    return pinned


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


def hall_frame(hall: Hall, cam: DepthCamera, pose, t: float, max_range: float):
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


def hall_scene(hall: Hall, t: float = 0.0, seed: int = 0, laser_points: int = 400,
               unknown_border_m: float = 2.0
               ) -> tuple[ObstacleGrid, list[Human], np.ndarray]:
    """The whole hall at time ``t`` (s) on its grid, as a map built from it would hold it:
    the raster's cells and the moving discs' as obstacles of their class, the people (with
    their velocities), ``laser_points`` class-less points at random (default class) and an
    unknown border ``unknown_border_m`` wide. Returns (obstacles, people, unknown)."""
    g = hall.grid
    rng = np.random.default_rng(seed)
    movers = hall.movers(t)
    xs, ys = g.cell_centres()
    obs = ObstacleGrid.empty(g)
    for cls, name in enumerate(CLASSES, start=1):
        mask = hall.raster == cls
        for x, y, _, _, radius, _ in movers[movers[:, 5] == cls]:
            c0, c1 = np.searchsorted(xs, x - radius), np.searchsorted(xs, x + radius, "right")
            r0, r1 = np.searchsorted(ys, y - radius), np.searchsorted(ys, y + radius, "right")
            dx, dy = xs[c0:c1] - x, ys[r0:r1, None] - y
            mask[r0:r1, c0:c1] |= dx * dx + dy * dy <= radius * radius
        obs.add_mask(name, mask)
    people = [Human(float(x), float(y), float(vx), float(vy))
              for x, y, vx, vy, _, cls in movers if cls == 3]
    sx, sy = hall.size
    laser = np.column_stack([rng.uniform(1, sx - 1, laser_points),
                             rng.uniform(1, sy - 1, laser_points)])
    obs.add_points(None, laser + [g.origin_x, g.origin_y])
    unknown = np.zeros(g.shape, bool)
    b = int(round(unknown_border_m / g.resolution))
    unknown[:b] = unknown[-b:] = True
    unknown[:, :b] = unknown[:, -b:] = True
    return obs, people, unknown
