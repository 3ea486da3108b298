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
from riskmap.data.schemas import (
    MAX_EXTENT_M,
    MAX_IMAGE_SIDE,
    CameraFile,
    check_intrinsics,
    validate,
)


class GeometryError(CostmapError):
    """Bad camera file, depth image, mask or grid."""


@dataclass(frozen=True)
class Camera:
    """Pinhole camera: ``K`` 3x3 (pixels), ``world_from_camera`` 4x4 (OpenCV camera axes)."""

    width: int
    height: int
    K: np.ndarray
    world_from_camera: np.ndarray

    def __post_init__(self):
        """GeometryError unless the size is positive, ``K`` a finite, non-singular pinhole
        (fx, fy > 0) and ``world_from_camera`` 4x4 finite: whatever the camera came from."""
        whole = all(isinstance(n, (int, np.integer)) and not isinstance(n, bool)
                    for n in (self.width, self.height))
        if not (whole and 0 < self.width <= MAX_IMAGE_SIDE and 0 < self.height <= MAX_IMAGE_SIDE):
            raise GeometryError(f"camera size {self.width!r}x{self.height!r}: width and height "
                                f"must be whole pixels in 1..{MAX_IMAGE_SIDE}")
        problem = check_intrinsics(self.K)
        if problem:
            raise GeometryError(f"camera K {problem}; give the pinhole intrinsics in pixels")
        T = np.asarray(self.world_from_camera)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise GeometryError("camera world_from_camera must be a 4x4 pose of finite numbers "
                                f"(got shape {T.shape}); check the pose source")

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
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise GeometryError(f"camera file {path}: not readable JSON ({e}); write it as "
                            "docs/schemas.md describes") from None
    cam = validate(CameraFile, data, f"camera file {path}", GeometryError,
                   "write width, height, K (3x3) and world_from_camera (4x4) as "
                   "docs/schemas.md describes")
    K = np.asarray(cam.K, dtype=np.float64)
    T = np.asarray(cam.world_from_camera, dtype=np.float64)
    w, h = cam.width, cam.height
    return Camera(w, h, K, T)


# The most cells a map grid may have (10^8: 400 MB for a float32 layer; a 500 m square at
# 0.05 m): a larger one is refused, not allocated. MAX_EXTENT_M (riskmap.data.schemas, 10 km)
# bounds the world coordinates of grids, poses and keep-out zones.
MAX_CELLS = 10**8


def _cells(size_m: float, resolution: float) -> int:
    """Whole cells of ``size_m`` m at ``resolution`` m (GeometryError when either is not a
    positive finite number or the count is beyond MAX_CELLS)."""
    n = size_m / resolution if resolution > 0 else math.nan
    if not (0 < n <= MAX_CELLS and math.isfinite(resolution)):
        raise GeometryError(f"map size {size_m} m at resolution {resolution} m gives "
                            f"{n} cells; give a positive size and resolution with at most "
                            f"{MAX_CELLS:.0e} cells (MAX_CELLS)")
    return int(round(n))


# Windows (boxes) are cells ``(row0, row1, col0, col1)``, half-open, of one grid: Nav2's
# update bounds in cells.
Box = tuple[int, int, int, int]


@dataclass(frozen=True)
class GridSpec:
    """A map grid: ``width`` x ``height`` cells of ``resolution`` m, origin (m) as costmap_2d."""

    width: int
    height: int
    resolution: float
    origin_x: float
    origin_y: float

    def __post_init__(self):
        if self.width <= 0 or self.height <= 0 or not 0 < self.resolution < math.inf:
            raise GeometryError(f"grid needs positive size and resolution, got {self}")
        if self.width * self.height > MAX_CELLS:
            raise GeometryError(
                f"grid of {self.width} x {self.height} cells is more than {MAX_CELLS:.0e} "
                f"(MAX_CELLS); use a smaller map size or a coarser resolution than "
                f"{self.resolution} m")
        if not (abs(self.origin_x) <= MAX_EXTENT_M and abs(self.origin_y) <= MAX_EXTENT_M):
            raise GeometryError(f"grid origin ({self.origin_x}, {self.origin_y}) m is not "
                                f"finite or beyond {MAX_EXTENT_M:g} m of the world origin")

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @classmethod
    def centred(cls, x: float, y: float, size_x: float, size_y: float, resolution: float):
        """A grid of ``size_x`` x ``size_y`` metres centred on world (x, y)."""
        w, h = _cells(size_x, resolution), _cells(size_y, resolution)
        return cls(w, h, resolution, x - w * resolution / 2, y - h * resolution / 2)

    @classmethod
    def from_origin(cls, x0: float, y0: float, size_x: float, size_y: float,
                    resolution: float):
        """A grid of ``size_x`` x ``size_y`` metres (whole cells, rounded) whose cell (0, 0)'s
        lower-left corner is world (x0, y0)."""
        return cls(_cells(size_x, resolution), _cells(size_y, resolution),
                   resolution, float(x0), float(y0))

    def cell_coords(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) of world points (m) as float cells from the origin: cell (r, c) spans
        [r, r + 1) x [c, c + 1); the ray tracer's coordinates, floored by :meth:`world_to_cell`."""
        return ((np.asarray(y) - self.origin_y) / self.resolution,
                (np.asarray(x) - self.origin_x) / self.resolution)

    def world_to_cell(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) int arrays of world points (m); points outside give indices out of range."""
        row, col = self.cell_coords(x, y)
        return np.floor(row).astype(np.int64), np.floor(col).astype(np.int64)

    def contains(self, row, col) -> np.ndarray:
        """Bool: cells (row, col) lie on the grid."""
        row, col = np.asarray(row), np.asarray(col)
        return (row >= 0) & (row < self.height) & (col >= 0) & (col < self.width)

    def cells_of(self, xy) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, col, inside) of world points ``xy`` (N, >=2, m): int64 cells (out of range
        for points off the grid) and bool, the point's cell lies on the grid."""
        xy = np.asarray(xy, np.float64)
        if xy.ndim != 2:
            xy = xy.reshape(-1, 2)
        row, col = self.world_to_cell(xy[:, 0], xy[:, 1])
        return row, col, self.contains(row, col)

    def flat_cells(self, xy) -> np.ndarray:
        """Flat indices (row · width + col, int64, in order, repeats kept) of the cells of the
        world points ``xy`` (N, >=2, m) on the grid; points off it are dropped."""
        row, col, ok = self.cells_of(xy)
        return row[ok] * self.width + col[ok]

    def window(self, x0: float, y0: float, x1: float, y1: float) -> Box:
        """The box of cells from the cell of world (x0, y0) to that of (x1, y1) (m, x0 <= x1,
        y0 <= y1), both included, clipped to the grid; empty (row0 >= row1 or col0 >= col1)
        when the rectangle misses it."""
        r0, c0 = self.world_to_cell(x0, y0)
        r1, c1 = self.world_to_cell(x1, y1)
        return (max(0, int(r0)), min(self.height, int(r1) + 1),
                max(0, int(c0)), min(self.width, int(c1) + 1))

    def cell_centres(self, box: Box | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World x of each column centre and y of each row centre (m), of ``box``'s columns
        and rows (default: the whole grid)."""
        r0, r1, c0, c1 = whole(self) if box is None else box
        xs = self.origin_x + (np.arange(c0, c1) + 0.5) * self.resolution
        ys = self.origin_y + (np.arange(r0, r1) + 0.5) * self.resolution
        return xs, ys

    def centre_xy(self, row, col) -> tuple[np.ndarray, np.ndarray]:
        """World (x, y) (m) of the centres of cells (row, col) (ints or int arrays)."""
        return (self.origin_x + (np.asarray(col) + 0.5) * self.resolution,
                self.origin_y + (np.asarray(row) + 0.5) * self.resolution)

    def box_extent(self, box: Box) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) in metres of the cells of ``box``, for ``imshow(origin='lower')``."""
        r0, r1, c0, c1 = box
        res = self.resolution
        return (self.origin_x + c0 * res, self.origin_x + c1 * res,
                self.origin_y + r0 * res, self.origin_y + r1 * res)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) in metres, for matplotlib's ``imshow(origin='lower')``."""
        return self.box_extent(whole(self))


def check_depth(depth: np.ndarray, where: str = "depth") -> np.ndarray:
    """Depth (H, W) as float32; raise if it is not 2D real numbers or has no valid pixel at
    all."""
    raw = np.asarray(depth)
    if raw.dtype.kind not in "fiu":
        raise GeometryError(f"{where}: depth must be real numbers (metres), got dtype "
                            f"{raw.dtype}; check the depth file")
    depth = raw.astype(np.float32, copy=False)
    if depth.ndim != 2:
        raise GeometryError(f"{where}: depth must be a 2D image (H, W), got shape {depth.shape}")
    if not np.any(np.isfinite(depth) & (depth > 0)):
        raise GeometryError(f"{where}: depth has no valid pixel (all NaN, inf or <= 0); "
                            "check the depth file and its units (metres)")
    return depth


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Bool (H, W): the pixels with a depth reading (finite, > 0)."""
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


@njit(cache=True, nogil=True)
def _is_reading(z) -> bool:
    """A depth reading: finite and > 0 (NaN fails both)."""
    return z > 0.0 and z < np.inf


def pinhole(camera: Camera) -> tuple[float, ...]:
    """The camera as :func:`pixel_to_world` takes it: (cx, fx, cy, fy) of K, then the top
    three rows of world_from_camera, row by row (16 floats; a tuple, so that a kernel's call
    passes no array)."""
    K, T = camera.K, camera.world_from_camera
    return (float(K[0, 2]), float(K[0, 0]), float(K[1, 2]), float(K[1, 1]),
            *(float(t) for t in T[:3].ravel()))


# Every kernel that calls pixel_to_world lives in this file: numba's cache of a compiled kernel
# is keyed by its own file alone, so a caller elsewhere would keep an edited kernel's old code.
@njit(cache=True, nogil=True)
def pixel_to_world(P, u, v, z):
    """World point (x, y, z) (m) of pixel (u, v) at planar depth ``z`` (m), camera ``P`` =
    :func:`pinhole`: the one pinhole back-projection, which every kernel that projects
    pixels calls. The operations' order is fixed (the golden costmaps depend on it):
    ``xc = (u - cx) / fx · z``, then ``T[a, 0]·xc + T[a, 1]·yc + T[a, 2]·z + T[a, 3]``."""
    xc = (u - P[0]) / P[1] * z
    yc = (v - P[2]) / P[3] * z
    return (P[4] * xc + P[5] * yc + P[6] * z + P[7],
            P[8] * xc + P[9] * yc + P[10] * z + P[11],
            P[12] * xc + P[13] * yc + P[14] * z + P[15])


@njit(cache=True, nogil=True)
def _project_pixels(v, u, z, P, out):
    """out[i] = world point of pixel (u[i], v[i]) at depth z[i] (m)."""
    for i in range(v.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = pixel_to_world(P, u[i], v[i], z[i])


def backproject(camera: Camera, depth: np.ndarray, pixels: np.ndarray | None = None
                ) -> np.ndarray:
    """World points (N, 3) in metres of the valid-depth pixels selected by bool ``pixels``,
    in row-major pixel order.

    ``pixels`` (H, W) bool, or None for every pixel; invalid depth is skipped.
    """
    check_sizes(camera, depth, pixels)
    sel = valid_depth(depth)
    if pixels is not None:
        sel &= pixels
    v, u = np.nonzero(sel)
    out = np.empty((len(v), 3), np.float64)
    _project_pixels(v, u, depth[v, u].astype(np.float64), pinhole(camera), out)
    return out


@njit(cache=True, nogil=True)
def _project_band(depth, P, zmin, zmax, xyz, band):
    """xyz[v, u] = world point (m) of each valid-depth pixel; band = its z in [zmin, zmax]."""
    for v in range(depth.shape[0]):
        for u in range(depth.shape[1]):
            z = np.float64(depth[v, u])
            if not _is_reading(z):
                continue
            x, y, zw = pixel_to_world(P, u, v, z)
            xyz[v, u, 0] = x
            xyz[v, u, 1] = y
            xyz[v, u, 2] = zw
            band[v, u] = zmin <= zw <= zmax


def project_image(camera: Camera, depth: np.ndarray, min_height: float, max_height: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Every pixel in one pass: world points (H, W, 3, m; undefined where depth has no
    reading) and bool (H, W), the pixel has a reading whose world z lies in [min_height,
    max_height] (m). ``xyz[band]`` are :func:`backproject`'s points in the band, in order."""
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    check_sizes(camera, depth)
    h, w = depth.shape
    xyz = np.empty((h, w, 3), np.float64)
    band = np.zeros((h, w), np.bool_)
    _project_band(depth, pinhole(camera), float(min_height), float(max_height), xyz, band)
    return xyz, band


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
        row, col, ok = grid.cells_of(xy)
        out[row[ok], col[ok]] |= np.uint8(value)
    return out


@njit(cache=True, nogil=True)
def _count_valid(depth):
    n = 0
    for v in range(depth.shape[0]):
        for u in range(depth.shape[1]):
            n += _is_reading(depth[v, u])
    return n


@njit(cache=True, nogil=True)
def _project_picked(depth, keep, P, zmax, out):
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
            if not _is_reading(z):
                continue
            if rank == keep[p]:
                p += 1
                out[n, 0], out[n, 1], out[n, 2] = pixel_to_world(P, u, v, z)
                if out[n, 2] <= zmax:
                    n += 1
            rank += 1
    return n


def ray_points(camera: Camera, depth: np.ndarray, max_rays: int,
               max_height: float = math.inf) -> np.ndarray:
    """World points (N, 3, m) of the depth rays: at most ``max_rays`` valid-depth pixels,
    evenly spread over them in row-major order, those above ``max_height`` m left out; in one
    pass."""
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    check_sizes(camera, depth)
    valid = _count_valid(depth)
    # Row-major ranks among the valid pixels, evenly spread.
    keep = (np.linspace(0, valid - 1, max_rays).astype(np.int64) if valid > max_rays
            else np.arange(valid, dtype=np.int64))
    out = np.empty((len(keep), 3), np.float64)
    n = _project_picked(depth, keep, pinhole(camera), float(max_height), out)
    return out[:n]


def observed_cells(grid: GridSpec, camera: Camera, depth: np.ndarray, max_rays: int = 100000
                   ) -> np.ndarray:
    """Bool grid of cells some depth ray saw: the cells with a reading, and those before it.

    A polar form of costmap_2d's ray-trace clearing on the floor plane: the readings (at most
    ``max_rays`` valid pixels, evenly spread: :func:`ray_points`) are binned by bearing from
    the camera, bins about one cell wide at the farthest reading (each takes the farthest
    reading within two bins); a cell is seen when its centre is at most one cell farther from
    the camera than its bin's reach.

    The single frame's known space. The fused map walks every ray instead
    (:func:`riskmap.costmap.raytrace.crossed_cells`, costmap_2d's exact clearing, cut at
    ``raytrace_max_range``): one image's rays fan out and leave gaps between them at range
    that only later frames fill, so this form closes the gaps by bearing and has no range cut,
    and it costs one pass over the cells in reach, not one walk per ray. The two give
    different cells; the single-frame costmaps (golden) are this one's.
    """
    pts = ray_points(camera, depth, max_rays)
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
    box = grid.window(cx - far, cy - far, cx + far, cy + far)
    if area(box):
        xs, ys = grid.cell_centres(box)
        gx = xs[None, :] - cx
        gy = ys[:, None] - cy
        cb = (np.floor((np.arctan2(gy, gx) + np.pi) * to_bin).astype(np.int64)) % nbins
        seen[box[0]:box[1], box[2]:box[3]] = np.hypot(gx, gy) <= reach[cb] + grid.resolution
    row, col, ok = grid.cells_of(pts)
    seen[row[ok], col[ok]] = True
    return seen


# ---------------------------------------------------------------------------- windows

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
