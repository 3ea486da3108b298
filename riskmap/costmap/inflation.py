"""costmap_2d inflation of obstacle layers: a fast banded exact EDT, a scipy reference and an
OpenCV baseline (exact EDT over the whole grid + a cost table, Nav2's algorithm family).

Distance d is measured from a cell's centre to the nearest obstacle cell's centre (exact
Euclidean, as costmap_2d's cached cell distances), in metres. The cost of one layer is
costmap_2d's ``computeCost``: 254 at d = 0 (lethal), 253 for d <= inscribed radius,
``floor(252 · exp(−k · (d − inscribed)))`` up to the layer's inflation radius, 0 beyond; the
master cost is the maximum over the layers. Obstacles come as a uint8 grid of bit flags,
bit i set where layer i has an obstacle (a cell may belong to several layers).

The fast path (:func:`inflate_layers`) is single-threaded numba code. Per layer it finds the
obstacles per 64 x 64 tile and works only in windows around them (tile boxes grown by the
radius, merged along a tile row while one window is cheaper than two). A window with few
obstacle cells gets a precomputed cost disk stamped (max) around each boundary obstacle cell;
otherwise an exact banded distance transform runs: a column pass gives the vertical distance
g to the nearest obstacle capped at the radius, a row pass takes min(dx² + g(x + dx)²) over
the offsets within the radius (int16, branch-free, over cache-sized blocks of rows so that it
vectorizes), and a uint8 table indexed by the squared distance (cells²) gives the cost. Both
paths evaluate the same formula (:func:`cost_of_distance`), so their costs are equal.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit
from scipy.ndimage import distance_transform_edt

from riskmap.costmap.costs import FREE, INSCRIBED, LETHAL, MAX_NON_OBSTACLE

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

    @property
    def disk(self) -> np.ndarray:
        """Costs (2rc+1, 2rc+1) around one obstacle cell at the centre."""
        rc = self.radius_cells
        off = np.arange(-rc, rc + 1)
        d2 = off[:, None] ** 2 + off[None, :] ** 2
        return np.where(d2 <= self.r2, self.lut[np.minimum(d2, self.r2)], 0).astype(np.uint8)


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
# Cells per row block of the row pass: two int16 buffers of this size stay in L1/L2 cache.
BLOCK = 8192
# Per-row overhead of a window, in cells of work (found by timing tools/bench_costmap.py).
ROW_COST = 64


_ONES = np.uint64(0x0101010101010101)


@njit(cache=True, nogil=True)
def _tile_extents(bits, words, tile):
    """Per bit and tile: (y0, y1, x0, x1, count) of the bit's cells in the tile (y0 = -1: none).

    ``words`` is ``bits`` (zero-padded to a multiple of 8 columns) viewed as uint64, so that
    empty tiles are rejected 8 cells at a time; ``tile`` is a multiple of 8.
    """
    h, w = bits.shape
    nty = (h + tile - 1) // tile
    ntx = (w + tile - 1) // tile
    per = tile // 8
    nwords = words.shape[1]
    ext = np.full((8, nty, ntx, 5), -1, np.int64)
    for y in range(h):
        ty = y // tile
        wrow = words[y]
        brow = bits[y]
        for tx in range(ntx):
            acc = np.uint64(0)
            for i in range(tx * per, min(nwords, (tx + 1) * per)):
                acc |= wrow[i]
            if acc == 0:
                continue
            acc |= acc >> np.uint64(32)
            acc |= acc >> np.uint64(16)
            acc |= acc >> np.uint64(8)
            present = np.uint8(acc & np.uint64(0xFF))
            i0 = tx * per
            i1 = min(nwords, (tx + 1) * per)
            for k in range(8):
                m = np.uint8(1 << k)
                if not present & m:
                    continue
                e = ext[k, ty, tx]
                if e[0] < 0:
                    e[0] = y
                    e[2] = w
                    e[3] = 0
                    e[4] = 0
                e[1] = y + 1
                # Byte lanes of bit k: 1 where the cell has it; the product sums the lanes.
                shift = np.uint64(k)
                count = 0
                first = -1
                last = -1
                for i in range(i0, i1):
                    lanes = (wrow[i] >> shift) & _ONES
                    if lanes:
                        count += np.int64((lanes * _ONES) >> np.uint64(56))
                        if first < 0:
                            first = i
                        last = i
                e[4] += count
                x = first * 8
                while not brow[x] & m:
                    x += 1
                if x < e[2]:
                    e[2] = x
                x = min(w, last * 8 + 8) - 1
                while not brow[x] & m:
                    x -= 1
                if x + 1 > e[3]:
                    e[3] = x + 1
    return ext


def _words(bits: np.ndarray) -> np.ndarray:
    """``bits`` as uint64 words per row (a zero-padded copy where the width is not 8·n)."""
    h, w = bits.shape
    if w % 8:
        padded = np.zeros((h, w + 8 - w % 8), np.uint8)
        padded[:, :w] = bits
        bits = padded
    return bits.view(np.uint64)


@njit(cache=True, nogil=True)
def _inflate_window(bits, mask, y0, y1, x0, x1, rc, r2, lut, out, g, sq, dist, block):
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
    # Row pass: d²(x) = min over |dx| <= rc of dx² + g(x + dx)², exact and branch-free so
    # that it vectorizes. Blocks of rows are laid out one after the other, each row padded by
    # rc cells of "far" = (rc + 1)² on both sides, so that one long loop per offset serves the
    # whole block (short rows cost no per-row loop overhead) and the block stays in cache.
    # The explicit casts keep numba from widening to int64.
    t_ = sq.dtype.type
    far = t_((rc + 1) * (rc + 1))
    stride = w + 2 * rc
    rows = max(1, min(h, block // stride))
    for r in range(rows):
        base = r * stride
        for x in range(rc):
            sq[base + x] = far
            sq[base + rc + w + x] = far
    for b0 in range(0, h, rows):
        nb = min(rows, h - b0)
        bmin = cap
        for r in range(nb):
            row = g[b0 + r, :w]
            m = cap
            for x in range(w):
                v = row[x]
                m = v if v < m else m
            bmin = m if m < bmin else bmin
            dst = sq[r * stride + rc: r * stride + rc + w]
            for x in range(w):
                v = t_(row[x])
                dst[x] = t_(v * v)
        if bmin > rc:
            continue
        # Offsets beyond sqrt(r2 - bmin²) cannot bring any cell of the block within the radius.
        reach = int(np.sqrt(r2 - np.int64(bmin) * bmin))
        while (reach + 1) * (reach + 1) + np.int64(bmin) * bmin <= r2:
            reach += 1
        reach = min(rc, reach)
        n = nb * stride - 2 * rc
        dd_ = dist[rc: rc + n]
        mid = sq[rc: rc + n]
        for i in range(n):
            dd_[i] = mid[i]
        for dx in range(1, reach + 1):
            dd = t_(dx * dx)
            left = sq[rc - dx: rc - dx + n]
            right = sq[rc + dx: rc + dx + n]
            for i in range(n):
                a = left[i]
                b = right[i]
                a = t_((a if a < b else b) + dd)
                c = dd_[i]
                dd_[i] = c if c < a else a
        for r in range(nb):
            src = dist[r * stride + rc: r * stride + rc + w]
            orow = out[y0 + b0 + r, x0:x1]
            for x in range(w):
                c = lut[src[x]]
                o = orow[x]
                orow[x] = c if c > o else o


@njit(cache=True, nogil=True)
def _stamp_window(bits, mask, y0, y1, x0, x1, rc, disk, lethal, out):
    """Max the cost disk of every boundary obstacle cell in bits[y0:y1, x0:x1] into ``out``.

    The nearest obstacle cell of any free cell is a boundary cell (one with a 4-neighbour
    outside the layer), so inner cells only need their own lethal cost.
    """
    h, w = bits.shape
    for y in range(y0, y1):
        for x in range(x0, x1):
            if not bits[y, x] & mask:
                continue
            if (0 < y < h - 1 and 0 < x < w - 1 and bits[y - 1, x] & mask
                    and bits[y + 1, x] & mask and bits[y, x - 1] & mask
                    and bits[y, x + 1] & mask):
                out[y, x] = lethal
                continue
            ya = max(0, y - rc)
            yb = min(h, y + rc + 1)
            xa = max(0, x - rc)
            xb = min(w, x + rc + 1)
            for yy in range(ya, yb):
                krow = disk[yy - y + rc, xa - x + rc: xb - x + rc]
                orow = out[yy, xa:xb]
                for i in range(xb - xa):
                    c = krow[i]
                    o = orow[i]
                    orow[i] = c if c > o else o


@njit(cache=True, nogil=True)
def _flush(bits, mask, wy0, wy1, wx0, wx1, count, rc, r2, lut, disk, out, g, sq, dist, block,
           row_cost, stamp_factor):
    """Inflate one window: stamping for a few obstacle cells, the banded EDT otherwise.

    Costs in rough units of one cell of EDT work: a stamp is 2rc + 1 short rows, a window
    cell needs the passes plus rc/8 for the offsets of the row pass.
    """
    h, w = bits.shape
    hh = min(h, wy1 + rc) - max(0, wy0 - rc)
    ww = min(w, wx1 + rc) - max(0, wx0 - rc)
    side = 2 * rc + 1
    stamp = stamp_factor * count * side * (side / 16.0 + 8.0)
    edt = hh * (ww + row_cost) * (1.0 + rc / 8.0)
    if stamp < edt:
        _stamp_window(bits, mask, wy0, wy1, wx0, wx1, rc, disk, lut[0], out)
    else:
        _inflate_window(bits, mask, max(0, wy0 - rc), min(h, wy1 + rc), max(0, wx0 - rc),
                        min(w, wx1 + rc), rc, r2, lut, out, g, sq, dist, block)


@njit(cache=True, nogil=True)
def _inflate_all(bits, words, layer_bits, rcs, r2s, luts, disks, tile, out, sq, dist, block,
                 row_cost, stamp_factor):
    """Every layer, in windows around its obstacles found per tile (``tile`` cells square)."""
    h, w = bits.shape
    ext = _tile_extents(bits, words, tile)
    g = np.empty((h, w), np.int16)
    nty = ext.shape[1]
    ntx = ext.shape[2]
    for li in range(layer_bits.shape[0]):
        k = layer_bits[li]
        mask = np.uint8(1 << k)
        rc = rcs[li]
        lut = luts[li]
        disk = disks[li]
        for ty in range(nty):
            # Merge the boxes of tiles in a row while one grown window costs less than two
            # (walls, racks), keep them apart otherwise (scattered points). A window costs
            # its area plus ``row_cost`` cells per row (the loop set-up of short rows).
            wy0 = -1
            wy1 = wx0 = wx1 = count = 0
            for tx in range(ntx + 1):
                if tx < ntx and ext[k, ty, tx, 0] < 0:
                    continue
                if tx < ntx:
                    by0, by1, bx0, bx1, bc = ext[k, ty, tx]
                    if wy0 >= 0:
                        my0, my1 = min(wy0, by0), max(wy1, by1)
                        merged = (my1 - my0 + 2 * rc) * (bx1 - wx0 + 2 * rc + row_cost)
                        apart = ((wy1 - wy0 + 2 * rc) * (wx1 - wx0 + 2 * rc + row_cost)
                                 + (by1 - by0 + 2 * rc) * (bx1 - bx0 + 2 * rc + row_cost))
                        if merged <= apart:
                            wy0, wy1, wx1 = my0, my1, bx1
                            count += bc
                            continue
                if wy0 >= 0:
                    _flush(bits, mask, wy0, wy1, wx0, wx1, count, rc, r2s[li], lut, disk, out,
                           g, sq, dist, block, row_cost, stamp_factor)
                if tx < ntx:
                    wy0, wy1, wx0, wx1, count = ext[k, ty, tx]
    return out


def inflate_layers(bits: np.ndarray, kernels: list[LayerKernel],
                   out: np.ndarray | None = None, tile: int = TILE, block: int = BLOCK,
                   row_cost: int = ROW_COST, stamp_factor: float = 1.0) -> np.ndarray:
    """Max-combine the inflation of every layer into a uint8 grid (new, or ``out`` in place).

    ``bits`` (H, W) uint8 bit flags; obstacle cells get 254 from their own layer. Work is
    done in windows around the obstacles found per ``tile`` x ``tile`` cells, so free space
    costs little; ``block`` (cells) sizes the row blocks of the row pass to fit the cache.
    """
    bits = np.ascontiguousarray(bits, dtype=np.uint8)
    if tile % 8:
        raise ValueError(f"tile must be a multiple of 8 cells, got {tile}")
    if out is None:
        out = np.zeros(bits.shape, np.uint8)
    if not kernels:
        return out
    width = max(len(k.lut) for k in kernels)
    luts = np.zeros((len(kernels), width), np.uint8)
    for i, k in enumerate(kernels):
        luts[i, : len(k.lut)] = k.lut
    max_rc = max(k.radius_cells for k in kernels)
    # int16 squared distances vectorize twice as wide; sums up to 2 (rc + 1)² must fit.
    dist_dtype = np.int16 if 2 * (max_rc + 1) ** 2 <= np.iinfo(np.int16).max else np.int32
    size = max(block, bits.shape[1] + 2 * max_rc)
    side = 2 * max_rc + 1
    disks = np.zeros((len(kernels), side, side), np.uint8)
    for i, k in enumerate(kernels):
        disks[i, : 2 * k.radius_cells + 1, : 2 * k.radius_cells + 1] = k.disk
    _inflate_all(bits, _words(bits), np.array([k.bit for k in kernels], np.int64),
                 np.array([k.radius_cells for k in kernels], np.int64),
                 np.array([k.r2 for k in kernels], np.int64), luts, disks, tile, out,
                 np.empty(size, dist_dtype), np.empty(size, dist_dtype), block, row_cost,
                 stamp_factor)
    return out


def reference_inflate_layers(bits: np.ndarray, layers: list[tuple],
                             inscribed_radius: float, resolution: float,
                             out: np.ndarray | None = None) -> np.ndarray:
    """Straightforward reference: one scipy EDT per layer over the whole grid + the formula.

    ``layers``: (bit, inflation_radius m, cost_scaling_factor[, the layer's own inscribed
    radius m, default ``inscribed_radius``]) per layer.
    """
    if out is None:
        out = np.zeros(bits.shape, np.uint8)
    for bit, radius, k, *own in layers:
        mask = (bits & np.uint8(1 << bit)) != 0
        if not mask.any():
            continue
        d = distance_transform_edt(~mask) * resolution
        r_in = own[0] if own else inscribed_radius
        np.maximum(out, cost_of_distance(d, r_in, radius, k), out=out)
    return out


def opencv_inflate_layers(bits: np.ndarray, kernels: list[LayerKernel],
                          out: np.ndarray | None = None) -> np.ndarray:
    """Baseline of the new Nav2 inflation layer's family: exact EDT + cost table per layer.

    One ``cv2.distanceTransform(DIST_L2, DIST_MASK_PRECISE)`` (exact Euclidean, float32
    cells) per layer over the whole grid, then the layer's own table ``lut[d²]``. Distances
    are capped just beyond the radius first, so d² <= (rc + 1)² and float32 squares back to
    within 1e-3 of the integer d²: the costs equal :func:`inflate_layers` exactly. Uses
    OpenCV's thread pool as set (``cv2.setNumThreads``).
    """
    bits = np.ascontiguousarray(bits, dtype=np.uint8)
    if out is None:
        out = np.zeros(bits.shape, np.uint8)
    for k in kernels:
        free = (bits & np.uint8(1 << k.bit)) == 0
        if free.all():
            continue
        d = cv2.distanceTransform(free.view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        np.minimum(d, np.float32(k.radius_cells + 1), out=d)
        np.multiply(d, d, out=d)
        d += np.float32(0.5)
        np.maximum(out, k.lut.take(d.astype(np.int16)), out=out)
    return out


