"""The layer interface: the plugins list (order, names, parameters), the keep-out layer as the
example of a new layer, and the fusion core's imports."""


import numpy as np
import pytest
import yaml
from inprocess import run_python
from scenes import FAST_DECAY, random_sequence

from riskmap.costmap.fusion import FusedCostmap
from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.layers.keepout import polygon_cells
from riskmap.costmap.layers.obstacle import ObstacleGrid
from riskmap.costmap.master import semantic_costmap
from riskmap.costmap.params import CostmapParamError, CostmapParams, apply_overrides, load_params
from riskmap.costmap.registry import builtin_layers
from riskmap.costmap.types import Human

GRID = GridSpec(120, 100, 0.05, 0.0, 0.0)  # 6 m x 5 m from the world origin
ZONE = [[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]]
KEEPOUT = ["plugins=obstacle,inflation,social,keepout,unknown",
           f"keepout.polygons=[{ZONE}]", "keepout.inflation_radius=0.4",
           "keepout.cost_scaling_factor=4"]


def test_default_plugins_are_the_registered_layers_in_order():
    params = CostmapParams()
    assert params.plugins == ("obstacle", "inflation", "social", "unknown")
    assert params.classic_plugins == ("obstacle", "inflation", "unknown")
    assert {"obstacle", "inflation", "social", "keepout", "unknown"} <= set(builtin_layers())
    assert [params.layer(n).order for n in params.plugins] == ["first", None, None, "last"]


@pytest.mark.parametrize("plugins, words", [
    ("obstacle,inflation,speed", ["unknown layer 'speed'", "valid:", "keepout", "plugin:"]),
    ("inflation,obstacle", ["obstacle must come first"]),
    ("obstacle,unknown,inflation", ["unknown must come last"]),
    ("obstacle,inflation,inflation", ["more than once"]),
])
def test_bad_plugin_lists_are_errors_that_name_the_fix(plugins, words):
    # checked once, when the parameters are built: no map can be made of a bad list
    with pytest.raises(CostmapParamError) as e:
        apply_overrides(CostmapParams(), [f"plugins={plugins}"])
    assert all(w in str(e.value) for w in words), str(e.value)
    with pytest.raises(CostmapParamError, match="classic_plugins: obstacle must come first"):
        load_params(None, ["classic_plugins=inflation,obstacle"])


def test_plugins_and_a_layer_section_come_from_yaml(tmp_path):
    path = tmp_path / "costmap.yaml"
    path.write_text(yaml.safe_dump({"plugins": ["obstacle", "inflation", "keepout"],
                                    "keepout": {"polygons": [ZONE]}}))
    params = load_params(path)
    assert params.plugins == ("obstacle", "inflation", "keepout")
    assert [[list(c) for c in p] for p in params.section("keepout").polygons] == [ZONE]
    # a section for a layer the list does not name is an unknown key
    path.write_text(yaml.safe_dump({"keepout": {"polygons": [ZONE]}}))
    with pytest.raises(CostmapParamError, match="unknown key.*keepout.*plugins"):
        load_params(path)


@pytest.mark.parametrize("spec, words", [
    ({}, ["polygons", "at least one zone"]),
    ({"polygons": [[[0, 0], [1, 0]]]}, ["polygons[0]", "at least 3"]),
    ({"polygons": [ZONE], "radius": 1}, ["unknown key(s) radius", "inflation_radius"]),
    ({"polygons": [ZONE], "inflation_radius": -1}, [">= 0"]),
])
def test_bad_keepout_parameters_are_errors(spec, words):
    with pytest.raises(CostmapParamError) as e:
        CostmapParams(plugins=("obstacle", "keepout"), plugin_params={"keepout": spec})
    assert all(w in str(e.value) for w in words), str(e.value)


def test_polygon_cells_are_the_cells_whose_centre_is_inside():
    inside = polygon_cells(GRID, ZONE)
    assert inside.sum() == 20 * 20  # 1 m square of 5 cm cells
    rows, cols = np.nonzero(inside)
    assert (rows.min(), rows.max(), cols.min(), cols.max()) == (20, 39, 20, 39)
    tri = polygon_cells(GRID, [[0, 0], [2, 0], [0, 2]])  # half of a 2 m square
    assert abs(tri.sum() - 40 * 40 / 2) <= 40


def test_keepout_is_lethal_inside_and_inflated_outside_on_an_empty_map():
    params = apply_overrides(CostmapParams(), KEEPOUT)
    costs = semantic_costmap(ObstacleGrid.empty(GRID), params)
    inside = polygon_cells(GRID, ZONE)
    assert (costs[inside] == 254).all()
    assert (costs[~inside] < 254).all()
    # cell centres 0.4 m from the zone's: costed; 0.45 m: free
    r = 30
    assert 0 < costs[r, 47] < 253 and costs[r, 48] == 0
    assert costs[r, 42] == 253  # within the robot's inscribed radius (0.3 m)
    without = semantic_costmap(ObstacleGrid.empty(GRID), CostmapParams())
    assert (without == 0).all()


def test_keepout_in_the_fused_map_equals_its_full_recompute_also_rolling():
    params = apply_overrides(CostmapParams(), FAST_DECAY + KEEPOUT[:1]
                             + ["keepout.polygons=[[[-2,-2],[0,-2],[0,0],[-2,0]]]",
                                "keepout.inflation_radius=0.5"])
    for rolling in (False, True):
        f = FusedCostmap(params, GridSpec(220, 180, 0.1, -11.0, -9.0), rolling=rolling)
        lethal_seen = 0
        for _ in random_sequence(f, np.random.default_rng(3), 25):
            semantic, classic = f.full_recompute()
            assert np.array_equal(semantic, f.semantic)
            assert np.array_equal(classic, f.classic)
            lethal_seen += int((polygon_cells(f.grid, [[-2, -2], [0, -2], [0, 0], [-2, 0]])
                                & (f.semantic == 254)).sum())
        assert lethal_seen > 0
        # the classic baseline knows no keep-out zones
        zone = polygon_cells(f.grid, [[-2, -2], [0, -2], [0, 0], [-2, 0]])
        assert (f.semantic[zone] == 254).all()


def test_a_map_without_the_social_layer_has_no_proxemic_costs():
    walking = [Human(3.0, 2.5, 1.0, 0.0)]
    obstacles = ObstacleGrid.empty(GRID)
    with_social = semantic_costmap(obstacles, CostmapParams(), walking)
    params = apply_overrides(CostmapParams(), ["plugins=obstacle,inflation,unknown"])
    without = semantic_costmap(obstacles, params, walking)
    assert with_social.max() > 0 and (without == 0).all()


def test_the_fusion_core_imports_no_plotting_ros_or_torch():
    code = ("import sys, riskmap.costmap.fusion, riskmap.costmap.layers; "
            "print(sorted(m for m in ('matplotlib', 'rosbags', 'torch', 'detectron2') "
            "if m in sys.modules))")
    out = run_python("-c", code, timeout=120, check=True)  # a fresh interpreter's imports
    assert out.stdout.strip() == "[]", out.stdout
