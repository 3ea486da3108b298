"""The costmap parameters as a Nav2 ``costmap_2d`` parameter file (reading one back is
:func:`riskmap.costmap.params.load_params`'s).

The file holds the costmap nodes as Nav2's params files do (``<node>: <node>:
ros__parameters``): ``semantic_costmap`` (the node's ``robot_radius`` = ``inscribed_radius``,
``track_unknown_space``, ``resolution``, the map's ``width``/``height`` in whole metres, and
for a static map its ``origin_x``/``origin_y``) and ``classic_costmap``, whose ``plugins`` and
``filters`` are what each layer of ``plugins`` and ``classic_plugins`` exports
(:meth:`~riskmap.costmap.layers.base.Layer.nav2`): per safety class a
``nav2_costmap_2d::PluginContainerLayer`` with an ``ObstacleLayer`` on the class's points
(PointCloud2 on ``/riskmap/<class>/points``) and an ``InflationLayer`` with its margin
(:mod:`riskmap.costmap.layers.inflation`); with ``keepout``, a ``KeepoutFilter`` and the nodes
that serve its mask (map_server files beside the parameter file). The bag of a fused drive
(``tools/costmap.py --rosbag``) carries those points; on a robot, a node that runs the
detector would publish them (this project writes the parameters and the bag, not that node).

Every value has the type Nav2 declares for it (rclcpp refuses an int where a double is
declared and the reverse): ``width``/``height`` are ints (Nav2's ``costmap_2d_ros.cpp``), so a
map's size is rounded up to whole metres. ``PluginContainerLayer`` is in Nav2 for Jazzy (from
1.3.4, December 2024), Kilted and Rolling, not in Humble (docs/costmap.md, "Nav2 parameters").

What Nav2's layers cannot express is listed by each layer (:func:`left_out`) and kept, for the
round trip, as the project's own parameters in one YAML string of a node no Nav2 process runs
(``riskmap_costmap``), so that ``--params`` on the file gives the same costmaps.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import yaml

from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.io.map_server import write_map_server
from riskmap.costmap.params import (
    MAP_SIZE_M,
    NAV2_CLASSIC_NODE,
    NAV2_PROJECT_NODE,
    NAV2_SEMANTIC_NODE,
    RESOLUTION_M,
    CostmapParamError,
    CostmapParams,
)
from riskmap.utils.atomic import write_bytes

MAPS = {NAV2_SEMANTIC_NODE: ("semantic", "plugins"), NAV2_CLASSIC_NODE: ("classic",
                                                                          "classic_plugins")}


def _exports(params: CostmapParams, map: str, key: str, resolution: float) -> list:
    return [params.layer(n).nav2(params, params.section(n), map=map, resolution=resolution)
            for n in getattr(params, key)]


def left_out(params: CostmapParams) -> list[str]:
    """What the Nav2 file cannot express: ``<layer>: <what>``, one line per layer that says
    so."""
    exports = _exports(params, "semantic", "plugins", RESOLUTION_M)
    return [f"{n}: {e.left_out}" for n, e in zip(params.plugins, exports) if e.left_out]


def whole_metres(size_m: float) -> int:
    """A map side (m) as Nav2's int ``width``/``height``: rounded up to whole metres (a
    float's noise below a micrometre does not count)."""
    return max(1, math.ceil(round(float(size_m), 6)))


def map_size(rolling: tuple[float, float] | None = None, grid: GridSpec | None = None
             ) -> dict:
    """The costmap node's map: ``rolling_window``, ``width``, ``height`` (int metres, rounded
    up) and, for a static map, ``origin_x``/``origin_y`` (m, floats). ``rolling``: the
    window's (width, height) m; else ``grid``'s size and origin (default: a
    :data:`~riskmap.costmap.params.MAP_SIZE_M` map from (0, 0), Nav2's default origin)."""
    if rolling is not None:
        return {"rolling_window": True, "width": whole_metres(rolling[0]),
                "height": whole_metres(rolling[1])}
    if grid is None:
        size, origin = MAP_SIZE_M, (0.0, 0.0)
    else:
        size = (grid.width * grid.resolution, grid.height * grid.resolution)
        origin = (grid.origin_x, grid.origin_y)
    return {"rolling_window": False, "width": whole_metres(size[0]),
            "height": whole_metres(size[1]), "origin_x": float(origin[0]),
            "origin_y": float(origin[1])}


def nav2_params(params: CostmapParams, *, resolution: float = RESOLUTION_M,
                rolling: tuple[float, float] | None = None, masks: dict | None = None,
                grid: GridSpec | None = None) -> dict:
    """The Nav2 parameter file's mapping (see the module docstring). ``rolling``: the
    window's (width, height) in metres, or None for a static map of ``grid``'s size and
    origin (:func:`map_size`); ``masks``: mask name -> the file name a node's
    ``yaml_filename`` gets."""
    out, extras = {}, {}
    for node_name, (map, key) in MAPS.items():
        node = {"global_frame": "map", "robot_base_frame": "base_link",
                "robot_radius": float(params.inscribed_radius),
                "resolution": float(resolution),
                "track_unknown_space": bool(params.track_unknown),
                **map_size(rolling, grid)}
        plugins, filters, nodes = {}, {}, {}
        for e in _exports(params, map, key, resolution):
            plugins.update(e.plugins)
            filters.update(e.filters)
            nodes.update(e.nodes)
        node["plugins"] = list(plugins)
        node.update(plugins)
        if filters:
            node["filters"] = list(filters)
            node.update(filters)
        out[node_name] = {node_name: {"ros__parameters": node}}
        extras.update(nodes)
    for name, extra in extras.items():
        extra = {k: v.format(**(masks or {})) if isinstance(v, str) else v
                 for k, v in extra.items()}
        out[name] = {name: {"ros__parameters": extra}}
    out[NAV2_PROJECT_NODE] = {NAV2_PROJECT_NODE: {"ros__parameters": {
        "params_yaml": yaml.safe_dump(params.to_dict(), sort_keys=False)}}}
    return out


def write_nav2_params(path: str | os.PathLike, params: CostmapParams, *,
                      resolution: float = RESOLUTION_M,
                      rolling: tuple[float, float] | None = None,
                      grid: GridSpec | None = None) -> dict[str, Path]:
    """Write the Nav2 parameter file at ``path`` (atomically) and the masks the layers export
    as map_server files ``<stem>_<mask>.yaml/.pgm`` beside it; ``rolling``/``grid`` as
    :func:`nav2_params`'. Returns the paths by key."""
    path = Path(path)
    if path.suffix.lower() not in (".yaml", ".yml"):
        raise CostmapParamError(f"--nav2-params {path}: name the parameter file .yaml")
    paths: dict[str, Path] = {}
    names = {}
    for e in _exports(params, "semantic", "plugins", resolution):
        for mask, (occ, mask_grid) in e.masks.items():
            target = path.with_name(f"{path.stem}_{mask}.yaml")
            paths[mask] = write_map_server(target, occ, mask_grid)
            names[mask] = target.name
    data = nav2_params(params, resolution=resolution, rolling=rolling, masks=names, grid=grid)
    paths["nav2_params"] = write_bytes(path, yaml.safe_dump(data, sort_keys=False).encode())
    return paths
