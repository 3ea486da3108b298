"""Keep-out zones (Nav2's ``KeepoutFilter``): polygons in world metres where the robot must not
go, lethal (254) inside and optionally inflated.

Parameters (the ``keepout`` section of the parameter file, with ``keepout`` in ``plugins``)::

    plugins: [obstacle, inflation, social, keepout, unknown]
    keepout:
      polygons:                       # world (x, y) metres, at least 3 corners each
        - [[2.0, 1.0], [4.0, 1.0], [4.0, 2.5], [2.0, 2.5]]
      inflation_radius: 0.5           # m; 0 = lethal cells only
      cost_scaling_factor: 5.0        # 1/m, as the inflation layers'

A cell is inside when its centre is (even-odd rule). Inside cells are lethal; cells within
``inflation_radius`` of one cost as an inflated obstacle would (costmap_2d's formula, with the
robot's ``inscribed_radius``). Zones are fixed in the world: a rolling window recomputes them
at its new origin and reports the cells that changed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from riskmap.costmap.geometry import Box, GridSpec, shift_array
from riskmap.costmap.inflation import inflate_layers, layer_kernel
from riskmap.costmap.layers.base import Layer, LayerBuild, max_into, register_layer


@dataclass(frozen=True)
class KeepoutParams:
    """``polygons``: tuples of (x, y) world metres; ``inflation_radius`` m,
    ``cost_scaling_factor`` 1/m."""

    polygons: tuple[tuple[tuple[float, float], ...], ...] = ()
    inflation_radius: float = 0.0
    cost_scaling_factor: float = 3.0

    @classmethod
    def parse(cls, spec: dict, where: str) -> KeepoutParams:
        valid = ("polygons", "inflation_radius", "cost_scaling_factor")
        bad = [k for k in spec if k not in valid]
        if bad:
            raise ValueError(f"{where}: unknown key(s) {', '.join(bad)}; valid: "
                             f"{', '.join(valid)}")
        polygons = []
        for i, poly in enumerate(spec.get("polygons") or []):
            try:
                pts = tuple((float(p[0]), float(p[1])) for p in poly)
            except (TypeError, ValueError, IndexError):
                raise ValueError(f"{where}: polygons[{i}] must be a list of [x, y] corners in "
                                 f"metres, got {poly!r}") from None
            if len(pts) < 3 or not np.isfinite(pts).all():
                raise ValueError(f"{where}: polygons[{i}] needs at least 3 finite [x, y] "
                                 f"corners, got {poly!r}")
            polygons.append(pts)
        if not polygons:
            raise ValueError(f"{where}: polygons: give at least one zone, e.g. polygons: "
                             "[[[2, 1], [4, 1], [4, 2.5]]] (world metres)")
        try:
            radius = float(spec.get("inflation_radius", cls.inflation_radius))
            k = float(spec.get("cost_scaling_factor", cls.cost_scaling_factor))
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: inflation_radius and cost_scaling_factor must be "
                             f"numbers ({e})") from None
        if not (radius >= 0 and k >= 0):
            raise ValueError(f"{where}: inflation_radius ({radius}) and cost_scaling_factor "
                             f"({k}) must be >= 0")
        return cls(tuple(polygons), radius, k)


def polygon_cells(grid: GridSpec, polygon) -> np.ndarray:
    """Bool grid of the cells whose centre lies inside ``polygon`` ((x, y) m; even-odd)."""
    out = np.zeros(grid.shape, bool)
    poly = np.asarray(polygon, np.float64)
    res = grid.resolution
    c0 = max(0, int(np.floor((poly[:, 0].min() - grid.origin_x) / res)))
    c1 = min(grid.width, int(np.ceil((poly[:, 0].max() - grid.origin_x) / res)) + 1)
    r0 = max(0, int(np.floor((poly[:, 1].min() - grid.origin_y) / res)))
    r1 = min(grid.height, int(np.ceil((poly[:, 1].max() - grid.origin_y) / res)) + 1)
    if c0 >= c1 or r0 >= r1:
        return out
    x = grid.origin_x + (np.arange(c0, c1) + 0.5) * res
    y = grid.origin_y + (np.arange(r0, r1) + 0.5) * res
    px, py = np.meshgrid(x, y)
    inside = np.zeros(px.shape, bool)
    for (xa, ya), (xb, yb) in zip(poly, np.roll(poly, -1, axis=0)):
        if ya == yb:
            continue
        crosses = (ya > py) != (yb > py)
        xcross = xa + (py - ya) * (xb - xa) / (yb - ya)
        inside ^= crosses & (px < xcross)
    out[r0:r1, c0:c1] = inside
    return out


@register_layer("keepout")
class KeepoutLayer(Layer):
    def __init__(self, grid: GridSpec, zones: KeepoutParams, inscribed_radius: float):
        self.zones = zones
        self.kernel = layer_kernel(0, inscribed_radius, zones.inflation_radius,
                                   zones.cost_scaling_factor, grid.resolution)
        self.grid = grid
        self.costs = self._costs(grid)
        self._reported = False

    @classmethod
    def check_spec(cls, spec: dict, where: str) -> None:
        KeepoutParams.parse(spec, where)

    @classmethod
    def from_build(cls, build: LayerBuild) -> KeepoutLayer:
        return cls(build.grid, KeepoutParams.parse(build.spec, "keepout"),
                   build.params.inscribed_radius)

    def _costs(self, grid: GridSpec) -> np.ndarray:
        inside = np.zeros(grid.shape, bool)
        for poly in self.zones.polygons:
            inside |= polygon_cells(grid, poly)
        return inflate_layers(inside.view(np.uint8), [self.kernel])

    def update_bounds(self, update) -> list[Box]:
        changed = None
        if update is not None and update.shift != (0, 0):
            old = self.costs.copy()
            shift_array(old, *update.shift, 0)
            self.grid = update.grid
            self.costs = self._costs(self.grid)
            changed = old != self.costs
        elif not self._reported:
            changed = self.costs != 0
        self._reported = True
        if changed is None or not changed.any():
            return []
        rows = np.nonzero(changed.any(axis=1))[0]
        cols = np.nonzero(changed.any(axis=0))[0]
        return [(int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1)]

    def update_costs(self, master: np.ndarray, box: Box) -> None:
        max_into(master, self.costs, box)
