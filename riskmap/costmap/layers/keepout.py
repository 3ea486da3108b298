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

from riskmap.costmap.geometry import MAX_EXTENT_M, Box, GridSpec, area, box_of, shift_array
from riskmap.costmap.inflation import inflate_layers, layer_kernel
from riskmap.costmap.layers.base import Layer, LayerBuild, Nav2Export, max_into
from riskmap.costmap.params import RESOLUTION_M
from riskmap.costmap.registry import register_layer

# Size limits of a zone: corners within MAX_EXTENT_M (10 km) of the world origin, at most
# MAX_CORNERS corners a polygon, an inflation radius of at most MAX_INFLATION_M metres.
MAX_CORNERS = 10000
MAX_INFLATION_M = 100.0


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
            if len(pts) > MAX_CORNERS or np.abs(pts).max() > MAX_EXTENT_M:
                raise ValueError(f"{where}: polygons[{i}] must have at most {MAX_CORNERS} "
                                 f"corners within {MAX_EXTENT_M:g} m of the world origin "
                                 f"(MAX_EXTENT_M); got {len(pts)} corners reaching "
                                 f"{np.abs(pts).max():g} m")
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
        if not (0 <= radius <= MAX_INFLATION_M and 0 <= k < np.inf):
            raise ValueError(f"{where}: inflation_radius ({radius}) must be in 0..."
                             f"{MAX_INFLATION_M:g} m and cost_scaling_factor ({k}) finite "
                             ">= 0")
        return cls(tuple(polygons), radius, k)


def polygon_cells(grid: GridSpec, polygon) -> np.ndarray:
    """Bool grid of the cells whose centre lies inside ``polygon`` ((x, y) m; even-odd)."""
    out = np.zeros(grid.shape, bool)
    poly = np.asarray(polygon, np.float64)
    # Only the cells of the polygon's bounding box can have their centre inside.
    box = grid.window(*poly.min(axis=0), *poly.max(axis=0))
    if not area(box):
        return out
    px, py = np.meshgrid(*grid.cell_centres(box))
    inside = np.zeros(px.shape, bool)
    for (xa, ya), (xb, yb) in zip(poly, np.roll(poly, -1, axis=0)):
        if ya == yb:
            continue
        crosses = (ya > py) != (yb > py)
        xcross = xa + (py - ya) * (xb - xa) / (yb - ya)
        inside ^= crosses & (px < xcross)
    out[box[0]:box[1], box[2]:box[3]] = inside
    return out


KEEPOUT_FILTER = "nav2_costmap_2d::KeepoutFilter"
FILTER_INFO_TOPIC, MASK_TOPIC = "/costmap_filter_info", "/keepout_filter_mask"
MASK_MARGIN_M = 1.0  # the mask covers the zones' box grown by this much


@register_layer("keepout")
class KeepoutLayer(Layer):
    """The zones' costs, computed once per grid origin; see the module docstring."""

    Params = KeepoutParams

    def __init__(self, grid: GridSpec, zones: KeepoutParams, inscribed_radius: float):
        self.zones = zones
        self.kernel = layer_kernel(0, inscribed_radius, zones.inflation_radius,
                                   zones.cost_scaling_factor, grid.resolution)
        self.grid = grid
        self.costs = self._costs(grid)
        self._reported = False

    @classmethod
    def from_build(cls, build: LayerBuild) -> KeepoutLayer:
        return cls(build.grid, build.section, build.params.inscribed_radius)

    @classmethod
    def nav2(cls, params, section: KeepoutParams, *, map: str = "semantic",
             resolution: float = RESOLUTION_M) -> Nav2Export:
        """Nav2's KeepoutFilter with its mask (100 inside a zone, 0 elsewhere, over the
        zones' box grown by :data:`MASK_MARGIN_M`; map_server files beside the parameter
        file), served by a map server and a costmap filter info server."""
        if map == "classic":
            return Nav2Export()
        corners = np.concatenate([np.asarray(p) for p in section.polygons])
        lo = corners.min(axis=0) - MASK_MARGIN_M
        hi = corners.max(axis=0) + MASK_MARGIN_M
        w, h = (int(np.ceil(v / resolution)) for v in hi - lo)
        grid = GridSpec(w, h, resolution, float(lo[0]), float(lo[1]))
        inside = np.zeros(grid.shape, bool)
        for poly in section.polygons:
            inside |= polygon_cells(grid, poly)
        mask = np.where(inside, 100, 0).astype(np.int8)
        return Nav2Export(
            filters={"keepout_filter": {"plugin": KEEPOUT_FILTER, "enabled": True,
                                        "filter_info_topic": FILTER_INFO_TOPIC}},
            nodes={"keepout_mask_server": {"topic_name": MASK_TOPIC,
                                           "yaml_filename": "{keepout_mask}"},
                   "costmap_filter_info_server": {
                       "type": 0, "filter_info_topic": FILTER_INFO_TOPIC,
                       "mask_topic": MASK_TOPIC, "base": 0.0, "multiplier": 1.0}},
            masks={"keepout_mask": (mask, grid)},
            left_out="the keep-out zones' own inflation (Nav2 does not inflate filters)")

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
        return [box_of(np.flatnonzero(changed), self.grid.width)]

    def update_costs(self, master: np.ndarray, box: Box) -> None:
        max_into(master, self.costs, box)
