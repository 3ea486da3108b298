"""Costmap from real frame files: back-projection, ground truth end to end, CLI, bad input."""

import json
import math

import numpy as np
import pytest
from inprocess import run_tool
from scenes import CAM_Z, F, H, W, camera_json, down_camera, forward_camera, write_frame

from riskmap.costmap.geometry import Camera, GeometryError, GridSpec, load_camera
from riskmap.costmap.io.map_server import read_map_server
from riskmap.costmap.params import CostmapParamError, CostmapParams, apply_overrides
from riskmap.costmap.pipeline.frame import (
    costmap_from_frame,
    detections_from_ground_truth,
    obstacles_from_detections,
    read_depth_file,
    write_costmap_outputs,
)
from riskmap.costmap.tracker import HumanTracker
from riskmap.costmap.types import Detection, FrameError
from riskmap.data.exr import write_exr

COSTMAP = "tools/costmap.py"


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    root = tmp_path_factory.mktemp("raw") / "layout_0000"
    write_frame(root, "000000")
    write_frame(root, "000001", shift_human_px=2)  # the person walks +x (2 px = 0.0575 m)
    return root


def test_box_mask_on_depth_plane_projects_into_exactly_the_expected_cells(tmp_path):
    cam_file = tmp_path / "cam.json"
    cam_file.write_text(json.dumps(camera_json(down_camera())))
    camera = load_camera(cam_file)
    z = 2.5  # depth of the box top: world height 1.5 m
    depth = np.full((H, W), CAM_Z, np.float32)
    mask = np.zeros((H, W), bool)
    u0, u1, v0, v1 = 90, 117, 30, 51
    mask[v0:v1 + 1, u0:u1 + 1] = True
    depth[mask] = z
    depth[v0:v1 + 1, u1 - 3:u1 + 1] = np.nan  # pixels without depth are ignored
    grid = GridSpec(80, 60, 0.1, -4.013, -3.007)
    obs, humans = obstacles_from_detections([Detection(mask, "dynamic")], depth, camera, grid,
                                            CostmapParams())
    # Independent geometry: x = (u - cx) z / f, y = -(v - cy) z / f for the valid columns.
    xs = [(u - W / 2) * z / F for u in (u0, u1 - 4)]
    ys = [-(v - H / 2) * z / F for v in (v0, v1)]
    c0, c1 = (math.floor((x + 4.013) / 0.1) for x in xs)
    r1, r0 = (math.floor((y + 3.007) / 0.1) for y in ys)
    want = np.zeros(grid.shape, bool)
    want[r0:r1 + 1, c0:c1 + 1] = True
    assert want.sum() > 20
    assert np.array_equal(obs.mask("dynamic"), want)
    assert not obs.mask("static").any() and humans == []
    # The floor (z = 0) is outside the height band: a detection there labels nothing, and the
    # box's points are obstacles all the same, of the default class.
    params = apply_overrides(CostmapParams(), ["labels.method=mask"])
    obs2, _ = obstacles_from_detections([Detection(~mask, "static")], depth, camera, grid,
                                        params)
    assert not obs2.mask("static").any()
    assert np.array_equal(obs2.mask("default"), want)
    # With no detection at all: the same obstacle cells, every one default.
    obs3, _ = obstacles_from_detections([], depth, camera, grid, CostmapParams())
    assert np.array_equal(obs3.bits != 0, want) and np.array_equal(obs3.mask("default"), want)


def test_ground_truth_frame_writes_every_output(raw, tmp_path):
    out = tmp_path / "out"
    paths = write_costmap_outputs(raw, "000001", out, previous_stems=("000000",), frame_dt=0.1,
                                  size=(10.0, 10.0))  # centred on the camera, cells below
    for key in ("semantic_costs", "semantic_occupancy", "semantic_yaml", "semantic_pgm",
                "classic_costs", "classic_occupancy", "classic_yaml", "classic_pgm", "figure"):
        assert paths[key].is_file(), key
    sem = np.load(paths["semantic_costs"])
    cls = np.load(paths["classic_costs"])
    occ = np.load(paths["semantic_occupancy"])
    assert sem.dtype == np.uint8 and occ.dtype == np.int8 and sem.shape == (200, 200)
    back, grid = read_map_server(paths["semantic_yaml"])
    assert np.array_equal(back, occ) and grid.resolution == 0.05
    assert grid.origin_x == pytest.approx(-5.0) and grid.origin_y == pytest.approx(-5.0)
    import matplotlib.image

    img = matplotlib.image.imread(paths["figure"])
    assert img.shape[0] > 300 and img.shape[1] > 600
    # Cells (row, col) of world (x, y): grid centred on the camera at 0.05 m.
    cell = lambda x, y: (int(math.floor((y + 5) / 0.05)), int(math.floor((x + 5) / 0.05)))
    # Rack (static) at image u 10..29 -> x -2.8..-1.7 at depth 3 m; human at x ~ 0.3..0.6.
    assert sem[cell(-2.3, 0.0)] == 254 and cls[cell(-2.3, 0.0)] == 254
    hammer = cell((57.5 - W / 2) * 3.7 / F, -(52.5 - H / 2) * 3.7 / F)
    # Tools are background in the safety grouping: the hammer is an obstacle all the same
    # (the depth sees it), of the default class.
    assert sem[hammer] == 254 and cls[hammer] == 254
    # The static margin is smaller than the classic one, the human's larger.
    rack_edge_x = (10 - W / 2) * 3.0 / F  # left edge of the rack top
    assert sem[cell(rack_edge_x - 0.7, 0.0)] < cls[cell(rack_edge_x - 0.7, 0.0)]
    hx = (83 + 2 - W / 2) * 2.3 / F
    hy = -(83 - H / 2) * 2.3 / F
    assert sem[cell(hx, hy - 1.2)] > cls[cell(hx, hy - 1.2)]
    # The tracked person walks +x at ~1 m/s: within its keep-out radius (1 m) everything is
    # inscribed, and beyond its margin (2 m), where no margin reaches, the proxemic cost
    # still reaches ahead (+x).
    assert sem[cell(hx + 0.9, hy)] == sem[cell(hx - 0.9, hy)] == 253
    ahead = cell(hx + 2.25, hy)
    assert 0 < sem[ahead] < 253 and cls[ahead] == 0
    # Outside the camera's floor footprint (8 m x 6 m) is unknown.
    assert sem[cell(0.0, 4.5)] == 255 and sem[cell(0.0, 2.0)] != 255


def test_tracker_over_frames_gives_the_human_velocity(raw):
    tracker = HumanTracker()
    params = CostmapParams()
    for i, stem in enumerate(("000000", "000001")):
        camera = load_camera(raw / "cameras" / f"{stem}.json")
        depth = read_depth_file(raw / "depth" / f"{stem}.exr")
        dets = detections_from_ground_truth(raw / "index" / f"{stem}.exr", raw / "scene.json")
        assert sorted(d.safety for d in dets) == ["dynamic", "human", "static"]
        result = costmap_from_frame(dets, depth, camera, params=params, tracker=tracker,
                                    time_s=i * 0.1)
    (person,) = result.humans
    # The box top (1.7 m, depth 2.3 m) moved 2 px = 2 * 2.3 / F m in 0.1 s.
    assert person.vx == pytest.approx(2 * 2.3 / F / 0.1, rel=0.02)
    assert abs(person.vy) < 0.05


def test_frame_is_found_below_a_dataset_folder(tmp_path):
    from riskmap.costmap.pipeline.frame import frame_paths

    write_frame(tmp_path / "industrial" / "raw" / "layout_0003", "000042")
    paths = frame_paths(tmp_path / "industrial", "000042")
    assert paths["camera"] == tmp_path / "industrial/raw/layout_0003/cameras/000042.json"
    assert frame_paths(tmp_path / "industrial" / "raw", "000042") == paths
    write_frame(tmp_path / "industrial" / "raw" / "layout_0004", "000042")
    with pytest.raises(FrameError, match="000042 is in several raw folders"):
        frame_paths(tmp_path / "industrial" / "raw", "000042")
    with pytest.raises(FrameError, match="holds index/000099.exr"):
        frame_paths(tmp_path / "industrial", "000099")


def test_bad_input_gets_clear_errors(raw, tmp_path):
    camera = load_camera(raw / "cameras" / "000000.json")
    depth = read_depth_file(raw / "depth" / "000000.exr")
    grid = GridSpec(50, 50, 0.1, -2.5, -2.5)
    small = np.zeros((H // 2, W // 2), bool)
    with pytest.raises(GeometryError, match=r"mask is 80x60 px but depth is 160x120"):
        obstacles_from_detections([Detection(small, "static")], depth, camera, grid,
                                  CostmapParams())
    with pytest.raises(GeometryError, match="no valid pixel"):
        costmap_from_frame([], np.full((H, W), np.nan, np.float32), camera)
    nan_file = tmp_path / "nan.exr"
    write_exr(nan_file, {"depth": np.full((H, W), np.nan, np.float32)})
    with pytest.raises(GeometryError, match=r"nan\.exr.*no valid pixel"):
        read_depth_file(nan_file)
    junk = tmp_path / "junk.exr"
    junk.write_bytes(b"not an exr")
    with pytest.raises(FrameError, match=r"junk\.exr is unreadable"):
        read_depth_file(junk)
    with pytest.raises(GeometryError, match=r"camera file .*nope\.json not found"):
        load_camera(tmp_path / "nope.json")
    with pytest.raises(CostmapParamError, match=r"unknown class name 'robot'.*valid: static"):
        obstacles_from_detections([Detection(np.ones((H, W), bool), "robot")], depth, camera,
                                  grid, CostmapParams())
    bad_scene = tmp_path / "scene.json"
    bad_scene.write_text(json.dumps({"instances": {"1": {"category": "unicorn"},
                                                   "2": {"category": "rack"},
                                                   "3": {"category": "rack"},
                                                   "4": {"category": "rack"}}}))
    with pytest.raises(ValueError, match="unknown category 'unicorn'"):
        detections_from_ground_truth(raw / "index" / "000000.exr", bad_scene)


def test_cli_ground_truth_and_errors(raw, tmp_path):
    out = tmp_path / "cli"
    r = run_tool(COSTMAP, "--ground-truth", raw.parent, "--stem", "000001", "--out", out,
                 "--size", "8", "6", "--resolution", "0.1", "--robot", "0", "-2", "90",
                 "--set", "human.inflation_radius=2.5", "--human", "0.3", "-0.5", "0", "1")
    assert r.returncode == 0, r.stderr
    sem = np.load(out / "000001_semantic_costs.npy")
    assert sem.shape == (60, 80)
    assert (out / "000001_comparison.png").is_file() and (out / "000001_classic.pgm").is_file()
    back, grid = read_map_server(out / "000001_classic.yaml")
    assert grid.origin_x == pytest.approx(-4.0) and grid.origin_y == pytest.approx(-5.0)

    r = run_tool(COSTMAP, "--ground-truth", raw, "--stem", "000001", "--out", out,
                 "--set", "forklift.inflation_radius=1")
    assert r.returncode == 2 and "unknown class name 'forklift'" in r.stderr
    assert "static, dynamic, human, default" in r.stderr

    broken = tmp_path / "broken"
    write_frame(broken, "000005")
    (broken / "cameras" / "000005.json").unlink()
    r = run_tool(COSTMAP, "--ground-truth", broken, "--stem", "000005", "--out", tmp_path / "b")
    assert r.returncode == 2 and "000005.json not found" in r.stderr
    assert not (tmp_path / "b").exists() or not list((tmp_path / "b").iterdir())


def test_cli_run_that_cannot_be_used_is_one_error_line(raw, tmp_path):
    """A --run folder that is no training run, and a bad --score-thresh: the model stack's
    errors reach the CLI as CostmapErrors (exit 2, one line, no output)."""
    frame = [str(raw / "images" / "000001.png"), str(raw / "depth" / "000001.exr"),
             str(raw / "cameras" / "000001.json")]
    common = ["--image", frame[0], "--depth", frame[1], "--camera", frame[2]]
    for extra, words in (([], "not a training run folder"), (["--score-thresh", "2"],
                                                             "--score-thresh")):
        out = tmp_path / "out"
        r = run_tool(COSTMAP, "--run", tmp_path / "no_run", *common, "--out", out, *extra)
        assert r.returncode == 2 and words in r.stderr, r.stderr
        assert r.stderr.count("error:") == 1
        assert not out.exists() or not list(out.iterdir())


# Picker frames: static and dynamic boxes near the camera; people near it or at the image edge
# (x ~ 2.0 m, outside a 3 m map).
NEAR = {1: ("rack", 60, 69, 50, 59, 1.0), 2: ("lift truck", 90, 99, 50, 59, 0.8)}
PERSON_IN = ("human", 78, 82, 70, 74, 1.7)
PERSON_IN_2 = ("human", 70, 73, 80, 83, 1.7)
PERSON_OUT = ("human", 150, 154, 10, 14, 1.7)


def test_picker_takes_the_frame_with_every_class_inside_and_skips_the_person_outside(tmp_path):
    from riskmap.costmap.pipeline.frame import (
        ground_truth_frame,
        obstacles_inside,
        pick_contrast_frame,
    )

    frames = {"out": {**NEAR, 3: PERSON_OUT},
              "in": {**NEAR, 3: PERSON_IN},
              "more": {**NEAR, 3: PERSON_IN, 4: PERSON_IN_2, 5: PERSON_OUT}}
    dirs = {}
    for i, (name, objects) in enumerate(frames.items()):
        dirs[name] = tmp_path / f"layout_{i:04d}"
        write_frame(dirs[name], f"{i:06d}", objects=objects)
    pairs = {name: (dirs[name], f"{i:06d}") for i, name in enumerate(frames)}
    size = (3.0, 3.0)

    # The person of "out" is a ground-truth human, but 2 m from the camera: outside the map.
    camera, depth, dets = ground_truth_frame(*pairs["out"])
    assert sorted(d.safety for d in dets) == ["dynamic", "human", "static"]
    grid = GridSpec.centred(0.0, 0.0, *size, 0.05)
    assert obstacles_inside(camera, depth, dets, grid, CostmapParams()) == {
        "static": 1, "dynamic": 1, "human": 0}
    assert pick_contrast_frame([pairs["out"]], size=size) is None
    # In the default map (the camera's view and the margins) the same person is inside.
    assert pick_contrast_frame([pairs["out"]]).stem == "000000"

    choice = pick_contrast_frame([pairs["out"], pairs["in"]], size=size)
    assert (choice.raw_dir, choice.stem) == pairs["in"]
    assert choice.counts == {"static": 1, "dynamic": 1, "human": 1}
    # Two people inside beat one; the third, outside, is not counted.
    choice = pick_contrast_frame([pairs["out"], pairs["in"], pairs["more"]], size=size)
    assert choice.stem == pairs["more"][1] and choice.counts["human"] == 2
    # Without humans required, the first frame with the others inside wins the tie.
    assert pick_contrast_frame([pairs["out"], pairs["in"]], size=size,
                               classes=("static", "dynamic")).stem == "000000"
    with pytest.raises(CostmapParamError, match="unknown class name 'person'"):
        pick_contrast_frame([pairs["in"]], classes=("person",))


def test_figure_has_cost_colour_bar_class_legend_and_class_margins(raw):
    import matplotlib.pyplot as plt

    from riskmap.costmap.io.figure import class_colors, comparison_figure
    from riskmap.costmap.layers.social import Human
    from riskmap.costmap.pipeline.frame import ground_truth_frame

    camera, depth, dets = ground_truth_frame(raw, "000001")
    params = CostmapParams()
    res = costmap_from_frame(dets, depth, camera, params=params, size=(10.0, 10.0))
    far = Human(30.0, 30.0)  # a person outside the map must not widen the axes
    fig = comparison_figure(res.grid, res.classic, res.semantic, res.robot.as_tuple(),
                            [*res.humans, far], "t", obstacles=res.obstacles, params=params)
    try:
        bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
        assert len(bars) == 1
        assert bars[0].get_ylim() == pytest.approx((0, 252))
        texts = [t.get_text() for t in fig.legends[0].get_texts()]
        for name, r in (("static", 0.5), ("dynamic", 1.0), ("human", 2.0)):
            assert any(t.startswith(f"{name}: margin {r:.1f} m") for t in texts), texts
        assert {"inscribed (253)", "free (0)", "unknown (255)"} <= set(texts)
        classic_ax, semantic_ax = fig.axes[0], fig.axes[1]
        x0, x1, y0, y1 = res.grid.extent
        for ax in (classic_ax, semantic_ax):
            assert ax.get_xlim() == pytest.approx((x0, x1))
            assert ax.get_ylim() == pytest.approx((y0, y1))

        colours = class_colors(res.obstacles.names)

        def reach(ax, name):
            """Widest x extent of the contours drawn in the class's colour."""
            spans = [np.ptp(p.vertices[:, 0]) for c in ax.collections
                     if hasattr(c, "get_edgecolor") and len(c.get_edgecolor())
                     and np.allclose(c.get_edgecolor()[0][:3], colours[name])
                     for p in c.get_paths() if len(p.vertices)]
            assert spans, name
            return max(spans)

        human = res.obstacles.mask("human")
        cols = np.nonzero(human.any(axis=0))[0]
        width = (cols.max() - cols.min() + 1) * res.grid.resolution
        # The human's line is its margin away from its cells: 2.0 m semantic, 1.0 m classic.
        assert reach(semantic_ax, "human") == pytest.approx(width + 2 * 2.0, abs=0.15)
        assert reach(classic_ax, "human") == pytest.approx(width + 2 * 1.0, abs=0.15)
        rack = res.obstacles.mask("static")
        cols = np.nonzero(rack.any(axis=0))[0]
        width = (cols.max() - cols.min() + 1) * res.grid.resolution
        assert reach(semantic_ax, "static") == pytest.approx(width + 2 * 0.5, abs=0.15)
    finally:
        plt.close(fig)


def test_figure_draws_only_rings_that_change_costs_and_says_when_maps_are_equal():
    import matplotlib.pyplot as plt

    from riskmap.costmap.io.figure import class_colors, comparison_figure
    from riskmap.costmap.layers.obstacle import ObstacleGrid
    from riskmap.costmap.master import classic_costmap, semantic_costmap

    grid = GridSpec(160, 120, 0.05, 0.0, 0.0)
    params = CostmapParams()
    person = np.array([[2.0, 3.0]])
    rack = np.array([[6.0, 1.0], [6.05, 1.0]])

    def drawn(fig, name, colours):
        ax = fig.axes[1]  # the semantic panel
        return any(len(c.get_edgecolor()) and np.allclose(c.get_edgecolor()[0][:3],
                                                          colours[name])
                   for c in ax.collections if hasattr(c, "get_edgecolor"))

    # the person's cells labelled static too (a loose box): its 2 m ring wins everywhere, so
    # no static ring there; the rack's static label narrows its margin: its ring is drawn
    for points, static_ring in (([("human", person), ("static", person)], False),
                                ([("human", person), ("static", rack)], True)):
        every = np.concatenate([p for _, p in points])
        obstacles = ObstacleGrid.from_points(grid, every, points)
        semantic = semantic_costmap(obstacles, params)
        classic = classic_costmap(obstacles, params)
        fig = comparison_figure(grid, classic, semantic, obstacles=obstacles, params=params)
        try:
            colours = class_colors(obstacles.names)
            assert drawn(fig, "human", colours)
            assert drawn(fig, "static", colours) == static_ring
            texts = [t.get_text() for t in fig.legends[0].get_texts()]
            assert any(t.startswith("static") and t.endswith("(changes no cost here)")
                       for t in texts) == (not static_ring), texts
            assert "EQUAL" not in fig.axes[1].get_title()
        finally:
            plt.close(fig)
    # only unlabelled obstacles, default's margin = classic's: the two maps are equal, and the
    # figure says so
    obstacles = ObstacleGrid.from_points(grid, rack, [])
    semantic, classic = semantic_costmap(obstacles, params), classic_costmap(obstacles, params)
    assert np.array_equal(semantic, classic)
    fig = comparison_figure(grid, classic, semantic, obstacles=obstacles, params=params)
    try:
        assert "EQUAL to the classic map" in fig.axes[1].get_title()
    finally:
        plt.close(fig)


def test_a_single_frame_map_is_the_cameras_view_with_the_camera_at_its_edge():
    from riskmap.costmap.pipeline.frame import forward_grid

    params = apply_overrides(CostmapParams(), ["obstacle_max_range=8"])
    for yaw, behind in ((0.0, "x0"), (math.pi / 2, "y0"), (math.pi, "x1")):
        camera = forward_camera(x=1.0, y=2.0, z=1.0, yaw=yaw)
        g = forward_grid(camera, params)
        x0, x1, y0, y1 = g.extent
        edges = {"x0": x0 - 1.0, "x1": 1.0 - x1, "y0": y0 - 2.0}
        assert abs(edges[behind]) < 0.051, (yaw, g.extent)  # the camera on the edge behind it
        ahead = {"x0": x1 - 1.0, "x1": 1.0 - x0, "y0": y1 - 2.0}[behind]
        # as far ahead as the marking range and the widest (human, 2 m) margin
        assert ahead == pytest.approx(8.0 + params.max_radius, abs=0.051), (yaw, g.extent)
    # a camera looking down sees a patch around itself: grown by the margin on every side
    g = forward_grid(down_camera(), params)
    x0, x1, y0, y1 = g.extent
    assert x0 < -2.0 and x1 > 2.0 and y0 < -2.0 and y1 > 2.0
    # and it is the default map of a frame
    depth = np.full((40, 60), 3.0, np.float32)
    camera = forward_camera(z=1.0)
    camera = Camera(60, 40, np.array([[30.0, 0, 29.5], [0, 30.0, 19.5], [0, 0, 1]]),
                    camera.world_from_camera)
    res = costmap_from_frame([], depth, camera, params=params)
    assert res.grid == forward_grid(camera, params)
