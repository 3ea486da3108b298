"""tools/costmap.py --nav2-params: a Nav2 costmap_2d parameter file, read back with
yaml.safe_load, its names checked against Nav2's documentation, and read back into the
project's parameters."""

import numpy as np
import pytest
import yaml
from inprocess import run_tool

from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.io.map_server import read_map_server
from riskmap.costmap.io.nav2 import write_nav2_params
from riskmap.costmap.params import (
    CostmapParamError,
    CostmapParams,
    apply_overrides,
    load_params,
    nav2_to_dict,
)

COSTMAP = "tools/costmap.py"

# Quoted from Nav2's docs (docs.nav2.org, configuration guide: costmap_2d, Obstacle Layer,
# Inflation Layer, Plugin Container Layer, Keepout Filter) and nav2_costmap_2d's
# obstacle_layer.cpp (declareParameter of each observation source).
NAV2_COSTMAP = {"global_frame", "robot_base_frame", "robot_radius", "resolution",
                "track_unknown_space", "rolling_window", "width", "height", "plugins",
                "filters"}
NAV2_OBSTACLE = {"plugin", "enabled", "observation_sources", "min_obstacle_height",
                 "max_obstacle_height", "combination_method"}
NAV2_SOURCE = {"topic", "data_type", "marking", "clearing", "min_obstacle_height",
               "max_obstacle_height", "obstacle_max_range", "raytrace_max_range",
               "sensor_frame"}
NAV2_INFLATION = {"plugin", "enabled", "inflation_radius", "cost_scaling_factor",
                  "inflate_unknown"}
NAV2_CONTAINER = {"plugin", "enabled", "combination_method", "plugins"}
NAV2_KEEPOUT = {"plugin", "enabled", "filter_info_topic"}
PLUGIN_TYPES = {"nav2_costmap_2d::ObstacleLayer", "nav2_costmap_2d::InflationLayer",
                "nav2_costmap_2d::PluginContainerLayer", "nav2_costmap_2d::KeepoutFilter"}
ZONE = [[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]]


def _check_layer(name, layer):
    kind = layer["plugin"]
    assert kind in PLUGIN_TYPES, (name, kind)
    if kind.endswith("PluginContainerLayer"):
        assert set(layer) - set(layer["plugins"]) <= NAV2_CONTAINER, name
        for sub in layer["plugins"]:
            _check_layer(sub, layer[sub])
    elif kind.endswith("ObstacleLayer"):
        sources = layer["observation_sources"].split()
        assert set(layer) - set(sources) <= NAV2_OBSTACLE, name
        for s in sources:
            assert set(layer[s]) <= NAV2_SOURCE, (name, s)
    elif kind.endswith("InflationLayer"):
        assert set(layer) <= NAV2_INFLATION, name
    else:
        assert set(layer) <= NAV2_KEEPOUT, name


def test_nav2_file_uses_nav2_names_and_one_container_per_class(tmp_path):
    params = apply_overrides(CostmapParams(), [
        "human.inflation_radius=2.5", "inscribed_radius=0.25", "obstacle_max_range=4",
        "plugins=obstacle,inflation,social,keepout,unknown", f"keepout.polygons=[{ZONE}]"])
    paths = write_nav2_params(tmp_path / "nav2.yaml", params, resolution=0.1,
                              rolling=(8.0, 6.0))
    data = yaml.safe_load(paths["nav2_params"].read_text())
    sem = data["semantic_costmap"]["semantic_costmap"]["ros__parameters"]
    cls = data["classic_costmap"]["classic_costmap"]["ros__parameters"]
    for node in (sem, cls):
        assert set(node) - set(node["plugins"]) - set(node.get("filters", [])) <= NAV2_COSTMAP
        for name in [*node["plugins"], *node.get("filters", [])]:
            _check_layer(name, node[name])
    assert sem["plugins"] == [f"semantic_{c}" for c in params.classes]
    human = sem["semantic_human"]
    assert human["plugin"] == "nav2_costmap_2d::PluginContainerLayer"
    assert human["human_inflation"]["inflation_radius"] == 2.5
    assert human["human_obstacles"]["depth"]["topic"] == "/riskmap/human/points"
    assert human["human_obstacles"]["depth"]["obstacle_max_range"] == 4.0
    assert sem["robot_radius"] == 0.25 and sem["rolling_window"] is True
    assert (sem["width"], sem["height"], sem["resolution"]) == (8, 6, 0.1)
    assert cls["inflation_layer"]["inflation_radius"] == params.classic.inflation_radius
    assert sem["filters"] == ["keepout_filter"]
    # the keep-out mask: 100 in the zone, 0 around it, where map_server reads it
    occ, grid = read_map_server(paths["keepout_mask"])
    assert occ.max() == 100 and (occ == 100).sum() == 10 * 10
    assert data["keepout_mask_server"]["keepout_mask_server"]["ros__parameters"][
        "yaml_filename"] == paths["keepout_mask"].name


def test_nav2_file_reads_back_into_the_same_margins(tmp_path):
    params = apply_overrides(CostmapParams(), [
        "static.inflation_radius=0.7", "dynamic.cost_scaling_factor=4",
        "classic.inflation_radius=1.2",
        "min_height=0.1", "raytrace_max_range=5", "track_unknown=false"])
    path = write_nav2_params(tmp_path / "nav2.yaml", params)["nav2_params"]
    back = load_params(path)
    for name, inf in params.classes.items():
        assert back.classes[name].inflation_radius == inf.inflation_radius
        assert back.classes[name].cost_scaling_factor == inf.cost_scaling_factor
    assert back.classic.inflation_radius == 1.2
    assert (back.min_height, back.raytrace_max_range, back.track_unknown) == (0.1, 5.0, False)
    assert back.inscribed_radius == params.inscribed_radius
    with pytest.raises(CostmapParamError, match="semantic_costmap"):
        nav2_to_dict({"local_costmap": {"local_costmap": {"ros__parameters": {}}}})


def test_cli_writes_the_nav2_file_alone_and_refuses_a_bad_name(tmp_path):
    out = tmp_path / "nav2" / "costmap.yaml"
    res = run_tool(COSTMAP, "--nav2-params", out, "--set", "human.inflation_radius=3")
    assert res.returncode == 0, res.stderr
    sem = yaml.safe_load(out.read_text())["semantic_costmap"]["semantic_costmap"]
    assert sem["ros__parameters"]["semantic_human"]["human_inflation"]["inflation_radius"] == 3
    res = run_tool(COSTMAP, "--nav2-params", tmp_path / "x.txt")
    assert res.returncode == 2 and ".yaml" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "x.txt").exists()
    # and --params reads the Nav2 file back
    back = load_params(out)
    assert back.classes["human"].inflation_radius == 3.0
    assert np.isclose(back.classes["static"].inflation_radius, 0.5)


@pytest.mark.parametrize("args, words", [
    (["--nav2-params", "{t}/a_file/nav2.yaml"], ["a_file"]),
    (["--nav2-params", "{t}/n.yaml", "--set", "plugins=obstacle,speed"], ["speed", "valid:"]),
    (["--nav2-params", "{t}/n.yaml", "--set", "plugins=obstacle,keepout"],
     ["keepout", "polygons"]),
    (["--sequence", "{t}", "--ground-truth", "--out", "{t}/o", "--strip", "{t}/s.png",
      "--strip-count", "0"], ["--strip-count"]),
    (["--ground-truth", "{t}", "--stem", "x", "--out", "{t}/o", "--strip", "{t}/s.png"],
     ["--strip", "--sequence"]),
])
def test_new_costmap_options_refuse_nonsense(tmp_path, args, words):
    """One error line, exit 2, no traceback and nothing written, for --nav2-params, the
    plugins list and --strip given nonsense."""
    (tmp_path / "a_file").write_text("not a folder\n")
    before = sorted(p.name for p in tmp_path.rglob("*"))
    res = run_tool(COSTMAP, *[a.format(t=tmp_path) for a in args])
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    err = [line for line in res.stderr.splitlines() if "error:" in line]
    assert len(err) == 1 and all(w in err[0] for w in words), res.stderr
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


# ---------------------------------------------------------------------------- Nav2's types
# The type each parameter has where Nav2 declares it (ros-navigation/navigation2, branch
# jazzy; the costmap node's, obstacle and inflation layers' are the same on the humble and
# kilted branches; humble has no container layer): rclcpp refuses
# a value of another type than the declared one (an int for a double and the reverse), so a
# file Nav2 loads must match. "string[]": a string array. Quoted from the declare_parameter /
# declareParameter calls of each file.
ROS = "nav2_costmap_2d/src/costmap_2d_ros.cpp"
PLUGIN = "nav2_util/include/nav2_util/node_utils.hpp (get_plugin_type_param)"
OBSTACLE = "nav2_costmap_2d/plugins/obstacle_layer.cpp"
INFLATION = "nav2_costmap_2d/plugins/inflation_layer.cpp"
CONTAINER = "nav2_costmap_2d/plugins/plugin_container_layer.cpp"
FILTER = "nav2_costmap_2d/plugins/costmap_filters/costmap_filter.cpp"
MAP_SERVER = "nav2_map_server/src/map_server/map_server.cpp"
INFO_SERVER = "nav2_map_server/src/costmap_filter_info/costmap_filter_info_server.cpp"
NAV2_TYPES = {
    "costmap": {"global_frame": ("string", ROS), "robot_base_frame": ("string", ROS),
                "robot_radius": ("double", ROS), "resolution": ("double", ROS),
                "track_unknown_space": ("bool", ROS), "rolling_window": ("bool", ROS),
                "width": ("int", ROS), "height": ("int", ROS), "origin_x": ("double", ROS),
                "origin_y": ("double", ROS), "plugins": ("string[]", ROS),
                "filters": ("string[]", ROS)},
    "nav2_costmap_2d::ObstacleLayer": {
        "plugin": ("string", PLUGIN), "enabled": ("bool", OBSTACLE),
        "observation_sources": ("string", OBSTACLE),
        "min_obstacle_height": ("double", OBSTACLE),
        "max_obstacle_height": ("double", OBSTACLE), "combination_method": ("int", OBSTACLE)},
    "observation source": {
        "topic": ("string", OBSTACLE), "sensor_frame": ("string", OBSTACLE),
        "data_type": ("string", OBSTACLE), "marking": ("bool", OBSTACLE),
        "clearing": ("bool", OBSTACLE), "min_obstacle_height": ("double", OBSTACLE),
        "max_obstacle_height": ("double", OBSTACLE),
        "obstacle_max_range": ("double", OBSTACLE), "raytrace_max_range": ("double", OBSTACLE)},
    "nav2_costmap_2d::InflationLayer": {
        "plugin": ("string", PLUGIN), "enabled": ("bool", INFLATION),
        "inflation_radius": ("double", INFLATION), "cost_scaling_factor": ("double", INFLATION),
        "inflate_unknown": ("bool", INFLATION)},
    "nav2_costmap_2d::PluginContainerLayer": {
        "plugin": ("string", PLUGIN), "enabled": ("bool", CONTAINER),
        "plugins": ("string[]", CONTAINER), "combination_method": ("int", CONTAINER)},
    "nav2_costmap_2d::KeepoutFilter": {
        "plugin": ("string", PLUGIN), "enabled": ("bool", FILTER),
        "filter_info_topic": ("string", FILTER)},
    "keepout_mask_server": {"yaml_filename": ("string", MAP_SERVER),
                            "topic_name": ("string", MAP_SERVER)},
    "costmap_filter_info_server": {
        "type": ("int", INFO_SERVER), "filter_info_topic": ("string", INFO_SERVER),
        "mask_topic": ("string", INFO_SERVER), "base": ("double", INFO_SERVER),
        "multiplier": ("double", INFO_SERVER)},
    # the project's own node (no Nav2 process runs it): one string
    "riskmap_costmap": {"params_yaml": ("string", "riskmap/costmap/params.py")},
}


def _is(value, kind: str) -> bool:
    """Whether a YAML value loads as a ROS 2 parameter of ``kind`` (bool is no int)."""
    if kind == "string[]":
        return isinstance(value, list) and all(isinstance(v, str) for v in value)
    return {"string": isinstance(value, str), "bool": isinstance(value, bool),
            "int": isinstance(value, int) and not isinstance(value, bool),
            "double": isinstance(value, float)}[kind]


def _typed(scope: str, entry: dict, where: str, children=()):
    """(where, name, value, declared kind) of every parameter of ``entry``; ``children``:
    the names that hold nested entries (layers, observation sources), walked by their own
    scope."""
    for name, value in entry.items():
        if name in children:
            continue
        assert name in NAV2_TYPES[scope], f"{where}.{name}: Nav2 declares no such parameter"
        yield f"{where}.{name}", value, NAV2_TYPES[scope][name]


def _all_params(data: dict):
    for node_name, node in data.items():
        entry = node[node_name]["ros__parameters"]
        if node_name not in ("semantic_costmap", "classic_costmap"):
            yield from _typed(node_name, entry, node_name)
            continue
        layers = [*entry["plugins"], *entry.get("filters", [])]
        yield from _typed("costmap", entry, node_name, layers)
        todo = [(f"{node_name}.{n}", entry[n]) for n in layers]
        while todo:
            where, layer = todo.pop()
            kind = layer["plugin"]
            if kind.endswith("PluginContainerLayer"):
                yield from _typed(kind, layer, where, layer["plugins"])
                todo += [(f"{where}.{n}", layer[n]) for n in layer["plugins"]]
            elif kind.endswith("ObstacleLayer"):
                sources = layer["observation_sources"].split()
                yield from _typed(kind, layer, where, sources)
                for src in sources:
                    yield from _typed("observation source", layer[src], f"{where}.{src}")
            else:
                yield from _typed(kind, layer, where)


@pytest.mark.parametrize("rolling, grid, size, origin", [
    ((8.5, 6.0), None, (9, 6), None),  # a rolling window, rounded up to whole metres
    (None, GridSpec(137, 80, 0.1, -2.5, 1.25), (14, 8), (-2.5, 1.25)),  # a drive's map
    (None, None, (10, 10), (0.0, 0.0)),  # nothing given: the default map from Nav2's origin
])
def test_every_written_parameter_has_the_type_nav2_declares(tmp_path, rolling, grid, size,
                                                             origin):
    """Every parameter of the file (nodes, containers, their layers, observation sources,
    filter and mask servers) checked against NAV2_TYPES, also where the user gave ints for
    doubles; width/height int metres, a static map's origin."""
    params = apply_overrides(CostmapParams(), [
        "inscribed_radius=1", "obstacle_max_range=4", "raytrace_max_range=5",
        "dynamic.cost_scaling_factor=4", "human.inflation_radius=3", "min_height=0",
        "classic.inflation_radius=1", "plugins=obstacle,inflation,social,keepout,unknown",
        f"keepout.polygons=[{ZONE}]"])
    path = write_nav2_params(tmp_path / "nav2.yaml", params, resolution=0.1, rolling=rolling,
                             grid=grid)["nav2_params"]
    data = yaml.safe_load(path.read_text())
    checked = list(_all_params(data))
    assert len(checked) > 60  # every node and layer walked
    bad = [f"{w} = {v!r}: Nav2 declares {k} ({src})" for w, v, (k, src) in checked
           if not _is(v, k)]
    assert not bad, "\n".join(bad)
    for node in ("semantic_costmap", "classic_costmap"):
        ros = data[node][node]["ros__parameters"]
        assert (ros["width"], ros["height"]) == size
        assert ros["rolling_window"] is (rolling is not None)
        assert (None if rolling else (ros["origin_x"], ros["origin_y"])) == origin
        assert "origin_x" not in ros if rolling else True
    assert load_params(path) == params  # the round trip still holds


def test_cli_nav2_file_of_a_static_map_has_its_size_and_origin(tmp_path):
    out = tmp_path / "nav2.yaml"
    res = run_tool(COSTMAP, "--nav2-params", out, "--size", "7.5", "4", "--origin", "-1",
                   "2.5")
    assert res.returncode == 0, res.stderr
    ros = yaml.safe_load(out.read_text())["semantic_costmap"]["semantic_costmap"][
        "ros__parameters"]
    assert (ros["width"], ros["height"], ros["origin_x"], ros["origin_y"]) == (8, 4, -1.0, 2.5)
    assert ros["rolling_window"] is False
    res = run_tool(COSTMAP, "--nav2-params", out, "--rolling", "--size", "6", "6")
    assert res.returncode == 0, res.stderr
    ros = yaml.safe_load(out.read_text())["semantic_costmap"]["semantic_costmap"][
        "ros__parameters"]
    assert (ros["width"], ros["height"], ros["rolling_window"]) == (6, 6, True)
    assert "origin_x" not in ros
