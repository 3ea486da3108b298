"""tools/costmap.py --nav2-params: a Nav2 costmap_2d parameter file, read back with
yaml.safe_load, its names checked against Nav2's documentation, and read back into the
project's parameters."""

import numpy as np
import pytest
import yaml
from inprocess import run_tool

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
               "max_obstacle_height", "obstacle_max_range", "raytrace_max_range"}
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
    assert (sem["width"], sem["height"], sem["resolution"]) == (8.0, 6.0, 0.1)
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
