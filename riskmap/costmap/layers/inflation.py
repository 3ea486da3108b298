"""The inflation layers (Nav2's ``InflationLayer``, one per safety class as in a
``nav2_costmap_2d::CostmapLayer`` container): each class's obstacle cells inflated with that
class's radius and scaling (:mod:`riskmap.costmap.inflation`), max-combined into the master.

One :class:`InflationLayer` holds the channels it inflates (the safety classes and
``default`` for the semantic map, the class-blind obstacle bit with ``classic`` for the classic
map) and one cost grid per channel. Per update it re-inflates each channel in the boxes of cells
whose bit changed (:attr:`ObstacleLayer.dirty <riskmap.costmap.layers.obstacle.ObstacleLayer>`),
grown by the channel's radius; the inflation reads the box grown once more, so obstacles just
outside contribute. Its bounds are those grown boxes.
"""

from __future__ import annotations

import numpy as np

from riskmap.costmap.geometry import Box, grow, merge, shift_array
from riskmap.costmap.inflation import (
    LayerKernel,
    inflate_layers,
    layer_kernel,
    opencv_inflate_layers,
    reference_inflate_layers,
)
from riskmap.costmap.layers.base import Layer, LayerUpdate, Nav2Export, max_into
from riskmap.costmap.layers.obstacle import OBSTACLE, ObstacleLayer
from riskmap.costmap.params import NAV2_CONTAINER_PREFIX, RESOLUTION_M, CostmapParams, Inflation
from riskmap.costmap.registry import register_layer

METHODS = ("fast", "scipy", "opencv")

# Nav2's plugin names (nav2_costmap_2d), its combination_method 1 = Max, and the topic of the
# points a detector labels with class <c> ("all": every obstacle point, for the classic map).
OBSTACLE_PLUGIN = "nav2_costmap_2d::ObstacleLayer"
INFLATION_PLUGIN = "nav2_costmap_2d::InflationLayer"
CONTAINER_PLUGIN = "nav2_costmap_2d::PluginContainerLayer"
COMBINE_MAX = 1
POINTS_TOPIC = "/riskmap/{}/points"


def nav2_obstacle_layer(params: CostmapParams, topic: str) -> dict:
    """A Nav2 ObstacleLayer entry marking and clearing from the PointCloud2 ``topic`` (points
    in ``map``; rays start at ``base_link``, the robot, as the project's start at the camera's
    floor position). Values typed as Nav2's obstacle_layer.cpp declares them (doubles as
    floats)."""
    band = {"min_obstacle_height": float(params.min_height),
            "max_obstacle_height": float(params.max_height)}
    source = {"topic": topic, "data_type": "PointCloud2", "sensor_frame": "base_link",
              "marking": True, "clearing": True, **band,
              "obstacle_max_range": float(params.obstacle_max_range),
              "raytrace_max_range": float(params.raytrace_max_range)}
    return {"plugin": OBSTACLE_PLUGIN, "enabled": True, "observation_sources": "depth",
            **band, "combination_method": COMBINE_MAX, "depth": source}


def nav2_inflation_layer(inf: Inflation) -> dict:
    """A Nav2 InflationLayer entry with one class's margin."""
    return {"plugin": INFLATION_PLUGIN, "enabled": True,
            "inflation_radius": float(inf.inflation_radius),
            "cost_scaling_factor": float(inf.cost_scaling_factor), "inflate_unknown": False}


@register_layer("inflation")
class InflationLayer(Layer):
    """Inflation of ``channels`` ((channel name, :class:`Inflation`), all bits of one array of
    ``obstacle``). ``method`` picks the inflation of a map built once, all with the same result:
    "fast" (windowed numba), "scipy" (the straightforward reference) or "opencv" (one exact
    OpenCV EDT + cost table per class over the whole grid); updates always use "fast"."""

    def __init__(self, obstacle: ObstacleLayer, channels: list[tuple[str, Inflation]],
                 inscribed_radius: float, method: str = "fast"):
        if method not in METHODS:
            raise ValueError(f"method must be 'fast', 'scipy' or 'opencv', got {method!r}")
        self.obstacle = obstacle
        self.method = method
        self.inscribed_radius = inscribed_radius
        self.channels = [name for name, _ in channels]
        self.inflations = [inf for _, inf in channels]
        arrays = {id(obstacle.channel_bit(n)[0]) for n in self.channels}
        if len(arrays) > 1:
            raise ValueError("one inflation layer inflates bits of one obstacle array")
        res = obstacle.grid.resolution
        self.kernels: list[LayerKernel] = [
            layer_kernel(obstacle.channel_bit(n)[1], inf.inscribed(inscribed_radius),
                         inf.inflation_radius, inf.cost_scaling_factor, res)
            for n, inf in channels]
        self.costs = [np.zeros(obstacle.grid.shape, np.uint8) for _ in channels]
        self._full: np.ndarray | None = None  # the one grid of a map built once

    @classmethod
    def from_build(cls, build) -> InflationLayer:
        if build.map == "classic":
            return cls.classic(build.obstacle, build.params, build.method)
        return cls.semantic(build.obstacle, build.params, build.method)

    @classmethod
    def nav2(cls, params: CostmapParams, section, *, map: str = "semantic",
             resolution: float = RESOLUTION_M) -> Nav2Export:
        """Nav2 inflates every lethal cell of its master alike, so each class's margin needs
        its own submap: a PluginContainerLayer ``semantic_<class>`` holding an ObstacleLayer
        on that class's points and an InflationLayer with its margin. The classic map: one
        obstacle layer on every point and one inflation with ``classic``."""
        if map == "classic":
            return Nav2Export({"obstacle_layer": nav2_obstacle_layer(params,
                                                                     POINTS_TOPIC.format("all")),
                               "inflation_layer": nav2_inflation_layer(params.classic)})
        plugins = {}
        for name, inf in params.classes.items():
            plugins[NAV2_CONTAINER_PREFIX + name] = {
                "plugin": CONTAINER_PLUGIN, "enabled": True, "combination_method": COMBINE_MAX,
                "plugins": [f"{name}_obstacles", f"{name}_inflation"],
                f"{name}_obstacles": nav2_obstacle_layer(params, POINTS_TOPIC.format(name)),
                f"{name}_inflation": nav2_inflation_layer(inf)}
        return Nav2Export(plugins, left_out="a class's keepout_radius (Nav2's InflationLayer "
                          "takes its 253 radius from the robot's footprint, one for all layers)")

    @classmethod
    def semantic(cls, obstacle: ObstacleLayer, params: CostmapParams, method: str = "fast"
                 ) -> InflationLayer:
        """One channel per class of ``obstacle`` (safety classes and ``default``)."""
        return cls(obstacle, [(n, params.classes[n]) for n in obstacle.names],
                   params.inscribed_radius, method)

    @classmethod
    def classic(cls, obstacle: ObstacleLayer, params: CostmapParams, method: str = "fast"
                ) -> InflationLayer:
        """Every obstacle alike with ``params.classic`` (the classic costmap)."""
        return cls(obstacle, [(OBSTACLE, params.classic)], params.inscribed_radius, method)

    def update_bounds(self, update: LayerUpdate | None) -> list[Box]:
        if update is None:
            return self._inflate_all()
        if update.shift != (0, 0):
            for c in self.costs:
                shift_array(c, *update.shift, 0)
        shape = self.obstacle.grid.shape
        out: list[Box] = []
        for i, (name, k) in enumerate(zip(self.channels, self.kernels)):
            rc = k.radius_cells
            boxes = merge([grow(b, rc, shape) for b in self.obstacle.dirty[name]], pad=rc)
            for b in boxes:
                if b[0] < b[1] and b[2] < b[3]:
                    self._inflate(i, b)
            out.extend(boxes)
        return out

    def _inflate_all(self) -> list[Box]:
        bits = self.obstacle.channel_bit(self.channels[0])[0]
        if self.method == "scipy":
            layers = [(k.bit, inf.inflation_radius, inf.cost_scaling_factor,
                       inf.inscribed(self.inscribed_radius))
                      for k, inf in zip(self.kernels, self.inflations)]
            self._full = reference_inflate_layers(bits, layers, self.inscribed_radius,
                                                  self.obstacle.grid.resolution)
        elif self.method == "opencv":
            self._full = opencv_inflate_layers(bits, self.kernels)
        else:
            self._full = inflate_layers(bits, self.kernels)
        g = self.obstacle.grid
        return [(0, g.height, 0, g.width)]

    def _inflate(self, i: int, b: Box) -> None:
        """Channel ``i``'s costs in box ``b`` from the obstacles within its radius of it."""
        k = self.kernels[i]
        bits = self.obstacle.channel_bit(self.channels[i])[0]
        p = grow(b, k.radius_cells, bits.shape)
        out = inflate_layers(bits[p[0]:p[1], p[2]:p[3]], [k])
        self.costs[i][b[0]:b[1], b[2]:b[3]] = out[b[0] - p[0]:b[1] - p[0],
                                                   b[2] - p[2]:b[3] - p[2]]

    def update_costs(self, master: np.ndarray, box: Box) -> None:
        for costs in [self._full] if self._full is not None else self.costs:
            max_into(master, costs, box)
