"""The obstacle layer (Nav2's ``ObstacleLayer``): depth points mark obstacle cells, rays clear
them, marks persist per class; detections only label the cells.

State per cell: the class-blind obstacle bit ``geometry`` (every obstacle point marks it; the
classic costmap's obstacles), a label bit per class in ``bits`` (as
:class:`ObstacleGrid`), ``seen`` (the known cells) and, for every class
(or the obstacle bit) whose ``persistence_s`` is finite, the time it was last marked (float32 s
since the first update, NaN = none). Labels live on obstacle cells only, and an obstacle cell
without a live label is ``default`` (:func:`label_bits`). Per update,
in costmap_2d's order:

1. *Rolling window*: the arrays shift with the window; cells entering are free and unknown.
2. *Decay*: a label unseen for more than its class's ``persistence_s`` is removed; the
   obstacle itself decays only with a finite ``classic.persistence_s``.
3. *Clearing*: each depth ray, in the floor plane from the sensor, removes every class from the
   cells it crosses (:mod:`riskmap.costmap.raytrace`) up to ``raytrace_max_range``, never from
   its endpoint's cell.
4. *Marking*: obstacle points within ``obstacle_max_range`` (floor-plane distance from the
   sensor) mark their cell, labelled points label it, with the update's time; then the labels
   are fitted to the obstacle cells (default where none).

Its bounds: the cells that became known and the obstacle cells that changed; its costs: 254
(lethal) on obstacle cells. :attr:`dirty` holds, per channel (a class name, or ``"obstacle"``
for the obstacle bit), the boxes of cells whose bit changed in the last update, for the
inflation layers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from riskmap.costmap.costs import LETHAL
from riskmap.costmap.geometry import (
    Box,
    GridSpec,
    box_of,
    grow,
    mark_cells,
    merge,
    shift_array,
    union,
)
from riskmap.costmap.layers.base import Layer, LayerUpdate, Nav2Export
from riskmap.costmap.params import (
    DEFAULT_CLASS,
    RESOLUTION_M,
    CostmapParams,
    check_class_count,
    check_class_name,
    valid_class_names,
)
from riskmap.costmap.raytrace import crossed_cells
from riskmap.costmap.registry import register_layer

OBSTACLE = "obstacle"  # the channel of the class-blind obstacle bit


@dataclass
class ObstacleGrid:
    """Obstacle cells per class: ``bits[r, c]`` has bit i set where class ``names[i]`` is."""

    grid: GridSpec
    bits: np.ndarray
    names: tuple[str, ...]

    @classmethod
    def empty(cls, grid: GridSpec) -> ObstacleGrid:
        names = valid_class_names()
        check_class_count(names)  # no CostmapParams here to have checked them
        return cls(grid, np.zeros(grid.shape, np.uint8), names)

    def bit(self, class_name: str | None) -> int:
        name = DEFAULT_CLASS if class_name is None else class_name
        check_class_name(name)
        return self.names.index(name)

    def add_points(self, class_name: str | None, xy: np.ndarray) -> None:
        """Mark the cells hit by world points (N, >=2, metres) as obstacles of a class."""
        mark_cells(self.grid, np.asarray(xy, dtype=np.float64), self.bits,
                   1 << self.bit(class_name))

    def add_mask(self, class_name: str | None, mask: np.ndarray) -> None:
        """Mark the cells of a bool grid mask as obstacles of a class."""
        if mask.shape != self.bits.shape:
            raise ValueError(f"mask is {mask.shape}, grid is {self.bits.shape}")
        self.bits[mask] |= np.uint8(1 << self.bit(class_name))

    def mask(self, class_name: str | None) -> np.ndarray:
        return (self.bits & np.uint8(1 << self.bit(class_name))) != 0

    @classmethod
    def from_points(cls, grid: GridSpec, obstacles_xy: np.ndarray,
                    labelled: list[tuple[str | None, np.ndarray]]) -> ObstacleGrid:
        """Every point of ``obstacles_xy`` (N, >=2, world m) marks an obstacle cell; each
        (class, points) of ``labelled`` labels the obstacle cells its points fall in (None:
        no label; its points are obstacles all the same). Cells where several classes meet
        keep every class, so the largest margin wins in the master's maximum; obstacle cells
        without a label are ``default`` (:func:`label_bits`)."""
        out = cls.empty(grid)
        geometry = mark_cells(grid, np.asarray(obstacles_xy, np.float64).reshape(-1, 2)
                              if len(obstacles_xy) else np.empty((0, 2)))
        for name, xy in labelled:
            xy = np.asarray(xy, np.float64)
            mark_cells(grid, xy, geometry)
            if name is not None and name != DEFAULT_CLASS:
                out.add_points(name, xy)
        out.bits = label_bits(out.bits, geometry, out.default_mask)
        return out

    @property
    def default_mask(self) -> np.uint8:
        return np.uint8(1 << self.names.index(DEFAULT_CLASS))

    def labels(self, params: CostmapParams) -> np.ndarray:
        """One class index (into ``names``) per cell, -1 where no obstacle: of a cell's
        classes the one with the widest margin (radius, then the slower decay)."""
        order = sorted(range(len(self.names)), key=lambda i: (
            params.classes[self.names[i]].inflation_radius,
            -params.classes[self.names[i]].cost_scaling_factor))
        out = np.full(self.bits.shape, -1, np.int8)
        for i in order:  # the widest margin last, so it wins
            out[(self.bits & np.uint8(1 << i)) != 0] = i
        return out


def label_bits(labels: np.ndarray, geometry: np.ndarray, default_mask) -> np.ndarray:
    """Class bits (uint8, same shape) of obstacle cells: the bits of ``labels`` where
    ``geometry`` (uint8, non-zero = obstacle) holds an obstacle, none elsewhere, and
    ``default_mask`` alone on obstacle cells without another label."""
    dm = np.uint8(default_mask)
    out = np.where(geometry != 0, labels & ~dm, 0).astype(np.uint8)
    out[(geometry != 0) & (out == 0)] = dm
    return out



@dataclass
class _Channel:
    """One bit of the state: its array, decay and the cells it changed."""

    name: str
    mask: np.uint8
    bits: np.ndarray
    persistence_s: float
    last: np.ndarray | None  # float32 s since the first update, NaN = none; None: never decays
    live: Box | None = None  # holds every cell with a finite ``last``


@njit(cache=True, nogil=True)
def _decay(last, bits, mask, r0, r1, c0, c1, t, persistence, boxes):
    """Remove the marks of ``bits[r0:r1, c0:c1] & mask`` last seen more than ``persistence``
    s before ``t``; boxes[0] = the removed cells, boxes[1] = the cells still marked (row0,
    row1, col0, col1; row1 = -1: none). Returns the number removed."""
    keep = ~mask
    n = 0
    for b in range(2):
        boxes[b, 0] = r1
        boxes[b, 1] = -1
        boxes[b, 2] = c1
        boxes[b, 3] = -1
    for r in range(r0, r1):
        lrow = last[r]
        brow = bits[r]
        for c in range(c0, c1):
            v = lrow[c]
            if v != v:
                continue
            b = 0 if t - v > persistence else 1
            if b == 0:
                lrow[c] = np.nan
                brow[c] &= keep
                n += 1
            boxes[b, 0] = min(boxes[b, 0], r)
            boxes[b, 1] = max(boxes[b, 1], r + 1)
            boxes[b, 2] = min(boxes[b, 2], c)
            boxes[b, 3] = max(boxes[b, 3], c + 1)
    return n


@njit(cache=True, nogil=True)
def _clear_cells(idx, bits, classic_bits, seen, width, found, box):
    """Clear the flat cells ``idx`` (repeats allowed): each cell that held class or obstacle
    marks goes into ``found`` once as (cell, old bits, old obstacle bits) and loses them all;
    every cell becomes seen, ``box`` = (row0, row1, col0, col1) of the newly seen ones
    (row1 = -1: none). Returns the number of rows of ``found``."""
    k = 0
    box[0] = np.iinfo(np.int64).max
    box[1] = -1
    box[2] = np.iinfo(np.int64).max
    box[3] = -1
    for i in range(idx.shape[0]):
        c = idx[i]
        if bits[c] | classic_bits[c]:
            found[k, 0] = c
            found[k, 1] = bits[c]
            found[k, 2] = classic_bits[c]
            k += 1
            bits[c] = 0
            classic_bits[c] = 0
        if not seen[c]:
            seen[c] = True
            r, col = c // width, c % width
            box[0] = min(box[0], r)
            box[1] = max(box[1], r + 1)
            box[2] = min(box[2], col)
            box[3] = max(box[3], col + 1)
    return k


@register_layer("obstacle")
class ObstacleLayer(Layer):
    """Obstacle cells and their class labels on ``grid``; see the module docstring.

    ``names``: the class of each label bit (:func:`~riskmap.costmap.params.valid_class_names`).
    ``seen`` is None when unknown space is not tracked.
    """

    order = "first"  # the other layers read its cells

    @classmethod
    def nav2(cls, params, section, *, map: str = "semantic", resolution: float = RESOLUTION_M
             ) -> Nav2Export:
        """Nothing of its own: Nav2's obstacle layers sit in the inflation layer's export
        (one per class), the persistence of a class's marks has no Nav2 parameter."""
        return Nav2Export(left_out="the label persistence per class (persistence_s), the "
                          "track labels and the label method (labels)")

    def __init__(self, params: CostmapParams, grid: GridSpec, track_unknown: bool = True,
                 decays: bool = True):
        self.params = params
        self.grid = grid
        self.names = valid_class_names()  # at most MAX_CLASSES: CostmapParams checks
        shape = grid.shape
        self.bits = np.zeros(shape, np.uint8)
        self.geometry = np.zeros(shape, np.uint8)
        # ``known``: the cells some ray or reading saw, tracked always; ``seen`` is it where
        # unknown space counts (the unknown layer's input), else None.
        self.known = np.zeros(shape, bool)
        self.seen = self.known if track_unknown else None
        persist = {n: params.classes[n].persistence_s if decays else math.inf
                   for n in self.names}
        self._channels = [self._channel(n, 1 << i, self.bits, persist[n])
                          for i, n in enumerate(self.names)]
        self._default = self._channels[self.names.index(DEFAULT_CLASS)]
        self._obstacle = self._channel(OBSTACLE, 1, self.geometry,
                                       params.classic.persistence_s if decays else math.inf)
        self.dirty: dict[str, list[Box]] = {ch.name: [] for ch in self._all()}
        self._bounds: list[Box] = []
        self.cleared = self.marked = self.decayed = 0

    @classmethod
    def of(cls, obstacles: ObstacleGrid, params: CostmapParams,
           unknown: np.ndarray | None = None) -> ObstacleLayer:
        """A layer holding a finished obstacle grid (a single frame's), ``unknown`` cells
        (bool grid) unknown; every cell counts as changed at its first update."""
        layer = cls(params, obstacles.grid, track_unknown=unknown is not None, decays=False)
        layer.bits[:] = obstacles.bits
        layer.geometry[:] = obstacles.bits != 0
        if unknown is not None:
            layer.seen[:] = ~unknown
        full = (0, obstacles.grid.height, 0, obstacles.grid.width)
        for ch in layer._all():
            layer.dirty[ch.name] = [full]
        layer._bounds = [full]
        return layer

    @classmethod
    def from_build(cls, build) -> ObstacleLayer:
        return build.obstacle  # the map's one obstacle layer, made with the map

    def _channel(self, name: str, mask: int, bits: np.ndarray, persistence_s: float
                 ) -> _Channel:
        finite = math.isfinite(persistence_s)
        return _Channel(name, np.uint8(mask), bits, persistence_s,
                        np.full(self.grid.shape, np.nan, np.float32) if finite else None)

    def _all(self) -> list[_Channel]:
        return [*self._channels, self._obstacle]

    def channel_bit(self, name: str) -> tuple[np.ndarray, int]:
        """(the uint8 array holding channel ``name``'s bit, the bit's index)."""
        if name == OBSTACLE:
            return self.geometry, 0
        return self.bits, self.names.index(name)

    # ------------------------------------------------------------------------ update

    def update_bounds(self, update: LayerUpdate | None) -> list[Box]:
        if update is None:  # a finished grid: its first call reports everything
            bounds, self._bounds = self._bounds, []
            return bounds
        for name in self.dirty:
            self.dirty[name] = []
        self.grid = update.grid
        if update.shift != (0, 0):
            self._shift(*update.shift)
        known: list[Box] = []  # boxes of newly known cells
        t = np.float32(update.t)
        self.decayed = self._decay(update.t)
        self.cleared = self._clear(update.sensor, update.ray_ends, known)
        self.marked = self._mark(update.sensor, update.points, update.obstacles, t, known)
        self._relabel()
        # Cells that left the window lie outside it: clipped away.
        shape = self.grid.shape
        return known + [grow(b, 0, shape) for b in self.dirty[OBSTACLE]]

    def update_costs(self, master: np.ndarray, box: Box) -> None:
        sl = np.s_[box[0]:box[1], box[2]:box[3]]
        master[sl][self.geometry[sl] != 0] = LETHAL

    def _shift(self, dr: int, dc: int) -> None:
        h, w = self.grid.height, self.grid.width
        for a, fill in ((self.bits, 0), (self.geometry, 0), (self.known, False)):
            shift_array(a, dr, dc, fill)
        # Cells that left (just outside the window now) and that entered changed their bits.
        gone, came = [], []
        if dr:
            gone.append((-dr, 0, 0, w) if dr > 0 else (h, h - dr, 0, w))
            came.append((h - dr, h, 0, w) if dr > 0 else (0, -dr, 0, w))
        if dc:
            gone.append((0, h, -dc, 0) if dc > 0 else (0, h, w, w - dc))
            came.append((0, h, w - dc, w) if dc > 0 else (0, h, 0, -dc))
        for ch in self._all():
            if ch.last is not None:
                shift_array(ch.last, dr, dc, np.nan)
                if ch.live is not None:
                    b = (max(0, ch.live[0] - dr), min(h, ch.live[1] - dr),
                         max(0, ch.live[2] - dc), min(w, ch.live[3] - dc))
                    ch.live = b if b[0] < b[1] and b[2] < b[3] else None
            self.dirty[ch.name] += gone + came

    def _decay(self, t: float) -> int:
        n = 0
        boxes = np.empty((2, 4), np.int64)
        for ch in self._all():
            if ch.last is None or ch.live is None:
                continue
            k = _decay(ch.last, ch.bits, ch.mask, *ch.live, t, ch.persistence_s, boxes)
            if k:
                self.dirty[ch.name].append(tuple(int(v) for v in boxes[0]))
            ch.live = tuple(int(v) for v in boxes[1]) if boxes[1, 1] >= 0 else None
            if ch is not self._obstacle:
                n += k
        return n

    def _clear(self, sensor: np.ndarray, ends: np.ndarray, known: list[Box]) -> int:
        from_raytrace = crossed_cells(self.grid, sensor, ends, self.params.raytrace_max_range)
        g = self.grid
        w = g.width
        # One pass in numba over the (many, repeated) crossed cells; the few cells that held
        # marks come back for the per-channel bookkeeping.
        found = np.empty((min(len(from_raytrace), g.width * g.height), 3), np.int64)
        box = np.empty(4, np.int64)
        k = _clear_cells(from_raytrace, self.bits.reshape(-1), self.geometry.reshape(-1),
                         self.known.reshape(-1), w, found, box)
        if box[1] >= 0:
            known.append(tuple(int(v) for v in box))
        cells, n = found[:k, 0], 0
        for old, channels in ((found[:k, 1], self._channels), (found[:k, 2], [self._obstacle])):
            for ch in channels:
                sel = cells[(old & ch.mask) != 0]
                if not len(sel):
                    continue
                if ch.last is not None:
                    ch.last.reshape(-1)[sel] = np.nan
                self.dirty[ch.name].append(box_of(sel, w))
                if ch is not self._obstacle:
                    n += len(sel)
        # Known as well: the endpoints' cells within the ray-trace range.
        dist = np.hypot(ends[:, 0] - sensor[0], ends[:, 1] - sensor[1])
        self._see(g.flat_cells(ends[dist <= self.params.raytrace_max_range]), known)
        return n

    def _see(self, idx: np.ndarray, known: list[Box]) -> None:
        flat = self.known.reshape(-1)
        new = idx[~flat[idx]]
        if len(new):
            flat[new] = True
            known.append(box_of(new, self.grid.width))

    def _cells_in_range(self, sensor: np.ndarray, xy: np.ndarray) -> np.ndarray:
        return self.grid.flat_cells(xy[np.hypot(xy[:, 0] - sensor[0], xy[:, 1] - sensor[1])
                                       <= self.params.obstacle_max_range])

    def _mark(self, sensor: np.ndarray, pts: dict[str, np.ndarray], geometry: np.ndarray,
              t: np.float32, known: list[Box]) -> int:
        """Labels into the class channels, every point into the obstacle bit; the number
        of obstacle cells marked anew."""
        marked = [self._cells_in_range(sensor, geometry)] if len(geometry) else []
        for name, xy in pts.items():
            idx = self._cells_in_range(sensor, xy)
            if not len(idx):
                continue
            if name != DEFAULT_CLASS:
                self._mark_channel(self._channels[self.names.index(name)], idx, t)
            marked.append(idx)
        idx = np.concatenate(marked) if marked else np.empty(0, np.int64)
        if not len(idx):
            return 0
        self._see(idx, known)
        return self._mark_channel(self._obstacle, idx, t)

    def _relabel(self) -> None:
        """Fit the labels to the obstacle bit where either changed this update: labels on
        obstacle cells only (a removed label's time is dropped), ``default`` where an
        obstacle cell has none (:func:`label_bits`)."""
        shape = self.grid.shape
        boxes = [grow(b, 0, shape) for ch in self._all() if ch is not self._default
                 for b in self.dirty[ch.name]]
        w = self.grid.width
        for b in merge(boxes):
            sl = np.s_[b[0]:b[1], b[2]:b[3]]
            old = self.bits[sl]
            new = label_bits(old, self.geometry[sl], self._default.mask)
            diff = old ^ new
            if not diff.any():
                continue
            self.bits[sl] = new
            for ch in self._channels:
                changed = (diff & ch.mask) != 0
                if not changed.any():
                    continue
                rows, cols = np.nonzero(changed)
                self.dirty[ch.name].append(box_of((rows + b[0]) * w + cols + b[2], w))
                if ch.last is not None:
                    ch.last[sl][changed & ((new & ch.mask) == 0)] = np.nan

    def _mark_channel(self, ch: _Channel, idx: np.ndarray, t: np.float32) -> int:
        w = self.grid.width
        flat = ch.bits.reshape(-1)
        new = np.unique(idx[(flat[idx] & ch.mask) == 0])
        flat[idx] |= ch.mask
        if ch.last is not None:
            ch.last.reshape(-1)[idx] = t
            box = box_of(idx, w)
            ch.live = box if ch.live is None else union((ch.live, box))
        if len(new):
            self.dirty[ch.name].append(box_of(new, w))
        return len(new)

    # ------------------------------------------------------------------------ state

    def obstacles(self) -> ObstacleGrid:
        """The class marks of the current grid (a copy), as a single frame's obstacle grid."""
        return ObstacleGrid(self.grid, self.bits.copy(), self.names)

    def class_bits(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The class bits and obstacle bits derived from the state at time ``t`` (s since the
        first update): a finite-persistence mark counts while its age is within
        ``persistence_s``, labels on obstacle cells only, ``default`` on the others."""
        bits = self.bits.copy()
        geometry = self.geometry.copy()
        for ch, out in [*((c, bits) for c in self._channels), (self._obstacle, geometry)]:
            if ch.last is None:
                continue
            alive = (t - ch.last.astype(np.float64)) <= ch.persistence_s  # NaN: False
            out &= ~ch.mask
            out[alive] |= ch.mask
        return label_bits(bits, geometry, self._default.mask), geometry
