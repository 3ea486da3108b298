"""Geometry first, classes second: every depth point in the band is an obstacle, detections
only label cells; the lethal cells never depend on the detections (single frame and fused)."""

import numpy as np
import pytest
from scenes import LEVEL_F, LEVEL_H, LEVEL_W, forward_camera

from riskmap.costmap.fusion import FusedCostmap
from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.labels import label_pixels
from riskmap.costmap.params import CostmapParamError, CostmapParams, LabelParams, apply_overrides
from riskmap.costmap.pipeline.frame import costmap_from_frame, obstacles_from_detections
from riskmap.costmap.types import Detection

W, H, F = LEVEL_W, LEVEL_H, LEVEL_F  # forward_camera's image
CLASSES = ("static", "dynamic", "human", None)
METHODS = ("mask", "dilated", "box_depth")


def random_frame(rng):
    """Depth (m) of a floor and a wall with a few boxes before it, and random detections:
    boxes that partly cover objects, wall or floor, masks that are blobs inside them."""
    cam = forward_camera()
    v = np.arange(H)[:, None] - H / 2 + 0.5
    floor = np.where(v > 0, cam.world_from_camera[2, 3] * F / np.maximum(v, 1e-6), np.inf)
    depth = np.minimum(np.full((H, W), rng.uniform(6, 9)), floor).astype(np.float32)
    for _ in range(rng.integers(1, 5)):
        u0, v0 = rng.integers(0, W - 10), rng.integers(0, H // 2)
        u1, v1 = u0 + rng.integers(4, 30), v0 + rng.integers(4, 30)
        depth[v0:v1, u0:u1] = np.minimum(depth[v0:v1, u0:u1], rng.uniform(1.5, 5.0))
    depth[rng.random((H, W)) < 0.05] = np.nan  # holes
    dets = []
    for _ in range(rng.integers(0, 6)):
        u0, v0 = int(rng.integers(0, W - 5)), int(rng.integers(0, H - 5))
        u1, v1 = min(W, u0 + int(rng.integers(3, 40))), min(H, v0 + int(rng.integers(3, 40)))
        mask = np.zeros((H, W), bool)
        mask[v0:v1, u0:u1] = rng.random((v1 - v0, u1 - u0)) < rng.uniform(0.2, 1.0)
        dets.append(Detection(mask, CLASSES[rng.integers(0, 4)], 0.9, None,
                              (float(u0), float(v0), float(u1), float(v1))))
    return cam, depth, dets


@pytest.mark.parametrize("method", METHODS)
def test_lethal_cells_never_depend_on_the_detections(method):
    rng = np.random.default_rng(7)
    params = apply_overrides(CostmapParams(), [f"labels.method={method}"])
    grid = GridSpec(240, 240, 0.05, -1.0, -6.0)
    labelled = 0
    for _ in range(25):
        cam, depth, dets = random_frame(rng)
        base = costmap_from_frame([], depth, cam, params=params, grid=grid)
        lethal = base.semantic == 254
        assert lethal.any() and np.array_equal(base.classic == 254, lethal)
        assert np.array_equal(base.obstacles.mask("default"), lethal)  # no labels: default
        full = costmap_from_frame(dets, depth, cam, params=params, grid=grid)
        assert np.array_equal(full.semantic == 254, lethal)
        assert np.array_equal(full.classic, base.classic)  # the classic map ignores classes
        labelled += int(((full.obstacles.bits & ~full.obstacles.default_mask) != 0).sum())
        for k in range(len(dets)):  # removing any one detection removes no obstacle
            less = costmap_from_frame(dets[:k] + dets[k + 1:], depth, cam, params=params,
                                      grid=grid)
            assert np.array_equal(less.semantic == 254, lethal)
    assert labelled > 100  # the detections did label cells: the property is not vacuous


def test_a_cell_keeps_every_class_that_labels_it_and_the_widest_margin_wins():
    cam = forward_camera()
    depth = np.full((H, W), 3.0, np.float32)
    box = np.zeros((H, W), bool)
    box[20:40, 40:60] = True
    grid = GridSpec(200, 200, 0.05, -1.0, -5.0)
    params = apply_overrides(CostmapParams(), ["labels.method=mask"])
    both, _ = obstacles_from_detections([Detection(box, "static"), Detection(box, "human")],
                                        depth, cam, grid, params)
    cells = both.mask("static")
    assert cells.any() and np.array_equal(cells, both.mask("human"))
    assert not (both.mask("default") & cells).any()
    human = both.names.index("human")
    assert (both.labels(params)[cells] == human).all()
    only_human, _ = obstacles_from_detections([Detection(box, "human")], depth, cam, grid,
                                              params)
    a = costmap_from_frame([Detection(box, "static"), Detection(box, "human")], depth, cam,
                           params=params, grid=grid)
    b = costmap_from_frame([Detection(box, "human")], depth, cam, params=params, grid=grid)
    assert np.array_equal(a.semantic, b.semantic)  # static's margin lies inside the human's


def test_box_depth_labels_the_bars_of_a_lattice_not_the_wall_behind():
    """A rack seen as a lattice: bars at 3 m, the wall behind at 6 m; the mask covers a few
    bars only. box_depth labels every bar inside the box and no wall pixel."""
    depth = np.full((H, W), 6.0, np.float32)
    bars = np.zeros((H, W), bool)
    bars[10:50, 20:60:6] = True  # vertical bars
    bars[10:50:8, 20:60] = True  # shelves
    depth[bars] = 3.0
    mask = bars.copy()
    mask[:, 35:] = False  # a poor mask: the left third of the lattice
    box = (20.0, 10.0, 60.0, 50.0)
    got = label_pixels(mask, box, depth, LabelParams("box_depth", 0.5))
    assert np.array_equal(got, bars)
    assert np.array_equal(label_pixels(mask, box, depth, LabelParams("mask")), mask)
    grown = label_pixels(mask, box, depth, LabelParams("dilated", dilate_px=2))
    assert (grown >= mask).all() and grown.sum() > mask.sum()
    # without a box, the mask's own box: the bars right of the mask stay unlabelled
    own = label_pixels(mask, None, depth, LabelParams("box_depth", 0.5))
    assert own[:, :35].any() and not own[:, 36:].any()


def test_fused_lethal_cells_never_depend_on_the_detections():
    """The fused map over random frames of a turning robot: the semantic map's lethal cells
    equal the classic map's and those of the same frames fused without any detection."""
    rng = np.random.default_rng(3)
    params = apply_overrides(CostmapParams(), ["obstacle_max_range=8", "raytrace_max_range=10",
                                               "dynamic.persistence_s=0.3",
                                               "human.persistence_s=0.2"])
    grid = GridSpec(300, 300, 0.05, -7.5, -7.5)
    with_dets, without = FusedCostmap(params, grid), FusedCostmap(params, grid)
    for k in range(12):
        cam, depth, dets = random_frame(rng)
        yaw = 0.4 * k
        cam = forward_camera(yaw=yaw)
        with_dets.update_frame(dets, depth, cam, 0.1 * (k + 1))
        without.update_frame([], depth, cam, 0.1 * (k + 1))
        lethal = without.semantic == 254
        assert np.array_equal(with_dets.semantic == 254, lethal)
        assert np.array_equal(with_dets.classic == 254, lethal)
        assert np.array_equal(with_dets.classic, without.classic)
        semantic, classic = with_dets.full_recompute()
        assert np.array_equal(semantic, with_dets.semantic)
        assert np.array_equal(classic, with_dets.classic)
    assert (with_dets.obstacles().bits & ~with_dets.obstacles().default_mask).any()


def test_label_parameters_come_from_yaml_and_overrides_and_are_checked(tmp_path):
    assert CostmapParams().labels == LabelParams("box_depth", 0.5, 3)
    p = apply_overrides(CostmapParams(), ["labels.method=dilated", "labels.dilate_px=5"])
    assert p.labels.method == "dilated" and p.labels.dilate_px == 5
    assert p.for_ground_truth().labels.method == "mask"
    with pytest.raises(CostmapParamError, match="labels.method: unknown method 'blob'; valid: "
                                                "mask, dilated, box_depth"):
        apply_overrides(CostmapParams(), ["labels.method=blob"])
    with pytest.raises(CostmapParamError, match="depth_tolerance must be > 0"):
        apply_overrides(CostmapParams(), ["labels.depth_tolerance=0"])
    with pytest.raises(CostmapParamError, match="default.persistence_s: .* classic.persistence_s"):
        apply_overrides(CostmapParams(), ["default.persistence_s=2"])


@pytest.mark.parametrize("method", ["box_depth", "dilated"])
def test_outside_its_mask_a_detection_only_widens_margins(method):
    """A loose box around a poor mask: the human's label grows beyond the mask, the static
    one's (a narrower margin than default's) stays on the mask, whatever the method."""
    cam = forward_camera()
    depth = np.full((H, W), 3.0, np.float32)
    mask = np.zeros((H, W), bool)
    mask[20:40, 40:44] = True
    box = (30.0, 15.0, 70.0, 45.0)
    grid = GridSpec(200, 200, 0.05, -1.0, -5.0)
    params = apply_overrides(CostmapParams(), [f"labels.method={method}"])
    only_mask = apply_overrides(CostmapParams(), ["labels.method=mask"])
    for cls, grows in (("human", True), ("dynamic", True), ("static", False)):
        det = Detection(mask, cls, 0.9, cls, box)
        got, _ = obstacles_from_detections([det], depth, cam, grid, params)
        ref, _ = obstacles_from_detections([det], depth, cam, grid, only_mask)
        if grows:
            assert got.mask(cls).sum() > ref.mask(cls).sum() > 0, cls
        else:
            assert np.array_equal(got.mask(cls), ref.mask(cls)), cls


def test_narrow_from_box_gives_a_rack_with_an_empty_mask_its_static_margin():
    """A rack detected by its box but with an empty mask (lattices: the 28x28 mask head draws
    none of its bars) labels nothing by default; with labels.narrow_from_box its box's depth
    cluster gets the static label."""
    cam = forward_camera()
    depth = np.full((H, W), 3.0, np.float32)
    empty = np.zeros((H, W), bool)
    det = Detection(empty, "static", 0.9, "rack", (30.0, 15.0, 70.0, 45.0))
    grid = GridSpec(200, 200, 0.05, -1.0, -5.0)
    off, _ = obstacles_from_detections([det], depth, cam, grid, CostmapParams())
    on, _ = obstacles_from_detections(
        [det], depth, cam, grid, apply_overrides(CostmapParams(), ["labels.narrow_from_box=true"]))
    assert not off.mask("static").any() and off.mask("default").any()
    assert on.mask("static").any() and np.array_equal(on.bits != 0, off.bits != 0)
