"""The cells that 2D depth rays cross on the map grid, for costmap_2d's ray-trace clearing.

Rays run in the floor plane from the sensor origin to each endpoint (world metres); cells as
in :mod:`riskmap.costmap.geometry` (origin = world (x, y) of cell (0, 0)'s lower-left corner,
``grid[row, col]`` with row 0 the lowest y). The walk is Amanatides & Woo's exact grid
traversal: every cell the segment passes through, in order, the origin's cell first (through
an exact corner it takes one of the two side cells). A ray longer than ``max_range`` metres
is cut there, and the cut point's cell is the last one; an uncut ray stops before its
endpoint's cell, which holds the reading (costmap_2d marks it, never clears it). Cells outside
the grid are skipped.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from riskmap.costmap.geometry import GridSpec


@njit(cache=True, nogil=True)
def _first_crossing(f, d):
    """Ray parameter (0..1 over the segment) of the first cell boundary crossed along one
    axis from coordinate ``f`` (cells) with extent ``d``, and between two boundaries."""
    if d == 0.0:
        return math.inf, math.inf
    c = math.floor(f)
    return ((c + 1 - f) if d > 0 else (c - f)) / d, abs(1.0 / d)


@njit(cache=True, nogil=True)
def _trace(fx0, fy0, ends, max_len, h, w, out):
    """Flat indices (row·w + col) of the crossed cells of every ray into ``out``; the count.

    Coordinates are in cells from the grid origin (x = col, y = row); ``max_len`` in cells.
    Each walk takes exactly |Δcol| + |Δrow| steps to the last cell: once the row (column) of
    the last cell is reached only the other coordinate steps, so rounding cannot overshoot.
    """
    n = 0
    cx0 = int(math.floor(fx0))
    cy0 = int(math.floor(fy0))
    for i in range(ends.shape[0]):
        ex = ends[i, 0]
        ey = ends[i, 1]
        dx = ex - fx0
        dy = ey - fy0
        length = math.sqrt(dx * dx + dy * dy)
        if not length > 0.0:  # no direction (or NaN): no cell is crossed
            continue
        cut = length > max_len
        if cut:
            s = max_len / length
            dx *= s
            dy *= s
            ex = fx0 + dx
            ey = fy0 + dy
        tx = int(math.floor(ex))
        ty = int(math.floor(ey))
        steps = abs(tx - cx0) + abs(ty - cy0)
        count = steps + 1 if cut else steps
        sx = 1 if dx > 0 else -1
        sy = 1 if dy > 0 else -1
        tmx, tdx = _first_crossing(fx0, dx)
        tmy, tdy = _first_crossing(fy0, dy)
        cx = cx0
        cy = cy0
        for k in range(count):
            if 0 <= cx < w and 0 <= cy < h:
                out[n] = cy * w + cx
                n += 1
            if k == count - 1:
                break
            if cx == tx or (cy != ty and tmy <= tmx):
                cy += sy
                tmy += tdy
            else:
                cx += sx
                tmx += tdx
    return n


def crossed_cells(grid: GridSpec, origin_xy, ends_xy: np.ndarray, max_range: float
                  ) -> np.ndarray:
    """Flat cell indices (row · width + col, int64, repeats possible) that the rays from
    ``origin_xy`` (world m) to each of ``ends_xy`` (N, 2, world m) cross, cut at
    ``max_range`` m; the endpoint cells of uncut rays are not among them.

    The fused map's clearing (costmap_2d's): every ray walked exactly, over frames. A single
    frame's known cells come from :func:`riskmap.costmap.geometry.observed_cells` instead,
    which fills the gaps between one image's rays by bearing (see there why).
    """
    ends = np.asarray(ends_xy, dtype=np.float64)
    fy0, fx0 = (float(v) for v in grid.cell_coords(float(origin_xy[0]), float(origin_xy[1])))
    cells = np.empty((len(ends), 2), np.float64)
    cells[:, 1], cells[:, 0] = grid.cell_coords(ends[:, 0], ends[:, 1])
    max_len = max_range / grid.resolution
    # A walk takes at most |Δcol| + |Δrow| + 1 <= 2·max_len + 3 cells.
    out = np.empty(len(ends) * (2 * int(math.ceil(max_len)) + 3), np.int64)
    n = _trace(fx0, fy0, cells, max_len, grid.height, grid.width, out)
    return out[:n]
