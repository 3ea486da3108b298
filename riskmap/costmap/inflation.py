"""costmap_2d inflation of obstacle layers: a fast banded exact EDT and a scipy reference.

Distance d is measured from a cell's centre to the nearest obstacle cell's centre (exact
Euclidean, as costmap_2d's cached cell distances), in metres. The cost of one layer is
costmap_2d's ``computeCost``: 254 at d = 0 (lethal), 253 for d <= inscribed radius,
``floor(252 · exp(−k · (d − inscribed)))`` up to the layer's inflation radius, 0 beyond; the
master cost is the maximum over the layers. Obstacles come as a uint8 grid of bit flags,
bit i set where layer i has an obstacle (a cell may belong to several layers).

The fast path (:func:`inflate_layers`) runs single-threaded numba code per layer, only inside
the layer's obstacle bounding box grown by its radius: a column pass gives the vertical
distance to the nearest obstacle capped at the radius, then a row pass builds Felzenszwalb
and Huttenlocher's lower envelope of parabolas from the cells within the radius only,
restarted across gaps wider than two radii, and maps the exact squared distance (integer,
cells²) to the cost by a precomputed uint8 table. Both paths evaluate the same formula
(:func:`cost_of_distance`), so their costs are equal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

LETHAL = 254
INSCRIBED = 253
MAX_NON_OBSTACLE = 252
UNKNOWN = 255
FREE = 0

# Distances are products like 6 · 0.05 = 0.30000000000000004; a cell exactly at a radius
# counts as inside it.
_EPS = 1e-9


def cost_of_distance(d: np.ndarray, inscribed_radius: float, inflation_radius: float,
                     cost_scaling_factor: float) -> np.ndarray:
    """costmap_2d cost (uint8) of distances ``d`` (m) from the nearest obstacle cell."""
    d = np.asarray(d, dtype=np.float64)
    with np.errstate(over="ignore"):
        decay = np.floor(MAX_NON_OBSTACLE * np.exp(-cost_scaling_factor * (d - inscribed_radius)))
    cost = np.where(d <= inscribed_radius + _EPS, INSCRIBED, np.minimum(decay, MAX_NON_OBSTACLE))
    cost = np.where(d <= inflation_radius + _EPS, cost, FREE)
    cost = np.where(d == 0, LETHAL, cost)
    return cost.astype(np.uint8)


@dataclass(frozen=True)
class LayerKernel:
    """One layer's table: ``lut[d2]`` = cost at squared distance d2 (cells²) for d2 <= r2."""

    bit: int
    radius_cells: int
    r2: int
    lut: np.ndarray


def layer_kernel(bit: int, inscribed_radius: float, inflation_radius: float,
                 cost_scaling_factor: float, resolution: float) -> LayerKernel:
    """The lookup table of one layer (``bit`` in 0..7) for cells of ``resolution`` m."""
    if not 0 <= bit < 8:
        raise ValueError(f"layer bit must be in 0..7, got {bit}")
    rc = int(np.floor(inflation_radius / resolution + _EPS)) + 1
    d2 = np.arange((rc + 1) ** 2, dtype=np.int64)
    dist = np.sqrt(d2) * resolution
    r2 = int(np.nonzero(dist <= inflation_radius + _EPS)[0][-1])
    rcells = int(np.floor(np.sqrt(r2)))
    # Indexed by squared distances up to (rcells + 1)², the "far" value of the row pass.
    d2 = d2[: (rcells + 1) ** 2 + 1]
    lut = cost_of_distance(np.sqrt(d2) * resolution, inscribed_radius, inflation_radius,
                           cost_scaling_factor)
    lut[d2 > r2] = FREE
    return LayerKernel(bit, rcells, r2, np.ascontiguousarray(lut))


TILE = 64


@njit(cache=True, nogil=True)
def _tile_extents(bits, tile):
    """Per bit and tile: (y0, y1, x0, x1) of the bit's cells in the tile; y0 = -1 where none."""
    h, w = bits.shape
    nty = (h + tile - 1) // tile
    ntx = (w + tile - 1) // tile
    ext = np.full((8, nty, ntx, 4), -1, np.int64)
    for y in range(h):
        ty = y // tile
        brow = bits[y]
        for tx in range(ntx):
            xs = tx * tile
            xe = min(w, xs + tile)
            acc = np.uint8(0)
            for x in range(xs, xe):
                acc |= brow[x]
            if acc == 0:
                continue
            for k in range(8):
                m = np.uint8(1 << k)
                if not acc & m:
                    continue
                e = ext[k, ty, tx]
                if e[0] < 0:
                    e[0] = y
                    e[2] = xe
                    e[3] = xs
                e[1] = y + 1
                x = xs
                while not brow[x] & m:
                    x += 1
                if x < e[2]:
                    e[2] = x
                x = xe - 1
                while not brow[x] & m:
                    x -= 1
                if x + 1 > e[3]:
                    e[3] = x + 1
    return ext


_CHUNK = 32


@njit(cache=True, nogil=True)
def _first_site(row, rc):
    """First index with row[x] <= rc, or -1; whole chunks are rejected by a vectorized min."""
    w = row.shape[0]
    c = 0
    while c + _CHUNK <= w:
        m = row[c]
        for x in range(_CHUNK):
            r = row[c + x]
            m = r if r < m else m
        if m <= rc:
            break
        c += _CHUNK
    for x in range(c, w):
        if row[x] <= rc:
            return x
    return -1


@njit(cache=True, nogil=True)
def _last_site(row, rc):
    """Last index with row[x] <= rc, or -1."""
    w = row.shape[0]
    e = w
    while e - _CHUNK >= 0:
        m = row[e - 1]
        for x in range(_CHUNK):
            r = row[e - _CHUNK + x]
            m = r if r < m else m
        if m <= rc:
            break
        e -= _CHUNK
    for x in range(e - 1, -1, -1):
        if row[x] <= rc:
            return x
    return -1


@njit(cache=True, nogil=True)
def _inflate_window(bits, mask, y0, y1, x0, x1, rc, lut, out, g, sq, d2):
    """Inflate one layer's obstacles inside bits[y0:y1, x0:x1] into ``out`` (max).

    The window must hold every cell within ``rc`` of the obstacles it is asked about: obstacle
    sets may be split into windows freely, because the max of the costs over a partition of the
    obstacles is the cost of the nearest one (cost falls with distance).
    """
    h = y1 - y0
    w = x1 - x0
    cap = np.int16(rc + 1)
    one = np.int16(1)
    zero = np.int16(0)
    # Column pass: vertical distance (cells) to the nearest obstacle, capped at rc + 1.
    # Slices keep the inner loops free of aliasing so that they vectorize.
    cur = g[0, :w]
    brow = bits[y0, x0:x1]
    for x in range(w):
        cur[x] = zero if brow[x] & mask else cap
    for y in range(1, h):
        prev = g[y - 1, :w]
        cur = g[y, :w]
        brow = bits[y0 + y, x0:x1]
        for x in range(w):
            t = np.int16(prev[x] + one)
            t = t if t < cap else cap
            cur[x] = zero if brow[x] & mask else t
    for y in range(h - 2, -1, -1):
        nxt = g[y + 1, :w]
        cur = g[y, :w]
        for x in range(w):
            t = np.int16(nxt[x] + one)
            c = cur[x]
            cur[x] = c if c < t else t
    # Row pass: d²(x) = min over |dx| <= rc of dx² + g(x + dx)², branch-free so that it
    # vectorizes (the explicit casts keep numba from widening to int64); sq is g² padded by
    # rc cells of "far" = (rc + 1)² on both sides.
    t_ = sq.dtype.type
    far = t_((rc + 1) * (rc + 1))
    for x in range(rc):
        sq[x] = far
        sq[rc + w + x] = far
    for y in range(h):
        row = g[y, :w]
        m = cap
        for x in range(w):
            r = row[x]
            m = r if r < m else m
        if m > rc:
            continue
        lo = _first_site(row, rc)
        hi = _last_site(row, rc)
        # Cells [xa, xb) can be within rc of a site; they read g² over [xa - rc, xb + rc).
        xa = max(0, lo - rc)
        xb = min(w, hi + rc + 1)
        n = xb - xa
        fill = sq[rc + max(0, xa - rc): rc + min(w, xb + rc)]
        src = row[max(0, xa - rc): min(w, xb + rc)]
        for x in range(fill.shape[0]):
            r = t_(src[x])
            fill[x] = t_(r * r)
        mid = sq[rc + xa: rc + xb]
        dist = d2[:n]
        for x in range(n):
            dist[x] = mid[x]
        for dx in range(1, rc + 1):
            dd = t_(dx * dx)
            left = sq[rc + xa - dx: rc + xb - dx]
            right = sq[rc + xa + dx: rc + xb + dx]
            for x in range(n):
                a = left[x]
                b = right[x]
                a = t_((a if a < b else b) + dd)
                c = dist[x]
                dist[x] = c if c < a else a
        orow = out[y0 + y, x0 + xa: x0 + xb]
        for x in range(n):
            c = lut[dist[x]]
            o = orow[x]
            orow[x] = c if c > o else o


@njit(cache=True, nogil=True)
def _inflate_all(bits, layer_bits, rcs, luts, tile, out, sq, d2):
    """Every layer, one window per run of horizontally adjacent tiles holding its obstacles."""
    h, w = bits.shape
    ext = _tile_extents(bits, tile)
    g = np.empty((h, w), np.int16)
    nty = ext.shape[1]
    ntx = ext.shape[2]
    for li in range(layer_bits.shape[0]):
        k = layer_bits[li]
        mask = np.uint8(1 << k)
        rc = rcs[li]
        lut = luts[li]
        for ty in range(nty):
            tx = 0
            while tx < ntx:
                if ext[k, ty, tx, 0] < 0:
                    tx += 1
                    continue
                y0 = ext[k, ty, tx, 0]
                y1 = ext[k, ty, tx, 1]
                x0 = ext[k, ty, tx, 2]
                x1 = ext[k, ty, tx, 3]
                while tx + 1 < ntx and ext[k, ty, tx + 1, 0] >= 0:
                    tx += 1
                    y0 = min(y0, ext[k, ty, tx, 0])
                    y1 = max(y1, ext[k, ty, tx, 1])
                    x1 = ext[k, ty, tx, 3]
                tx += 1
                _inflate_window(bits, mask, max(0, y0 - rc), min(h, y1 + rc), max(0, x0 - rc),
                                min(w, x1 + rc), rc, lut, out, g, sq, d2)
    return out


def inflate_layers(bits: np.ndarray, kernels: list[LayerKernel],
                   out: np.ndarray | None = None, tile: int = TILE) -> np.ndarray:
    """Max-combine the inflation of every layer into a uint8 grid (new, or ``out`` in place).

    ``bits`` (H, W) uint8 bit flags; obstacle cells get 254 from their own layer. Work is
    done per ``tile``-row in windows around the obstacles, so free space costs little.
    """
    bits = np.ascontiguousarray(bits, dtype=np.uint8)
    if out is None:
        out = np.zeros(bits.shape, np.uint8)
    if not kernels:
        return out
    width = max(len(k.lut) for k in kernels)
    luts = np.zeros((len(kernels), width), np.uint8)
    for i, k in enumerate(kernels):
        luts[i, : len(k.lut)] = k.lut
    max_rc = max(k.radius_cells for k in kernels)
    # int16 squared distances vectorize twice as wide; they hold (rc + 1)² up to rc = 180.
    dist_dtype = np.int16 if (max_rc + 1) ** 2 <= np.iinfo(np.int16).max else np.int32
    _inflate_all(bits, np.array([k.bit for k in kernels], np.int64),
                 np.array([k.radius_cells for k in kernels], np.int64), luts, tile, out,
                 np.empty(bits.shape[1] + 2 * max_rc, dist_dtype),
                 np.empty(bits.shape[1], dist_dtype))
    return out


def reference_inflate_layers(bits: np.ndarray, layers: list[tuple[int, float, float]],
                             inscribed_radius: float, resolution: float,
                             out: np.ndarray | None = None) -> np.ndarray:
    """Straightforward reference: one scipy EDT per layer over the whole grid + the formula.

    ``layers``: (bit, inflation_radius m, cost_scaling_factor) per layer.
    """
    from scipy.ndimage import distance_transform_edt

    if out is None:
        out = np.zeros(bits.shape, np.uint8)
    for bit, radius, k in layers:
        mask = (bits & np.uint8(1 << bit)) != 0
        if not mask.any():
            continue
        d = distance_transform_edt(~mask) * resolution
        np.maximum(out, cost_of_distance(d, inscribed_radius, radius, k), out=out)
    return out


@njit(cache=True, nogil=True)
def _finish_unknown(bits, unknown, out):
    h, w = out.shape
    for y in range(h):
        for x in range(w):
            if unknown[y, x] and bits[y, x] == 0 and out[y, x] < INSCRIBED:
                out[y, x] = UNKNOWN


def apply_unknown(bits: np.ndarray, unknown: np.ndarray | None, out: np.ndarray) -> np.ndarray:
    """Unknown cells stay 255 unless they are obstacles or inscribed (253/254).

    That is costmap_2d's inflation with ``inflate_unknown: false``.
    """
    if unknown is not None:
        if unknown.shape != out.shape:
            raise ValueError(f"unknown mask is {unknown.shape}, grid is {out.shape}")
        _finish_unknown(bits, np.ascontiguousarray(unknown, dtype=np.bool_), out)
    return out


def translate_to_occupancy(costs: np.ndarray) -> np.ndarray:
    """Nav2's costmap -> OccupancyGrid translation: 0→0, 1..252→1..98, 253→99, 254→100, 255→−1."""
    table = np.empty(256, np.int8)
    table[0] = 0
    i = np.arange(1, 253)
    table[1:253] = 1 + (97 * (i - 1)) // 251
    table[253] = 99
    table[254] = 100
    table[255] = -1
    return table[np.asarray(costs, dtype=np.uint8)]
