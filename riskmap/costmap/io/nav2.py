"""The costmap parameters as a Nav2 ``costmap_2d`` parameter file, and back.

Nav2 inflates every lethal cell of its master alike, so one margin per safety class needs one
submap per class: a ``nav2_costmap_2d::PluginContainerLayer`` whose own ``plugins`` are an
``ObstacleLayer`` fed by that class's labelled depth points and an ``InflationLayer`` with the
class's ``inflation_radius`` and ``cost_scaling_factor`` (what Nav2 made the container for).
Per class ``<c>`` the file names the topic ``/riskmap/<c>/points`` (PointCloud2 of the points
the detections label ``<c>``, and for ``default`` every other obstacle point): a node running
the detector publishes them; this project writes the parameters, not that node.

The file holds two costmap nodes, as Nav2's params files do (``<node>: <node>: ros__parameters``):

- ``semantic_costmap``: ``robot_radius`` = ``inscribed_radius``, ``track_unknown_space``,
  ``resolution``, the rolling window's ``width``/``height``, one container per class (its
  obstacle layer with ``min/max_obstacle_height``, ``obstacle_max_range``,
  ``raytrace_max_range``, ``marking``, ``clearing``; its inflation with ``inflate_unknown:
  false``) and, with ``keepout`` in ``plugins``, a ``nav2_costmap_2d::KeepoutFilter`` in
  ``filters`` whose mask (the zones rasterized, map_server files beside the parameter file)
  a costmap filter info server must serve;
- ``classic_costmap``: one obstacle layer on all points and one inflation with ``classic``.

Not expressible in Nav2's layers and so left out (the docs say so): the proxemic costs (no
Nav2 layer), the label persistence per class, a class's ``keepout_radius`` (Nav2's
InflationLayer takes its 253 radius from the robot's footprint, one for every layer), the
keep-out zones' own inflation (Nav2 does not inflate filters), the track labels and the label
method. :func:`params_from_nav2` reads such a file back into
:class:`~riskmap.costmap.params.CostmapParams` (the same margins, ranges, band and robot).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import yaml

from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.io.map_server import write_map_server
from riskmap.costmap.layers.keepout import KeepoutParams, polygon_cells
from riskmap.costmap.params import CostmapParamError, CostmapParams, Inflation, load_params
from riskmap.utils.atomic import write_bytes

OBSTACLE_LAYER = "nav2_costmap_2d::ObstacleLayer"
INFLATION_LAYER = "nav2_costmap_2d::InflationLayer"
CONTAINER_LAYER = "nav2_costmap_2d::PluginContainerLayer"
KEEPOUT_FILTER = "nav2_costmap_2d::KeepoutFilter"
SEMANTIC_NODE, CLASSIC_NODE = "semantic_costmap", "classic_costmap"
COMBINE_MAX = 1  # Nav2's combination_method: 1 = Max
POINTS_TOPIC = "/riskmap/{}/points"
CONTAINER_PREFIX = "semantic_"  # semantic_<class>: one container layer per class


def _source(params: CostmapParams, topic: str) -> dict:
    return {"topic": topic, "data_type": "PointCloud2", "marking": True, "clearing": True,
            "min_obstacle_height": params.min_height, "max_obstacle_height": params.max_height,
            "obstacle_max_range": params.obstacle_max_range,
            "raytrace_max_range": params.raytrace_max_range}


def _obstacle_layer(params: CostmapParams, topic: str) -> dict:
    return {"plugin": OBSTACLE_LAYER, "enabled": True, "observation_sources": "depth",
            "min_obstacle_height": params.min_height, "max_obstacle_height": params.max_height,
            "combination_method": COMBINE_MAX, "depth": _source(params, topic)}


def _inflation_layer(inf: Inflation) -> dict:
    return {"plugin": INFLATION_LAYER, "enabled": True,
            "inflation_radius": inf.inflation_radius,
            "cost_scaling_factor": inf.cost_scaling_factor, "inflate_unknown": False}


def _node(params: CostmapParams, resolution: float, rolling: tuple[float, float] | None
          ) -> dict:
    node = {"global_frame": "map", "robot_base_frame": "base_link",
            "robot_radius": params.inscribed_radius, "resolution": resolution,
            "track_unknown_space": params.track_unknown, "rolling_window": rolling is not None}
    if rolling is not None:
        node["width"], node["height"] = rolling
    return node


def nav2_params(params: CostmapParams, *, resolution: float = 0.05,
                rolling: tuple[float, float] | None = None,
                keepout_mask: str | None = None) -> dict:
    """The Nav2 parameter file's mapping (see the module docstring). ``rolling``: the window's
    (width, height) in metres, or None for a map over the whole world; ``keepout_mask``: the
    file name of the keep-out mask's map_server YAML, served by the mask and filter info
    servers this adds."""
    sem = _node(params, resolution, rolling)
    sem["plugins"] = [CONTAINER_PREFIX + name for name in params.classes]
    for name, inf in params.classes.items():
        sem[CONTAINER_PREFIX + name] = {"plugin": CONTAINER_LAYER, "enabled": True,
                      "combination_method": COMBINE_MAX,
                      "plugins": [f"{name}_obstacles", f"{name}_inflation"],
                      f"{name}_obstacles": _obstacle_layer(params, POINTS_TOPIC.format(name)),
                      f"{name}_inflation": _inflation_layer(inf)}
    if "keepout" in params.plugins:
        sem["filters"] = ["keepout_filter"]
        sem["keepout_filter"] = {"plugin": KEEPOUT_FILTER, "enabled": True,
                                 "filter_info_topic": "/costmap_filter_info"}
    cls = _node(params, resolution, rolling)
    cls["plugins"] = ["obstacle_layer", "inflation_layer"]
    cls["obstacle_layer"] = _obstacle_layer(params, POINTS_TOPIC.format("all"))
    cls["inflation_layer"] = _inflation_layer(params.classic)
    out = {SEMANTIC_NODE: {SEMANTIC_NODE: {"ros__parameters": sem}},
           CLASSIC_NODE: {CLASSIC_NODE: {"ros__parameters": cls}}}
    if keepout_mask:
        out["keepout_mask_server"] = {"keepout_mask_server": {"ros__parameters": {
            "topic_name": "/keepout_filter_mask", "yaml_filename": keepout_mask}}}
        out["costmap_filter_info_server"] = {"costmap_filter_info_server": {
            "ros__parameters": {"type": 0, "filter_info_topic": "/costmap_filter_info",
                                "mask_topic": "/keepout_filter_mask", "base": 0.0,
                                "multiplier": 1.0}}}
    return out


def write_nav2_params(path: str | os.PathLike, params: CostmapParams, *,
                      resolution: float = 0.05, rolling: tuple[float, float] | None = None
                      ) -> dict[str, Path]:
    """Write the Nav2 parameter file at ``path`` (atomically) and, with ``keepout`` in
    ``params.plugins``, the keep-out mask as map_server files ``<stem>_keepout_mask.yaml/.pgm``
    beside it (100 inside a zone, 0 elsewhere, over the zones' box grown by 1 m). Returns the
    paths by key."""
    path = Path(path)
    if path.suffix.lower() not in (".yaml", ".yml"):
        raise CostmapParamError(f"--nav2-params {path}: name the parameter file .yaml")
    paths: dict[str, Path] = {}
    mask = None
    if "keepout" in params.plugins:
        zones = KeepoutParams.parse(params.plugin_params.get("keepout", {}), "keepout")
        corners = np.concatenate([np.asarray(p) for p in zones.polygons])
        lo, hi = corners.min(axis=0) - 1.0, corners.max(axis=0) + 1.0
        w, h = (int(np.ceil(v / resolution)) for v in hi - lo)
        grid = GridSpec(w, h, resolution, float(lo[0]), float(lo[1]))
        inside = np.zeros(grid.shape, bool)
        for poly in zones.polygons:
            inside |= polygon_cells(grid, poly)
        mask = path.with_name(f"{path.stem}_keepout_mask.yaml")
        paths["keepout_mask"] = write_map_server(mask, np.where(inside, 100, 0).astype(np.int8),
                                                 grid)
    data = nav2_params(params, resolution=resolution, rolling=rolling,
                       keepout_mask=mask.name if mask else None)
    paths["nav2_params"] = write_bytes(path, yaml.safe_dump(data, sort_keys=False).encode())
    return paths


def is_nav2_file(data) -> bool:
    """Whether a loaded YAML mapping is a Nav2 parameter file (``<node>: ros__parameters``)."""
    return isinstance(data, dict) and any(
        isinstance(v, dict) and any(isinstance(w, dict) and "ros__parameters" in w
                                    for w in v.values())
        for v in data.values())


def params_from_nav2(data: dict, where: str = "Nav2 parameters") -> CostmapParams:
    """:class:`CostmapParams` from a Nav2 parameter file written by :func:`nav2_params`: the
    per-class margins from the ``semantic_<class>`` containers, the classic margin, the robot, the
    band and ranges from the obstacle layers, ``track_unknown_space``. Everything else keeps
    its default."""
    def node(name):
        try:
            return data[name][name]["ros__parameters"]
        except (KeyError, TypeError):
            raise CostmapParamError(f"{where}: no {name}: {name}: ros__parameters (a file of "
                                    "tools/costmap.py --nav2-params has it)") from None

    sem, cls = node(SEMANTIC_NODE), node(CLASSIC_NODE)
    base = CostmapParams()
    classes = dict(base.classes)
    try:
        for name in sem["plugins"]:
            layer = sem[name]
            cname = name.removeprefix(CONTAINER_PREFIX)
            if layer.get("plugin") != CONTAINER_LAYER or cname not in classes:
                raise CostmapParamError(f"{where}: {SEMANTIC_NODE}.{name}: expected a "
                                        f"{CONTAINER_LAYER} named {CONTAINER_PREFIX}<class>, "
                                        f"classes: {', '.join(classes)}")
            inf = layer[f"{cname}_inflation"]
            radius = float(inf["inflation_radius"])
            classes[cname] = Inflation(radius, float(inf["cost_scaling_factor"]),
                                       classes[cname].persistence_s,
                                       min(classes[cname].keepout_radius, radius))
        c = cls["inflation_layer"]
        src = cls["obstacle_layer"]["depth"]
        return CostmapParams(
            inscribed_radius=float(sem["robot_radius"]), classes=classes,
            classic=Inflation(float(c["inflation_radius"]), float(c["cost_scaling_factor"]),
                              base.classic.persistence_s),
            min_height=float(src["min_obstacle_height"]),
            max_height=float(src["max_obstacle_height"]),
            obstacle_max_range=float(src["obstacle_max_range"]),
            raytrace_max_range=float(src["raytrace_max_range"]),
            track_unknown=bool(sem["track_unknown_space"]))
    except (KeyError, TypeError, ValueError) as e:
        if isinstance(e, CostmapParamError):
            raise
        raise CostmapParamError(f"{where}: missing or bad Nav2 parameter {e}") from None


def load_costmap_params(path: str | os.PathLike | None) -> CostmapParams:
    """Parameters from a project YAML (:func:`~riskmap.costmap.params.load_params`) or from a
    Nav2 parameter file (:func:`params_from_nav2`), told apart by ``ros__parameters``."""
    if path is not None and Path(path).is_file():
        try:
            data = yaml.safe_load(Path(path).read_text())
        except yaml.YAMLError:
            data = None  # load_params names the YAML error
        if is_nav2_file(data):
            return params_from_nav2(data, str(path))
    return load_params(path)
