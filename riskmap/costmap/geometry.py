"""Camera model, back-projection of masked depth pixels, and the map grid.

Frames: the camera file holds K (pixels) and ``world_from_camera`` (4x4, camera axes in the
OpenCV convention: x right, y down, z forward); the world is z up in metres with the floor at
z = 0. Pixel (u, v) = (column, row), 0-based, the pixel centre at integer coordinates
(OpenCV). Depth is planar z along the optical axis in metres; inf, NaN and values <= 0 are
"no depth" and ignored.

The map grid follows costmap_2d / Nav2: ``origin`` is the world (x, y) of the lower-left
corner of cell (0, 0); ``grid[row, col]`` with row 0 the lowest y; cell (r, c) covers
x in [ox + c·res, ox + (c+1)·res) and y in [oy + r·res, oy + (r+1)·res).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit
from scipy.ndimage import maximum_filter1d

from riskmap.costmap.errors import CostmapError


class GeometryError(CostmapError):
    """Bad camera file, depth image, mask or grid."""


@dataclass(frozen=True)
class Camera:
    """Pinhole camera: ``K`` 3x3 (pixels), ``world_from_camera`` 4x4 (OpenCV camera axes)."""

    width: int
    height: int
    K: np.ndarray
    world_from_camera: np.ndarray

    @property
    def position(self) -> np.ndarray:
        """Camera centre in world coordinates (m)."""
        return self.world_from_camera[:3, 3].copy()

    @property
    def yaw(self) -> float:
        """Heading (rad, world frame) of the optical axis projected onto the floor."""
        z = self.world_from_camera[:3, 2]
        return math.atan2(z[1], z[0])


def load_camera(path: str | os.PathLike) -> Camera:
    """Read a camera file of the raw dataset format (``cameras/<stem>.json``)."""
    path = Path(path)
    if not path.is_file():
        raise GeometryError(f"camera file {path} not found; pass --camera with the frame's "
                            "cameras/<stem>.json")
    try:
        data = json.loads(path.read_text())
        K = np.asarray(data["K"], dtype=np.float64)
        T = np.asarray(data["world_from_camera"], dtype=np.float64)
        w, h = int(data["width"]), int(data["height"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise GeometryError(
            f"camera file {path}: needs width, height, K (3x3) and world_from_camera (4x4) ({e})"
        ) from None
    if K.shape != (3, 3) or T.shape != (4, 4) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise GeometryError(f"camera file {path}: K must be 3x3 with fx, fy > 0 and "
                            f"world_from_camera 4x4 (got {K.shape}, {T.shape})")
    return Camera(w, h, K, T)


@dataclass(frozen=True)
class GridSpec:
    """A map grid: ``width`` x ``height`` cells of ``resolution`` m, origin (m) as costmap_2d."""

    width: int
    height: int
    resolution: float
    origin_x: float
    origin_y: float

    def __post_init__(self):
        if self.width <= 0 or self.height <= 0 or not self.resolution > 0:
            raise GeometryError(f"grid needs positive size and resolution, got {self}")

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @classmethod
    def centred(cls, x: float, y: float, size_x: float, size_y: float, resolution: float):
        """A grid of ``size_x`` x ``size_y`` metres centred on world (x, y)."""
        w, h = int(round(size_x / resolution)), int(round(size_y / resolution))
        return cls(w, h, resolution, x - w * resolution / 2, y - h * resolution / 2)

    @classmethod
    def from_origin(cls, x0: float, y0: float, size_x: float, size_y: float,
                    resolution: float):
        """A grid of ``size_x`` x ``size_y`` metres (whole cells, rounded) whose cell (0, 0)'s
        lower-left corner is world (x0, y0)."""
        return cls(int(round(size_x / resolution)), int(round(size_y / resolution)),
                   resolution, float(x0), float(y0))

    def world_to_cell(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) int arrays of world points (m); points outside give indices out of range."""
        col = np.floor((np.asarray(x) - self.origin_x) / self.resolution).astype(np.int64)
        row = np.floor((np.asarray(y) - self.origin_y) / self.resolution).astype(np.int64)
        return row, col

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """World x of each column centre and y of each row centre (m)."""
        xs = self.origin_x + (np.arange(self.width) + 0.5) * self.resolution
        ys = self.origin_y + (np.arange(self.height) + 0.5) * self.resolution
        return xs, ys

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) in metres, for matplotlib's ``imshow(origin='lower')``."""
        return (self.origin_x, self.origin_x + self.width * self.resolution,
                self.origin_y, self.origin_y + self.height * self.resolution)


def check_depth(depth: np.ndarray, where: str = "depth") -> np.ndarray:
    """Depth (H, W) as float32; raise if it is not 2D or has no valid pixel at all."""
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise GeometryError(f"{where}: depth must be a 2D image (H, W), got shape {depth.shape}")
    if not np.any(np.isfinite(depth) & (depth > 0)):
        raise GeometryError(f"{where}: depth has no valid pixel (all NaN, inf or <= 0); "
                            "check the depth file and its units (metres)")
    return depth


def valid_depth(depth: np.ndarray) -> np.ndarray:
    return np.isfinite(depth) & (depth > 0)


def check_sizes(camera: Camera, depth: np.ndarray, pixels: np.ndarray | None = None) -> None:
    """GeometryError unless depth (and the mask ``pixels``) have the camera's size."""
    if depth.shape != (camera.height, camera.width):
        raise GeometryError(
            f"depth is {depth.shape[1]}x{depth.shape[0]} px but the camera file says "
            f"{camera.width}x{camera.height}; use the camera file of the same frame"
        )
    if pixels is not None and pixels.shape != depth.shape:
        raise GeometryError(
            f"mask is {pixels.shape[1]}x{pixels.shape[0]} px but depth is "
            f"{depth.shape[1]}x{depth.shape[0]} px; masks and depth must be of one frame"
        )


def backproject(camera: Camera, depth: np.ndarray, pixels: np.ndarray | None = None
                ) -> np.ndarray:
    """World points (N, 3) in metres of the valid-depth pixels selected by bool ``pixels``.

    ``pixels`` (H, W) bool, or None for every pixel; invalid depth is skipped.
    """
    check_sizes(camera, depth, pixels)
    sel = valid_depth(depth)
    if pixels is not None:
        sel &= pixels
    v, u = np.nonzero(sel)
    z = depth[v, u].astype(np.float64)
    K = camera.K
    xc = (u - K[0, 2]) / K[0, 0] * z
    yc = (v - K[1, 2]) / K[1, 1] * z
    T = camera.world_from_camera
    pts = np.stack([xc, yc, z], axis=1) @ T[:3, :3].T + T[:3, 3]
    return pts


def points_in_band(points: np.ndarray, min_height: float, max_height: float) -> np.ndarray:
    """The points whose world z lies in [min_height, max_height] (m above the floor)."""
    z = points[:, 2]
    return points[(z >= min_height) & (z <= max_height)]


def mark_cells(grid: GridSpec, xy: np.ndarray, out: np.ndarray | None = None,
               value: int = 1) -> np.ndarray:
    """Bitwise-or ``value`` into the cells of a uint8 grid that the world points (N, >=2) hit."""
    if out is None:
        out = np.zeros(grid.shape, dtype=np.uint8)
    if len(xy):
        row, col = grid.world_to_cell(xy[:, 0], xy[:, 1])
        ok = (row >= 0) & (row < grid.height) & (col >= 0) & (col < grid.width)
        out[row[ok], col[ok]] |= np.uint8(value)
    return out


def ray_pixels(depth: np.ndarray, max_rays: int) -> np.ndarray:
    """Bool (H, W): at most ``max_rays`` valid-depth pixels, evenly spread in row-major order."""
    v, u = np.nonzero(valid_depth(depth))
    if len(v) > max_rays:
        keep = np.linspace(0, len(v) - 1, max_rays).astype(np.int64)
        v, u = v[keep], u[keep]
    sel = np.zeros(depth.shape, dtype=bool)
    sel[v, u] = True
    return sel


@njit(cache=True, nogil=True)
def _to_world(T, K, u, v, z, out, n):
    """out[n] = world point (m) of pixel (u, v) at planar depth z (m)."""
    xc = (u - K[0, 2]) / K[0, 0] * z
    yc = (v - K[1, 2]) / K[1, 1] * z
    for a in range(3):
        out[n, a] = T[a, 0] * xc + T[a, 1] * yc + T[a, 2] * z + T[a, 3]


@njit(cache=True, nogil=True)
def _count_valid(depth):
    n = 0
    for v in range(depth.shape[0]):
        for u in range(depth.shape[1]):
            z = depth[v, u]
            n += z > 0.0 and z < np.inf
    return n


@njit(cache=True, nogil=True)
def _project_picked(depth, keep, K, T, zmax, out):
    """World points of the valid-depth pixels whose row-major rank among them is in the
    sorted ``keep``, with z <= zmax; count."""
    n = 0
    rank = 0
    p = 0
    for v in range(depth.shape[0]):
        for u in range(depth.shape[1]):
            if p == keep.shape[0]:
                return n
            z = np.float64(depth[v, u])
            if not (z > 0.0 and z < np.inf):
                continue
            if rank == keep[p]:
                p += 1
                _to_world(T, K, u, v, z, out, n)
                if out[n, 2] <= zmax:
                    n += 1
            rank += 1
    return n


def ray_points(camera: Camera, depth: np.ndarray, max_rays: int, max_height: float
               ) -> np.ndarray:
    """World points (N, 3, m) of the pixels :func:`ray_pixels` picks, those above
    ``max_height`` m left out; in one pass."""
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    check_sizes(camera, depth)
    valid = _count_valid(depth)
    # ray_pixels' pick: evenly spread over the valid pixels in row-major order
    keep = (np.linspace(0, valid - 1, max_rays).astype(np.int64) if valid > max_rays
            else np.arange(valid, dtype=np.int64))
    out = np.empty((len(keep), 3), np.float64)
    n = _project_picked(depth, keep, camera.K, camera.world_from_camera, float(max_height),
                        out)
    return out[:n]


def observed_cells(grid: GridSpec, camera: Camera, depth: np.ndarray, max_rays: int = 100000
                   ) -> np.ndarray:
    """Bool grid of cells some depth ray saw: the cells with a reading, and those before it.

    A polar form of costmap_2d's ray-trace clearing on the floor plane: the readings (at most
    ``max_rays`` valid pixels, evenly spread) are binned by bearing from the camera, bins about
    one cell wide at the farthest reading (each takes the farthest reading within two bins); a
    cell is seen when its centre is at most one cell farther from the camera than its bin's
    reach.
    """
    pts = backproject(camera, depth, ray_pixels(depth, max_rays))
    seen = np.zeros(grid.shape, dtype=bool)
    if not len(pts):
        return seen
    cx, cy = float(camera.position[0]), float(camera.position[1])
    dx, dy = pts[:, 0] - cx, pts[:, 1] - cy
    rng = np.hypot(dx, dy)
    far = float(rng.max())
    nbins = int(np.clip(np.ceil(2 * np.pi * far / grid.resolution), 360, 1 << 16))
    to_bin = nbins / (2 * np.pi)
    bins = (np.floor((np.arctan2(dy, dx) + np.pi) * to_bin).astype(np.int64)) % nbins
    reach = np.full(nbins, -1.0)
    np.maximum.at(reach, bins, rng)
    # Readings sparser than the bins leave bins empty or short of the true reach: each bin
    # takes the farthest reading within two bins either side.

    reach = maximum_filter1d(reach, size=5, mode="wrap")
    # Only cells within the readings' reach of the camera can be seen.
    row_lo, col_lo = grid.world_to_cell(np.array(cx - far), np.array(cy - far))
    row_hi, col_hi = grid.world_to_cell(np.array(cx + far), np.array(cy + far))
    r0, r1 = max(0, int(row_lo)), min(grid.height, int(row_hi) + 1)
    c0, c1 = max(0, int(col_lo)), min(grid.width, int(col_hi) + 1)
    if r0 < r1 and c0 < c1:
        xs, ys = grid.cell_centres()
        gx = xs[c0:c1][None, :] - cx
        gy = ys[r0:r1][:, None] - cy
        cb = (np.floor((np.arctan2(gy, gx) + np.pi) * to_bin).astype(np.int64)) % nbins
        seen[r0:r1, c0:c1] = np.hypot(gx, gy) <= reach[cb] + grid.resolution
    row, col = grid.world_to_cell(pts[:, 0], pts[:, 1])
    ok = (row >= 0) & (row < grid.height) & (col >= 0) & (col < grid.width)
    seen[row[ok], col[ok]] = True
    return seen


# ---------------------------------------------------------------------------- windows
# Windows (boxes) are cells ``(row0, row1, col0, col1)``, half-open, of one grid: Nav2's
# update bounds in cells.

Box = tuple[int, int, int, int]


def whole(grid: GridSpec) -> Box:
    return (0, grid.height, 0, grid.width)


def union(boxes: Iterable[Box]) -> Box:
    boxes = list(boxes)
    return (min(b[0] for b in boxes), max(b[1] for b in boxes),
            min(b[2] for b in boxes), max(b[3] for b in boxes))


def area(b: Box, pad: int = 0) -> int:
    return max(0, b[1] - b[0] + 2 * pad) * max(0, b[3] - b[2] + 2 * pad)


def merge(boxes: list[Box], pad: int = 0) -> list[Box]:
    """Boxes merged pairwise while one (grown by ``pad``) costs no more cells than two."""
    boxes = [b for b in boxes if b[0] < b[1] and b[2] < b[3]]
    merged = True
    while merged:
        merged = False
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                u = union((boxes[i], boxes[j]))
                if area(u, pad) <= area(boxes[i], pad) + area(boxes[j], pad):
                    boxes[i] = u
                    del boxes[j]
                    merged = True
                    break
            if merged:
                break
    return boxes


def grow(b: Box, n: int, shape: tuple[int, int]) -> Box:
    """``b`` grown by ``n`` cells on every side, clipped to a grid of ``shape``."""
    return (max(0, b[0] - n), min(shape[0], b[1] + n), max(0, b[2] - n), min(shape[1], b[3] + n))


def box_of(flat: np.ndarray, width: int) -> Box:
    """The box of flat cell indices (row * width + col)."""
    rows, cols = np.divmod(flat, width)
    return (int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1)


def shift_array(a: np.ndarray, dr: int, dc: int, fill) -> None:
    """In place: ``a[r, c] = a[r + dr, c + dc]`` where that exists, ``fill`` elsewhere."""
    h, w = a.shape
    if abs(dr) >= h or abs(dc) >= w:
        a.fill(fill)
        return
    dst_r = slice(max(0, -dr), h - max(0, dr))
    src_r = slice(max(0, dr), h - max(0, -dr))
    dst_c = slice(max(0, -dc), w - max(0, dc))
    src_c = slice(max(0, dc), w - max(0, -dc))
    a[dst_r, dst_c] = a[src_r, src_c]  # numpy buffers the overlapping copy
    if dr > 0:
        a[h - dr:] = fill
    elif dr < 0:
        a[:-dr] = fill
    if dc > 0:
        a[:, w - dc:] = fill
    elif dc < 0:
        a[:, :-dc] = fill
