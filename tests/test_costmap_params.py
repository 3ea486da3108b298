"""The parameters' one front door: a file parsed once, ``--set`` applied to the parsed mapping,
one build; a Nav2 file written by ``--nav2-params`` reads back into the same parameters and
the same costmaps, keep-out zones and social costs included."""

import dataclasses

import numpy as np
import pytest
import yaml

from riskmap.costmap import params as params_module
from riskmap.costmap.fusion import FusedCostmap
from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.io.nav2 import left_out, write_nav2_params
from riskmap.costmap.layers.obstacle import ObstacleGrid
from riskmap.costmap.master import classic_costmap, semantic_costmap
from riskmap.costmap.params import (
    CostmapParamError,
    CostmapParams,
    load_params,
    merge_overrides,
)
from riskmap.costmap.types import Human

GRID = GridSpec(160, 120, 0.05, -4.0, -3.0)  # 8 m x 6 m around the world origin
ZONE = [[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]]
# Every kind of setting: a class margin, a keep-out radius, a persistence, the classic margin,
# the band, social costs, the label method, and a keep-out zone (a layer's own section).
SETTINGS = {
    "inscribed_radius": 0.25,
    "classes": {"human": {"inflation_radius": 2.5, "keepout_radius": 0.8,
                          "persistence_s": 1.5},
                "static": {"inflation_radius": 0.4, "cost_scaling_factor": 6.0}},
    "classic": {"inflation_radius": 1.2},
    "min_height": 0.1,
    "social": {"amplitude": 150.0, "velocity_factor": 2.0, "track_label_radius": 0.5},
    "labels": {"method": "dilated", "dilate_px": 2},
    "plugins": ["obstacle", "inflation", "social", "keepout", "unknown"],
    "keepout": {"polygons": [ZONE], "inflation_radius": 0.3},
}


def _obstacles(grid: GridSpec) -> ObstacleGrid:
    """A rack row (static), a pallet (dynamic), a person and an unlabelled box."""
    rack = np.column_stack([np.linspace(-3.0, 0.0, 61), np.full(61, -2.0)])
    pallet = np.array([[2.5, -1.0], [2.55, -1.0]])
    person = np.array([[-1.0, 1.5]])
    box = np.array([[3.0, 2.0]])
    every = np.concatenate([rack, pallet, person, box])
    return ObstacleGrid.from_points(grid, every, [("static", rack), ("dynamic", pallet),
                                                  ("human", person)])


def _maps(params: CostmapParams):
    obstacles = _obstacles(GRID)
    humans = [Human(-1.0, 1.5, 0.8, 0.0)]
    unknown = np.zeros(GRID.shape, bool)
    unknown[:, :10] = True
    return (semantic_costmap(obstacles, params, humans, unknown),
            classic_costmap(obstacles, params, unknown))


def test_a_file_is_parsed_once_and_built_once_with_its_overrides(tmp_path, monkeypatch):
    path = tmp_path / "costmap.yaml"
    path.write_text(yaml.safe_dump(SETTINGS))
    parses, builds = [], []
    safe_load = yaml.safe_load
    post_init = CostmapParams.__post_init__
    text = path.read_text()
    monkeypatch.setattr(params_module.yaml, "safe_load",
                        lambda t: parses.append(t == text) or safe_load(t))
    monkeypatch.setattr(CostmapParams, "__post_init__",
                        lambda self: builds.append(1) or post_init(self))
    params = load_params(path, ["human.inflation_radius=3.0", "keepout.inflation_radius=0.5"])
    assert (sum(parses), len(builds)) == (1, 1)  # the file once (and the YAML override value)
    # the override wins over the file, the rest of the file stays
    assert params.classes["human"].inflation_radius == 3.0
    assert params.classes["human"].keepout_radius == 0.8
    assert params.section("keepout").inflation_radius == 0.5
    assert params.section("keepout").polygons == (tuple(map(tuple, ZONE)),)


def test_inflation_radius_from_the_yaml_reaches_the_cells(tmp_path):
    """The walk of one parameter: YAML -> --set -> CostmapParams -> the person's layer."""
    path = tmp_path / "costmap.yaml"
    path.write_text(yaml.safe_dump({"classes": {"human": {"inflation_radius": 1.5}},
                                    "plugins": ["obstacle", "inflation", "unknown"]}))
    grid = GridSpec(200, 40, 0.05, 0.0, 0.0)
    person = np.array([[1.025, 1.025]])  # the centre of cell (20, 20)
    obstacles = ObstacleGrid.from_points(grid, person, [("human", person)])
    for overrides, radius in (([], 1.5), (["human.inflation_radius=2.5"], 2.5)):
        costs = semantic_costmap(obstacles, load_params(path, overrides))
        row = costs[20, 20:]
        reach = np.flatnonzero(row > 0).max() * grid.resolution  # metres from the person
        assert reach == pytest.approx(radius, abs=1e-9)


def test_nav2_file_reads_back_into_the_same_parameters_and_costmaps(tmp_path):
    params = params_module.build_params(merge_overrides(SETTINGS, []), "settings")
    paths = write_nav2_params(tmp_path / "nav2.yaml", params, rolling=(8.0, 6.0))
    back = load_params(paths["nav2_params"])
    assert back == params
    for a, b in zip(_maps(params), _maps(back)):
        assert np.array_equal(a, b)
    # the fused map too (keep-out zone and people through the tracker)
    fused = []
    for p in (params, back):
        f = FusedCostmap(p, GRID)
        f.update({"human": [[-1.0, 1.5]], "static": [[0.0, -2.0]]}, (0.0, 0.0),
                 [[3.0, 0.0], [0.0, 2.9]], 0.0, humans=[(-1.0, 1.5)])
        f.update({"human": [[-0.9, 1.5]]}, (0.0, 0.0), [[3.0, 0.0]], 0.1, humans=[(-0.9, 1.5)])
        fused.append((f.semantic.copy(), f.classic.copy()))
    assert all(np.array_equal(a, b) for a, b in zip(*fused))
    assert (fused[0][0] == 254).any() and (fused[0][0] > 0).sum() > (fused[0][1] > 0).sum()


def test_a_nav2_edit_of_a_margin_wins_over_the_kept_project_settings(tmp_path):
    params = params_module.build_params(merge_overrides(SETTINGS, []), "settings")
    path = write_nav2_params(tmp_path / "nav2.yaml", params)["nav2_params"]
    data = yaml.safe_load(path.read_text())
    sem = data["semantic_costmap"]["semantic_costmap"]["ros__parameters"]
    sem["semantic_human"]["human_inflation"]["inflation_radius"] = 3.5
    path.write_text(yaml.safe_dump(data))
    back = load_params(path)
    assert back.classes["human"].inflation_radius == 3.5
    assert back == dataclasses.replace(params, classes={
        **params.classes, "human": dataclasses.replace(params.classes["human"],
                                                       inflation_radius=3.5)})


def test_the_nav2_file_lists_what_nav2_cannot_express():
    params = params_module.build_params(merge_overrides(SETTINGS, []), "settings")
    lines = " ".join(left_out(params))
    for words in ("proxemic", "keepout_radius", "persistence", "inflate filters"):
        assert words in lines, lines


@pytest.mark.parametrize("override, words", [
    ("human.inflation_radius=wide", ["human.inflation_radius", "float", "wide"]),
    ("track_unknown=maybe", ["track_unknown", "true or false"]),
    ("social.amplitude=nan", ["social.amplitude", "NaN"]),
    ("labels.dilate_px=2.5", ["labels.dilate_px", "expected int", "2.5"]),
    ("classic.radius=1", ["unknown key 'radius'", "inflation_radius"]),
    ("min_height.x=1", ["min_height takes no sub-key"]),
    ("no_equals", ["KEY=VALUE"]),
])
def test_bad_overrides_name_the_key(override, words):
    with pytest.raises(CostmapParamError) as e:
        load_params(None, [override])
    assert all(w in str(e.value) for w in words), str(e.value)


@pytest.mark.parametrize("text, words", [
    ("classes: [human]\n", ["classes must be a mapping"]),
    ("min_height: [0.1]\n", ["min_height", "expected float", "list"]),
    ("plugins: [obstacle, keepout]\nkeepout: 3\n", ["keepout", "expected a mapping"]),
    ("- 1\n- 2\n", ["mapping of parameters"]),
    ("classic: {inflation_radius: {a: 1}}\n", ["classic.inflation_radius", "dict"]),
])
def test_bad_files_name_the_file_and_the_key(tmp_path, text, words):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(CostmapParamError) as e:
        load_params(path)
    assert str(path) in str(e.value) and all(w in str(e.value) for w in words), str(e.value)
