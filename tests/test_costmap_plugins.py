"""A layer from outside the project, in one file, run through the YAML ``plugins:`` list with no
edit to the package: its own parameter section, its order rule, the single-frame and the fused
map, the Nav2 file's round trip."""

import textwrap

import numpy as np
import pytest
import yaml

from riskmap.costmap.fusion import FusedCostmap
from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.io.nav2 import left_out, write_nav2_params
from riskmap.costmap.layers.obstacle import ObstacleGrid
from riskmap.costmap.master import classic_costmap, semantic_costmap
from riskmap.costmap.params import CostmapParamError, load_params

GRID = GridSpec(100, 80, 0.05, 0.0, 0.0)  # 5 m x 4 m

# A speed-limit strip: a fixed cost in the cells between two x (world m), like a painted
# crossing the robot should avoid unless it must.
STRIP_LAYER = '''
from dataclasses import dataclass

import numpy as np

from riskmap.costmap.layers.base import Layer, max_into


@dataclass(frozen=True)
class StripParams:
    x0: float = 0.0
    x1: float = 0.5
    cost: int = 100


class StripLayer(Layer):
    Params = StripParams

    def __init__(self, grid, strip):
        self.grid, self.strip = grid, strip
        xs, _ = grid.cell_centres()
        self.costs = np.zeros(grid.shape, np.uint8)
        self.costs[:, (xs >= strip.x0) & (xs < strip.x1)] = strip.cost
        self._reported = False

    @classmethod
    def from_build(cls, build):
        return cls(build.grid, build.section)

    def update_bounds(self, update):
        if self._reported:
            return []
        self._reported = True
        return [(0, self.grid.height, 0, self.grid.width)]

    def update_costs(self, master, box):
        max_into(master, self.costs, box)
'''


@pytest.fixture
def strip_module(tmp_path, monkeypatch):
    (tmp_path / "strip_layer.py").write_text(textwrap.dedent(STRIP_LAYER))
    monkeypatch.syspath_prepend(str(tmp_path))
    return "strip_layer:StripLayer"


def _params_file(tmp_path, section: dict, plugins=("obstacle", "inflation", "strip", "unknown")):
    path = tmp_path / "costmap.yaml"
    path.write_text(yaml.safe_dump({"plugins": list(plugins), "strip": section}))
    return path


def test_a_layer_outside_the_package_runs_through_the_plugins_list(tmp_path, strip_module):
    path = _params_file(tmp_path, {"plugin": strip_module, "x0": 2.0, "x1": 2.5, "cost": 77})
    params = load_params(path)
    assert params.plugins == ("obstacle", "inflation", "strip", "unknown")
    assert params.section("strip").cost == 77 and params.plugin_paths == {"strip": strip_module}
    xs, _ = GRID.cell_centres()
    inside = (xs >= 2.0) & (xs < 2.5)
    rack = np.array([[0.5, 3.0]])
    obstacles = ObstacleGrid.from_points(GRID, rack, [("static", rack)])
    single = semantic_costmap(obstacles, params)
    assert (single[:, inside] == 77).all() and (single[:, xs > 3.0] == 0).all()
    assert (classic_costmap(obstacles, params)[:, inside] == 0).all()  # not in its list
    fused = FusedCostmap(params, GRID)
    fused.update({"static": rack}, (0.1, 0.1), [[4.9, 3.9], [4.9, 0.1], [0.1, 3.9]], 0.0)
    seen = fused.seen
    assert (fused.semantic[seen[:, inside].any(axis=1)][:, inside] >= 77).all()
    assert np.array_equal(fused.semantic, fused.full_recompute()[0])
    # a --set override reaches the layer's own section
    params = load_params(path, ["strip.cost=90"])
    assert (semantic_costmap(obstacles, params)[:, inside] == 90).all()


def test_the_outside_layer_survives_the_nav2_round_trip(tmp_path, strip_module):
    params = load_params(_params_file(tmp_path, {"plugin": strip_module, "cost": 50}))
    paths = write_nav2_params(tmp_path / "nav2.yaml", params)
    assert load_params(paths["nav2_params"]) == params
    # Nav2 has no such layer: the file says so, and writes no Nav2 entry for it
    assert any("strip" in line for line in left_out(params))
    sem = yaml.safe_load(paths["nav2_params"].read_text())["semantic_costmap"]
    assert "strip" not in sem["semantic_costmap"]["ros__parameters"]


@pytest.mark.parametrize("section, plugins, words", [
    ({"plugin": "strip_layer:StripLayer", "cost": "high"}, None, ["strip.cost", "int", "high"]),
    ({"plugin": "strip_layer:StripLayer", "width": 1}, None, ["unknown key(s) width", "x0"]),
    ({"plugin": "strip_layer:Nothing"}, None, ["strip.plugin", "no 'Nothing'"]),
    ({"plugin": "no_such_module:X"}, None, ["cannot import", "no_such_module", "sys.path"]),
    ({"plugin": "textwrap:dedent"}, None, ["not a costmap layer class"]),
    ({"plugin": "strip_layer:StripLayer"}, ("obstacle", "inflation", "unknown", "strip"),
     ["unknown must come last"]),
])
def test_a_bad_outside_layer_is_an_error_that_names_it(tmp_path, strip_module, section, plugins,
                                                       words):
    path = _params_file(tmp_path, section, plugins or ("obstacle", "inflation", "strip",
                                                       "unknown"))
    with pytest.raises(CostmapParamError) as e:
        load_params(path)
    assert all(w in str(e.value) for w in words), str(e.value)
