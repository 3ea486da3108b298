"""One geometry: the pinhole back-projection (every entry point the same numbers as the
formula written out in numpy), the grid's world <-> cell conversions and windows, and the one
frame preprocessing that single frames and the fusion share."""

import math

import numpy as np
import pytest

from riskmap.costmap.fusion import FusedCostmap
from riskmap.costmap.geometry import (
    Camera,
    GridSpec,
    backproject,
    observed_cells,
    points_in_band,
    ray_points,
    valid_depth,
)
from riskmap.costmap.labels import observe
from riskmap.costmap.layers.keepout import polygon_cells
from riskmap.costmap.layers.obstacle import ObstacleGrid
from riskmap.costmap.layers.social import add_proxemic_cost, proxemic_box
from riskmap.costmap.params import CostmapParams, SocialParams, apply_overrides
from riskmap.costmap.pipeline.frame import obstacles_from_detections
from riskmap.costmap.types import Detection, Human


def random_camera(rng, w=90, h=70) -> Camera:
    """A camera 0.5..2 m up somewhere, any heading, pitched down: points span the band."""
    yaw, pitch = rng.uniform(-math.pi, math.pi), rng.uniform(-0.6, 0.1)
    fwd = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw),
                    math.sin(pitch)])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([right, np.cross(fwd, right), fwd])
    T[:3, 3] = (*rng.uniform(-5, 5, 2), rng.uniform(0.5, 2.0))
    f = rng.uniform(40, 120)
    K = np.array([[f, 0, rng.uniform(0.4, 0.6) * w], [0, f * rng.uniform(0.9, 1.1),
                                                      rng.uniform(0.4, 0.6) * h], [0, 0, 1]])
    return Camera(w, h, K, T)


def random_depth(rng, shape=(70, 90)) -> np.ndarray:
    """Planar depth (m) with NaN, +-inf, 0 and negative pixels among the readings."""
    depth = rng.uniform(0.2, 8.0, shape).astype(np.float32)
    bad = rng.random(shape)
    depth[bad < 0.05] = np.nan
    depth[(bad >= 0.05) & (bad < 0.08)] = np.inf
    depth[(bad >= 0.08) & (bad < 0.09)] = -np.inf
    depth[(bad >= 0.09) & (bad < 0.11)] = 0.0
    depth[(bad >= 0.11) & (bad < 0.13)] = -1.0
    return depth


def pinhole(camera: Camera, depth: np.ndarray, pixels=None) -> np.ndarray:
    """The back-projection written out in numpy, in the kernel's order of operations."""
    sel = np.isfinite(depth) & (depth > 0)
    if pixels is not None:
        sel &= pixels
    v, u = np.nonzero(sel)
    z = depth[v, u].astype(np.float64)
    K, T = camera.K, camera.world_from_camera
    xc = (u - K[0, 2]) / K[0, 0] * z
    yc = (v - K[1, 2]) / K[1, 1] * z
    return np.stack([T[a, 0] * xc + T[a, 1] * yc + T[a, 2] * z + T[a, 3] for a in range(3)],
                    axis=1)


def picked(depth: np.ndarray, max_rays: int) -> np.ndarray:
    """Bool (H, W): at most ``max_rays`` valid pixels, evenly spread in row-major order."""
    v, u = np.nonzero(np.isfinite(depth) & (depth > 0))
    if len(v) > max_rays:
        keep = np.linspace(0, len(v) - 1, max_rays).astype(np.int64)
        v, u = v[keep], u[keep]
    sel = np.zeros(depth.shape, bool)
    sel[v, u] = True
    return sel


# ---------------------------------------------------------------------------- projection

@pytest.mark.parametrize("seed", range(6))
def test_every_projection_is_the_pinhole_formula_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    camera, depth = random_camera(rng), random_depth(rng)
    mask = rng.random(depth.shape) < 0.4
    want = pinhole(camera, depth)
    assert 0 < len(want) < depth.size  # the invalid pixels are skipped
    np.testing.assert_array_equal(backproject(camera, depth), want)
    np.testing.assert_array_equal(backproject(camera, depth, mask), pinhole(camera, depth, mask))
    np.testing.assert_array_equal(backproject(camera, depth.astype(np.float64)), want)
    for max_rays in (50, 3000, 10 ** 6):  # fewer and more than the valid pixels
        rays = pinhole(camera, depth, picked(depth, max_rays))
        np.testing.assert_array_equal(ray_points(camera, depth, max_rays), rays)
        got = ray_points(camera, depth, max_rays, 1.0)
        assert 0 < len(got) < len(rays)
        np.testing.assert_array_equal(got, rays[rays[:, 2] <= 1.0])
    params = apply_overrides(CostmapParams(), ["labels.method=mask"])
    obs = observe([Detection(mask, "dynamic")], depth, camera, params)
    np.testing.assert_array_equal(obs.obstacles,
                                  points_in_band(want, params.min_height, params.max_height))
    labelled = points_in_band(pinhole(camera, depth, mask), params.min_height,
                              params.max_height)
    assert 0 < len(labelled) < mask.sum()
    np.testing.assert_array_equal(obs.labelled[0][1], labelled)


def test_a_pixel_projects_where_the_camera_looks():
    """Not only self-consistent: the principal point at depth z lies z ahead on the axis."""
    rng = np.random.default_rng(9)
    camera = random_camera(rng, 5, 3)
    K = camera.K.copy()
    K[0, 2], K[1, 2] = 2.0, 1.0
    camera = Camera(5, 3, K, camera.world_from_camera)
    depth = np.full((3, 5), np.nan, np.float32)
    depth[1, 2] = 3.0
    depth[1, 4] = 3.0
    pts = backproject(camera, depth)
    T = camera.world_from_camera
    np.testing.assert_allclose(pts[0], T[:3, 3] + 3.0 * T[:3, 2], atol=1e-12)
    # Two pixels right of it: 2 / fx · z along the camera's x axis.
    np.testing.assert_allclose(pts[1] - pts[0], 2.0 / K[0, 0] * 3.0 * T[:3, 0], atol=1e-12)


# ---------------------------------------------------------------------------- grid

def test_world_to_cell_round_trips_through_the_cell_centres():
    grid = GridSpec.from_origin(-3.2, 1.05, 4.0, 2.5, 0.05)
    assert grid.shape == (50, 80)
    rows, cols = np.meshgrid(np.arange(grid.height), np.arange(grid.width), indexing="ij")
    x, y = grid.centre_xy(rows, cols)
    r, c = grid.world_to_cell(x, y)
    np.testing.assert_array_equal(r, rows)
    np.testing.assert_array_equal(c, cols)
    xs, ys = grid.cell_centres()
    np.testing.assert_array_equal(x[0], xs)
    np.testing.assert_array_equal(y[:, 0], ys)
    # A point just inside a cell's lower-left corner is in it; one just below is not.
    r, c = grid.world_to_cell(-3.2 + 3 * 0.05 + 1e-9, 1.05 + 7 * 0.05 + 1e-9)
    assert (int(r), int(c)) == (7, 3)
    r, c = grid.world_to_cell(-3.2 - 1e-9, 1.05)
    assert int(c) == -1 and not grid.contains(r, c)


def test_cells_of_keeps_the_points_on_the_grid_only():
    grid = GridSpec(10, 6, 0.5, 1.0, -1.0)  # x in [1, 6), y in [-1, 2)
    xy = np.array([[1.0, -1.0], [5.99, 1.99], [6.0, 0.0], [0.99, 0.0], [3.3, 2.0],
                   [3.3, 0.2], [3.4, 0.4]])
    row, col, ok = grid.cells_of(xy)
    np.testing.assert_array_equal(ok, [True, True, False, False, False, True, True])
    assert (row[1], col[1]) == (5, 9)
    np.testing.assert_array_equal(grid.flat_cells(xy), [0, 5 * 10 + 9, 2 * 10 + 4, 2 * 10 + 4])
    assert grid.cells_of(np.empty((0, 2)))[0].shape == (0,)
    assert grid.flat_cells(np.empty((0, 3))).shape == (0,)


def test_windows_are_clipped_at_the_grid_edges():
    grid = GridSpec(10, 6, 0.5, 0.0, 0.0)
    assert grid.window(1.2, 0.6, 2.6, 1.4) == (1, 3, 2, 6)  # the corners' cells included
    assert grid.window(-3.0, -3.0, 100.0, 100.0) == (0, 6, 0, 10)
    assert grid.window(-3.0, 2.2, 0.2, 9.0) == (4, 6, 0, 1)
    for box in (grid.window(5.5, 0.0, 9.0, 1.0), grid.window(-2.0, -2.0, -0.1, 1.0),
                grid.window(1.0, 3.0, 2.0, 4.0)):
        assert box[0] >= box[1] or box[2] >= box[3]  # off the grid: empty
    xs, ys = grid.cell_centres((1, 3, 2, 6))
    np.testing.assert_array_equal(xs, grid.cell_centres()[0][2:6])
    np.testing.assert_array_equal(ys, [0.75, 1.25])
    assert grid.box_extent((1, 3, 2, 6)) == (1.0, 3.0, 0.5, 1.5)
    assert grid.extent == (0.0, 5.0, 0.0, 3.0)


def test_a_proxemic_box_and_a_keepout_zone_are_grid_windows():
    grid = GridSpec(40, 30, 0.1, -2.0, -1.5)
    params = SocialParams()
    person = Human(0.33, 0.41, 1.0, 0.0)
    box = proxemic_box(grid, person, params)
    x, y = grid.centre_xy(*np.meshgrid(np.arange(30), np.arange(40), indexing="ij"))
    # The box holds every cell within the reach of the person (the Gaussian's support) ...
    costs = np.zeros(grid.shape, np.uint8)
    add_proxemic_cost(grid, person, params, costs)
    r, c = np.nonzero(costs)
    assert len(r) and box[0] <= r.min() and r.max() < box[1]
    assert box[2] <= c.min() and c.max() < box[3]
    # ... clipped where the person stands at the edge, None off the grid.
    edge = proxemic_box(grid, Human(-1.95, 1.45, 0.0, 0.0), params)
    assert edge[0] > 0 and edge[1] == 30 and edge[2] == 0 and edge[3] < 40
    assert proxemic_box(grid, Human(50.0, 50.0, 0.0, 0.0), params) is None
    # A zone over the grid's corner: the cells whose centre is inside, clipped.
    zone = [(1.0, 0.5), (5.0, 0.5), (5.0, 5.0), (1.0, 5.0)]
    cells = polygon_cells(grid, zone)
    np.testing.assert_array_equal(cells, (x > 1.0) & (x < 5.0) & (y > 0.5) & (y < 5.0))
    assert cells[-1, -1] and cells.sum() == 10 * 10
    assert not polygon_cells(grid, [(9.0, 9.0), (10.0, 9.0), (10.0, 10.0)]).any()


# ---------------------------------------------------------------------------- one frame

def frame(rng):
    camera, depth = random_camera(rng, 120, 90), random_depth(rng, (90, 120))
    masks = [rng.random(depth.shape) < 0.2 for _ in range(3)]
    dets = [Detection(masks[0], "human"), Detection(masks[1], "static"),
            Detection(masks[2], None)]
    return camera, depth, dets


def test_single_frame_and_fusion_get_the_same_points():
    rng = np.random.default_rng(4)
    camera, depth, dets = frame(rng)
    params = CostmapParams()
    obs = observe(dets, depth, camera, params, max_rays=500)
    assert 0 < len(obs.ray_ends_xy) <= 500
    np.testing.assert_array_equal(
        obs.ray_ends_xy, ray_points(camera, depth, 500, params.max_height)[:, :2])
    assert obs.sensor_xy == tuple(camera.position[:2])
    assert observe(dets, depth, camera, params).ray_ends_xy is None
    assert len(obs.humans) == 1 and obs.humans[0].x == obs.labelled[0][1][:, 0].mean()
    # The single frame's obstacle grid is the one these points make ...
    grid = GridSpec.centred(*camera.position[:2], 12.0, 12.0, 0.1)
    single, humans = obstacles_from_detections(dets, depth, camera, grid, params)
    assert single.bits.any() and humans == obs.humans
    want = ObstacleGrid.from_points(grid, obs.obstacles[:, :2], obs.labelled)
    np.testing.assert_array_equal(single.bits, want.bits)
    # ... and the fusion's update is the one with these points and rays.
    far = apply_overrides(params, ["obstacle_max_range=50", "raytrace_max_range=50",
                                   "track_unknown=false"])
    a, b = FusedCostmap(far, grid), FusedCostmap(far, grid)
    a.update_frame(dets, depth, camera, 0.0, max_rays=500)
    obs = observe(dets, depth, camera, far, max_rays=500)
    b.update(obs.points, obs.sensor_xy, obs.ray_ends_xy, 0.0, None, obs.humans, obs.obstacles)
    np.testing.assert_array_equal(a.semantic, b.semantic)
    np.testing.assert_array_equal(a.bits, b.bits)
    assert a.bits.any()
    # Marking without range or decay: the fused map's obstacle cells are the single frame's.
    np.testing.assert_array_equal(a.classic_bits != 0, single.bits != 0)
    assert set(obs.points) == {"human", "static", None}
    np.testing.assert_array_equal(obs.points["static"], obs.labelled[1][1][:, :2])


def test_observe_checks_its_input():
    rng = np.random.default_rng(5)
    camera, depth, dets = frame(rng)
    params = CostmapParams()
    with pytest.raises(ValueError, match="no valid pixel"):
        observe(dets, np.full(depth.shape, np.nan, np.float32), camera, params)
    with pytest.raises(ValueError, match="mask is"):
        observe([Detection(np.ones((4, 4), bool), "static")], depth, camera, params)
    with pytest.raises(ValueError, match="camera file says"):
        observe([], depth[:, :-1], camera, params)
    with pytest.raises(ValueError, match="unknown class name"):
        observe([Detection(dets[0].mask, "robot")], depth, camera, params)


def test_the_single_frame_sees_the_cells_of_its_readings_and_before_them():
    """The polar 'seen' of one image: every reading's cell, and the cells between it and the
    camera, none beyond the farthest reading by more than a cell or two."""
    rng = np.random.default_rng(6)
    camera, depth = random_camera(rng, 120, 90), random_depth(rng, (90, 120))
    grid = GridSpec.centred(*camera.position[:2], 24.0, 24.0, 0.1)
    seen = observed_cells(grid, camera, depth)
    pts = backproject(camera, depth)
    assert valid_depth(depth).sum() == len(pts)
    row, col, ok = grid.cells_of(pts)
    assert ok.all() and seen[row, col].all()
    cx, cy = camera.position[:2]
    rng_m = np.hypot(pts[:, 0] - cx, pts[:, 1] - cy)
    far = rng_m.max()
    # Halfway to a far reading (whose bearing bins are about a cell wide): seen.
    mid = (pts[rng_m > 0.8 * far, :2] + (cx, cy)) / 2
    assert len(mid)
    row, col, _ = grid.cells_of(mid)
    assert seen[row, col].all()
    xs, ys = grid.cell_centres()
    d = np.hypot(xs[None, :] - cx, ys[:, None] - cy)
    assert not seen[d > far + 2 * grid.resolution].any()
    assert seen.sum() < (d <= far + grid.resolution).sum()  # a cone, not the whole disc
