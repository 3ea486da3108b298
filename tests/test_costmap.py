"""Costmap costs, inflation vs the scipy reference, social cost, tracker, map files."""

import math

import numpy as np
import pytest

from riskmap.costmap.costs import translate_to_occupancy
from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.inflation import inflate_layers, layer_kernel, reference_inflate_layers
from riskmap.costmap.io.map_server import read_map_server, read_pgm, write_map_server
from riskmap.costmap.layers.obstacle import ObstacleGrid
from riskmap.costmap.master import classic_costmap, semantic_costmap
from riskmap.costmap.params import CostmapParamError, CostmapParams, apply_overrides, load_params
from riskmap.costmap.tracker import HumanTracker
from riskmap.costmap.types import Human

RES = 0.05


def nav2_cost(d_m, inscribed, radius, k):
    """costmap_2d's computeCost, written out independently of the package."""
    if d_m == 0:
        return 254
    if d_m <= inscribed + 1e-9:
        return 253
    if d_m > radius + 1e-9:
        return 0
    return int(252 * math.exp(-k * (d_m - inscribed)))


def single_obstacle(params, class_name, n=121):
    grid = GridSpec(n, n, RES, 0.0, 0.0)
    obs = ObstacleGrid.empty(grid)
    mask = np.zeros(grid.shape, bool)
    mask[n // 2, n // 2] = True
    obs.add_mask(class_name, mask)
    return obs


# (dy, dx) offsets in cells: on the axes, diagonals and a 3-4-5 triangle (the radii
# themselves: test_costs_on_and_around_the_radii_follow_the_formula).
OFFSETS = [(0, 1), (0, 3), (0, 5), (0, 7), (0, 9), (0, 13), (0, 19), (0, 21), (0, 30), (0, 39),
           (0, 41), (0, 50), (3, 4), (6, 8), (12, 16), (24, 32), (7, 7), (20, 20), (30, 30)]


def exact_cost(d2_cells: int, resolution: str, inscribed: str, radius: str, k: float) -> int:
    """Cost at squared distance ``d2_cells`` (cells², centre to centre), written out here.

    The radii are compared in exact decimal arithmetic (a cell exactly on a radius is inside
    it), then costmap_2d's 254 lethal, 253 inscribed, floor(252·exp(−k·(d − r_inscribed))),
    0 beyond the inflation radius.
    """
    from fractions import Fraction

    res2 = Fraction(resolution) ** 2
    if d2_cells == 0:
        return 254
    if d2_cells * res2 > Fraction(radius) ** 2:
        return 0
    if d2_cells * res2 <= Fraction(inscribed) ** 2:
        return 253
    d = math.sqrt(d2_cells) * float(resolution)
    value = 252 * math.exp(-k * (d - float(inscribed)))
    assert abs(value - round(value)) > 1e-6, (d2_cells, value)  # floor must not be ambiguous
    return int(math.floor(value))


# (class, override of its radius or None, the inscribed radius), all in metres; the default
# radii (0.5, 1.0, 2.0 m) and the inscribed 0.3 m lie on cell centres at 0.05 m, 0.52 m not.
BOUNDARY_CASES = [("static", None, "0.3"), ("dynamic", None, "0.3"), ("human", None, "0.3"),
                  ("default", None, "0.3"), ("static", "0.52", "0.3"), ("dynamic", "0.3", "0.3"),
                  ("human", "1.0", "0.25")]


@pytest.mark.parametrize("reference", [False, True], ids=["fast", "scipy"])
@pytest.mark.parametrize("cls,radius,inscribed", BOUNDARY_CASES)
def test_costs_on_and_around_the_radii_follow_the_formula(cls, radius, inscribed, reference):
    """Every cell around one obstacle, including those exactly on the inscribed and the
    inflation radius and the nearest ones inside and outside, against :func:`exact_cost`."""
    overrides = [f"inscribed_radius={inscribed}"]
    if radius is not None:
        overrides.append(f"{cls}.inflation_radius={radius}")
    params = apply_overrides(CostmapParams(), overrides)
    inf = params.classes[cls]
    radius = radius or repr(inf.inflation_radius)
    # a class's keep-out radius (the human's 1.0 m) is its inscribed radius where larger
    inscribed = max(inscribed, repr(inf.keepout_radius), key=float)
    rc = int(math.ceil(float(radius) / RES)) + 2
    costs = semantic_costmap(single_obstacle(params, cls, n=2 * rc + 1), params,
                             reference=reference)
    c = rc
    off = np.arange(-rc, rc + 1)
    d2 = off[:, None] ** 2 + off[None, :] ** 2
    want = np.vectorize(lambda v: exact_cost(int(v), "0.05", inscribed, radius,
                                             inf.cost_scaling_factor))(d2)
    bad = np.argwhere(costs != want)
    assert len(bad) == 0, [(int(d2[y, x]), int(costs[y, x]), int(want[y, x])) for y, x in bad[:5]]
    # The boundary cells are really there: on the inscribed radius 253, on the inflation
    # radius (when it falls on a cell centre) a positive cost, the next cells out 0.
    r_in = float(inscribed) / RES
    if r_in == round(r_in):
        assert costs[c, c + round(r_in)] == 253 and costs[c + round(r_in), c] == 253
    r_out = float(radius) / RES
    if r_out == round(r_out) and float(radius) > float(inscribed):
        assert 0 < costs[c, c + round(r_out)] < 253
        assert costs[c + 1, c + round(r_out)] == 0  # sqrt(r² + 1) cells: just outside
    assert costs[c, c] == 254


def test_class_margins_order_static_dynamic_human():
    params = CostmapParams()
    at = {}
    for cls in ("static", "dynamic", "human"):
        costs = semantic_costmap(single_obstacle(params, cls), params)
        c = costs.shape[0] // 2
        at[cls] = int(costs[c, c + 16])  # 0.8 m away
    assert at["static"] < at["dynamic"] < at["human"], at


def test_classic_baseline_is_one_radius_for_every_class():
    params = apply_overrides(CostmapParams(), ["classic.inflation_radius=1.2",
                                               "classic.cost_scaling_factor=2.5"])
    n = 161
    grid = GridSpec(n, n, RES, -4.0, -4.0)
    obs = ObstacleGrid.empty(grid)
    spots = {"static": (30, 30), "dynamic": (30, 120), "human": (120, 30), "default": (120, 120)}
    for cls, (r, cc) in spots.items():
        m = np.zeros(grid.shape, bool)
        m[r, cc] = True
        obs.add_mask(cls, m)
    classic = classic_costmap(obs, params)
    for r, cc in spots.values():
        for dy, dx in OFFSETS:
            d = math.hypot(dy, dx) * RES
            if d > 1.5:
                continue
            want = nav2_cost(d, params.inscribed_radius, 1.2, 2.5)
            assert classic[r + dy, cc + dx] == want and classic[r - dx, cc - dy] == want
    semantic = semantic_costmap(obs, params)
    assert not np.array_equal(classic, semantic)


def test_fast_inflation_equals_scipy_reference_on_random_maps():
    rng = np.random.default_rng(7)
    for trial in range(25):
        h, w = (int(v) for v in rng.integers(1, 260, 2))
        res = float(rng.choice([0.02, 0.05, 0.1]))
        inscribed = float(rng.uniform(0.0, 0.4))
        layers = [(b, float(rng.uniform(0.0, 2.0)), float(rng.uniform(0.0, 10.0)))
                  for b in range(int(rng.integers(1, 5)))]
        bits = np.zeros((h, w), np.uint8)
        for b, _, _ in layers:
            dens = rng.choice([0.0, 0.0005, 0.005, 0.05, 0.5])
            bits[rng.random((h, w)) < dens] |= np.uint8(1 << b)
        if trial % 5 == 0 and h > 20 and w > 20:
            bits[h // 2, :] |= 1  # a wall across
            bits[:, w // 3] |= 2
        kernels = [layer_kernel(b, inscribed, r, k, res) for b, r, k in layers]
        fast = inflate_layers(bits, kernels)
        ref = reference_inflate_layers(bits, layers, inscribed, res)
        assert np.array_equal(fast, ref), (trial, h, w, res, layers)


def test_large_radius_in_cells_equals_reference():
    # 1.5 m at 1 cm is 150 cells: squared distances leave int16, the int32 path runs.
    rng = np.random.default_rng(11)
    bits = (rng.random((520, 410)) < 0.00002).astype(np.uint8)
    bits[400, 50:300] = 1
    layers = [(0, 1.5, 2.0)]
    fast = inflate_layers(bits, [layer_kernel(0, 0.3, 1.5, 2.0, 0.01)])
    assert np.array_equal(fast, reference_inflate_layers(bits, layers, 0.3, 0.01))
    assert 0 < (fast == 0).sum() < fast.size


def test_semantic_equals_reference_with_humans_and_unknown():
    rng = np.random.default_rng(3)
    params = CostmapParams()
    grid = GridSpec(300, 240, RES, -2.0, -3.0)
    obs = ObstacleGrid.empty(grid)
    for cls in ("static", "dynamic", "human", "default"):
        obs.add_mask(cls, rng.random(grid.shape) < 0.002)
    unknown = np.zeros(grid.shape, bool)
    unknown[:, :60] = True
    humans = [Human(3.0, 2.0, 1.0, 0.5), Human(6.0, 5.0, heading=2.0), Human(9.0, 1.0)]
    fast = semantic_costmap(obs, params, humans, unknown)
    ref = semantic_costmap(obs, params, humans, unknown, reference=True)
    assert np.array_equal(fast, ref)
    assert np.array_equal(classic_costmap(obs, params, unknown),
                          classic_costmap(obs, params, unknown, reference=True))


def test_unknown_cells_stay_unknown_unless_inscribed_or_lethal():
    params = CostmapParams()
    n = 101
    grid = GridSpec(n, n, RES, 0.0, 0.0)
    obs = ObstacleGrid.empty(grid)
    m = np.zeros(grid.shape, bool)
    m[50, 50] = True
    obs.add_mask("dynamic", m)
    unknown = np.zeros(grid.shape, bool)
    unknown[:, 45:] = True  # right half unknown, obstacle included
    costs = semantic_costmap(obs, params, (), unknown)
    assert costs[50, 50] == 254
    assert costs[50, 53] == 253  # 0.15 m: inscribed wins over unknown
    assert costs[50, 60] == 255  # 0.5 m: would be 75, stays unknown
    assert np.all(costs[:, 90:] == 255)
    free = semantic_costmap(obs, params)
    assert free[50, 60] == nav2_cost(0.5, 0.3, 1.0, 3.0) > 0
    assert costs[50, 40] == free[50, 40] > 0  # known side unchanged
    assert costs[0, 0] == 0


def test_walking_human_costs_more_ahead_than_behind():
    # the proxemic shape alone: the default keep-out radius (1.0 m) would make the first
    # metre 253 on every side, and the human margin's cost (to 2.0 m) is checked below
    params = apply_overrides(CostmapParams(), ["human.keepout_radius=0"])
    n = 201
    grid = GridSpec(n, n, RES, -5.0, -5.0)
    obs = ObstacleGrid.empty(grid)
    m = np.zeros(grid.shape, bool)
    m[100, 100] = True  # the person's legs at the world origin (cell centre 0.025, 0.025)
    obs.add_mask("human", m)
    walker = Human(0.025, 0.025, vx=1.2, vy=0.0)
    costs = semantic_costmap(obs, params, [walker])
    still = semantic_costmap(obs, params, [Human(0.025, 0.025)])
    for d in (15, 20, 30, 40, 50):
        ahead, behind = int(costs[100, 100 + d]), int(costs[100, 100 - d])
        assert ahead > behind, (d, ahead, behind)
        assert costs[100 + d, 100] == costs[100 - d, 100]  # symmetric sideways
    assert np.array_equal(still[100], still[100, ::-1])  # no motion: no asymmetry
    # Heading along +y (given as heading only) turns the stretch.
    north = semantic_costmap(obs, params, [Human(0.025, 0.025, heading=math.pi / 2)])
    assert north[130, 100] > north[70, 100]
    # with the defaults the first metre is 253 all round, and beyond the human margin (2 m)
    # the proxemic cost still reaches farther ahead than behind
    costs = semantic_costmap(obs, CostmapParams(), [walker])
    assert (costs[100, 80:121] == 253).sum() == 40 and costs[100, 100] == 254
    for d in (44, 48):
        assert int(costs[100, 100 + d]) > int(costs[100, 100 - d]) == 0, d


def test_tracker_estimates_velocity_and_keeps_ids():
    tr = HumanTracker(max_distance=1.0)
    first = tr.update(0.0, [(0.0, 0.0), (5.0, 5.0)])
    assert all(h.vx is None for h in first)
    second = tr.update(0.5, [(5.0, 4.5), (0.5, 0.0)])
    assert second[1].track_id == first[0].track_id and second[0].track_id == first[1].track_id
    assert second[1].vx == pytest.approx(1.0) and second[1].vy == pytest.approx(0.0)
    assert second[0].vy == pytest.approx(-1.0)
    third = tr.update(1.0, [(1.0, 0.0), (20.0, 20.0)])
    assert third[0].vx == pytest.approx(1.0)
    assert third[1].vx is None and third[1].track_id not in (first[0].track_id,
                                                               first[1].track_id)


def test_occupancy_translation_is_nav2s():
    occ = translate_to_occupancy(np.array([0, 1, 128, 252, 253, 254, 255], np.uint8))
    assert occ.dtype == np.int8
    assert occ.tolist() == [0, 1, 1 + 97 * 127 // 251, 98, 99, 100, -1]


def test_pgm_yaml_reads_back_to_the_same_grid(tmp_path):
    rng = np.random.default_rng(0)
    grid = GridSpec(37, 23, 0.05, -1.25, 3.5)
    costs = rng.integers(0, 256, grid.shape).astype(np.uint8)
    occ = translate_to_occupancy(costs)
    yaml_path = write_map_server(tmp_path / "map.yaml", occ, grid)
    text = yaml_path.read_text()
    for key in ("image: map.pgm", "resolution:", "origin: [-1.25, 3.5, 0.0]", "negate: 0",
                "occupied_thresh:", "free_thresh:", "mode: raw"):
        assert key in text
    back, grid2 = read_map_server(yaml_path)
    assert np.array_equal(back, occ) and grid2 == grid
    pix = read_pgm(tmp_path / "map.pgm")
    assert pix.shape == (23, 37)
    # map_server's image: the top row is the highest y (the grid's last row).
    want_top = np.where(occ[-1] < 0, 255, occ[-1]).astype(np.uint8)
    assert np.array_equal(pix[0], want_top)
    assert not list(tmp_path.glob(".*tmp*"))


def test_params_yaml_overrides_and_unknown_class_errors(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("inscribed_radius: 0.2\nclasses:\n  human: {inflation_radius: 2.5}\n"
                 "social: {velocity_factor: 2.0}\n")
    p = load_params(f)
    assert p.inscribed_radius == 0.2 and p.classes["human"].inflation_radius == 2.5
    assert p.classes["human"].cost_scaling_factor == CostmapParams().classes["human"].\
        cost_scaling_factor
    assert p.social.velocity_factor == 2.0
    p2 = apply_overrides(p, ["static.inflation_radius=0.4", "track_unknown=false"])
    assert p2.classes["static"].inflation_radius == 0.4 and p2.track_unknown is False
    with pytest.raises(CostmapParamError, match=r"unknown class name 'forklift'.*static.*"
                                                r"dynamic.*human.*default"):
        apply_overrides(p, ["forklift.inflation_radius=1"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("classes:\n  robots: {inflation_radius: 1.0}\n")
    with pytest.raises(CostmapParamError, match="unknown class name 'robots'.*valid: static"):
        load_params(bad)
    with pytest.raises(CostmapParamError, match="unknown class name"):
        ObstacleGrid.empty(GridSpec(4, 4, 0.1, 0, 0)).add_mask("wall", np.ones((4, 4), bool))
    with pytest.raises(CostmapParamError, match="not found"):
        load_params(tmp_path / "missing.yaml")
