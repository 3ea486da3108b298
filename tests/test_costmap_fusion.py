"""Fusion over time: ray-trace clearing, per-class persistence, people between frames,
incremental updates equal to a full recompute, the rolling window."""

import math

import numpy as np
import pytest
from scenes import FAST_DECAY, down_camera, random_sequence

from riskmap.costmap.fusion import FusedCostmap, FusionError
from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.inflation import inflate_layers
from riskmap.costmap.layers.inflation import InflationLayer
from riskmap.costmap.params import CostmapParamError, CostmapParams, apply_overrides, load_params
from riskmap.costmap.raytrace import crossed_cells
from riskmap.costmap.types import Detection

RES = 0.05


def square(x, y, half=0.1, step=0.02):
    """World points (N, 2) filling a square of side 2·half (m) centred on (x, y)."""
    v = np.arange(-half, half + 1e-9, step)
    return np.array([(x + a, y + b) for a in v for b in v])


def fan(origin, a0, a1, dist, n=400):
    """Ray endpoints ``dist`` m from ``origin`` at n bearings in [a0, a1] (degrees)."""
    a = np.radians(np.linspace(a0, a1, n))
    return np.column_stack([origin[0] + dist * np.cos(a), origin[1] + dist * np.sin(a)])


def cells_of(grid, xy):
    r, c = grid.world_to_cell(xy[:, 0], xy[:, 1])
    return r, c


def centred_grid(n=200, res=RES):
    return GridSpec(n, n, res, -n * res / 2, -n * res / 2)


# ---------------------------------------------------------------------------- ray tracing

def _segment_hits_cell(x0, y0, x1, y1, c, r):
    """Liang-Barsky: does the segment meet the open square of cell (r, c) (cell units)?"""
    t0, t1 = 0.0, 1.0
    for p, q in ((-(x1 - x0), x0 - c), (x1 - x0, c + 1 - x0), (-(y1 - y0), y0 - r),
                 (y1 - y0, r + 1 - y0)):
        if p == 0:
            if q <= 0:
                return False
            continue
        t = q / p
        if p < 0:
            t0 = max(t0, t)
        else:
            t1 = min(t1, t)
    return t1 - t0 > 1e-9


def test_crossed_cells_are_a_4_connected_walk_through_the_cells_the_ray_meets():
    rng = np.random.default_rng(1)
    grid = GridSpec(80, 60, 0.1, -4.0, -3.0)
    for trial in range(200):
        o = rng.uniform([-3.5, -2.5], [3.5, 2.5])
        e = o + rng.uniform(-3, 3, 2)
        max_range = float(rng.choice([1.0, 10.0]))
        cells = crossed_cells(grid, o, e[None], max_range)
        rows, cols = np.divmod(cells, grid.width)
        length = math.hypot(*(e - o))
        end = e if length <= max_range else o + (e - o) * max_range / length
        fx0, fy0 = (o - [-4.0, -3.0]) / 0.1
        fx1, fy1 = (end - [-4.0, -3.0]) / 0.1
        walk = list(zip(rows.tolist(), cols.tolist(), strict=True))
        assert len(set(walk)) == len(walk), trial
        assert walk[0] == (int(fy0 // 1), int(fx0 // 1)) or not walk
        for (ra, ca), (rb, cb) in zip(walk, walk[1:]):
            assert abs(ra - rb) + abs(ca - cb) == 1, (trial, walk)
        for r, c in walk:
            assert _segment_hits_cell(fx0, fy0, fx1, fy1, c, r), (trial, r, c)
        # Dense samples of the segment: every cell they fall in is walked, except the
        # endpoint's cell of an uncut ray (it holds the reading).
        s = np.linspace(0, 1, 5000)[:, None]
        pts = np.array([fx0, fy0]) + s * (np.array([fx1, fy1]) - [fx0, fy0])
        sampled = {(int(math.floor(y)), int(math.floor(x))) for x, y in pts
                   if 0 <= x < grid.width and 0 <= y < grid.height}  # outside: skipped
        end_cell = (int(math.floor(fy1)), int(math.floor(fx1)))
        if length <= max_range:
            assert end_cell not in walk
            sampled.discard(end_cell)
        elif end_cell in sampled:
            assert walk[-1] == end_cell
        assert sampled <= set(walk), trial


def test_moved_box_is_cleared_by_ray_tracing_within_its_range_only():
    params = CostmapParams()  # obstacle_max_range 2.5 m, raytrace_max_range 3.0 m
    grid = centred_grid()
    f = FusedCostmap(params, grid)
    old, new, far = square(1.5, 0.0), square(1.5, 1.0), square(-3.5, 0.0)
    # Seen from near by: the far box (3.5 m from the origin) marks from (-1.5, 0).
    f.update({"static": far}, (-1.5, 0.0), far, 0.0)
    f.update({"static": old}, (0.0, 0.0), old, 0.1)
    ro, co = cells_of(grid, old)
    rf, cf = cells_of(grid, far)
    assert f.obstacles().mask("static")[ro, co].all() and (f.semantic[ro, co] == 254).all()
    assert f.obstacles().mask("static")[rf, cf].all()
    # The box moved: rays now pass through its old cells to the floor 2.8 m away, and end
    # on its new place; rays through the far box run 5 m, beyond the ray-trace range.
    rays = np.concatenate([fan((0, 0), -10, 10, 2.8), new, fan((0, 0), 175, 185, 5.0)])
    upd = f.update({"static": new, None: [(2.7, 0.0)]}, (0.0, 0.0), rays, 0.5)
    static = f.obstacles().mask("static")
    assert not static[ro, co].any() and (f.semantic[ro, co] == 0).all()
    rn, cn = cells_of(grid, new)
    assert static[rn, cn].all() and (f.semantic[rn, cn] == 254).all()
    assert static[rf, cf].all()  # 3.5 m away: no ray clears it
    assert upd.cleared == len(set(zip(ro, co))) and upd.marked == len(set(zip(rn, cn)))
    # 2.7 m is beyond obstacle_max_range: the class-less point marked nothing.
    assert not f.obstacles().mask("default").any()
    # A ray never clears its endpoint's cell: rays ending in the new box leave it marked.
    f.update({}, (0.0, 0.0), [(1.5, 1.0)], 0.6)
    r, c = cells_of(grid, np.array([[1.5, 1.0]]))
    assert f.obstacles().mask("static")[r[0], c[0]]
    semantic, classic = f.full_recompute()
    assert np.array_equal(semantic, f.semantic) and np.array_equal(classic, f.classic)


def test_moved_box_in_depth_frames_is_cleared_and_marked_again():
    camera = down_camera()
    grid = centred_grid()
    f = FusedCostmap(CostmapParams(), grid)

    def frame(u0):
        depth = np.full((120, 160), 4.0, np.float32)
        mask = np.zeros(depth.shape, bool)
        mask[50:60, u0:u0 + 10] = True
        depth[mask] = 3.2  # a box 0.8 m high
        return [Detection(mask, "dynamic")], depth

    f.update_frame(*frame(90), camera, 0.0)
    before = f.obstacles().mask("dynamic")
    # Box top at depth 3.2: x = (u - 80)·3.2/80 in [0.4, 0.76] m, y = -(v - 60)·3.2/80 in
    # [0.04, 0.4] m.
    assert before.any() and before[grid.world_to_cell(0.6, 0.2)]
    f.update_frame(*frame(40), camera, 0.5)  # moved to x in [-1.6, -1.24], well within 2 s
    after = f.obstacles().mask("dynamic")
    assert not (after & before).any()
    assert after[grid.world_to_cell(-1.4, 0.2)]
    # The floor of the camera's footprint (8 m x 6 m) is known, beyond it unknown.
    assert f.semantic[grid.world_to_cell(0.0, 2.0)] == 0
    assert f.semantic[grid.world_to_cell(4.5, 4.5)] == 255


# ---------------------------------------------------------------------------- persistence

def test_static_persists_out_of_view_dynamic_and_human_decay_after_their_time():
    params = CostmapParams()
    assert [params.classes[n].persistence_s for n in ("static", "dynamic", "human")] == \
        [math.inf, 2.0, 1.0]
    grid = centred_grid()
    f = FusedCostmap(params, grid)
    where = {"static": (1.0, 0.0), "dynamic": (0.0, 1.0), "human": (-1.0, 0.0)}
    pts = {k: square(*v) for k, v in where.items()}
    f.update(pts, (0.0, 0.0), np.concatenate(list(pts.values())), 10.0)
    cell = {k: grid.world_to_cell(*v) for k, v in where.items()}
    away = fan((0, 0), -100, -80, 2.0)  # looking at -y only: nothing marked is in view
    alive = {}
    near = (cell["human"][0], cell["human"][1] + int(round(0.9 / RES)))
    human_cost = f.semantic[near]
    for t in (10.5, 11.0, 11.5, 12.0, 12.5, 100.0):
        upd = f.update({}, (0.0, 0.0), away, t)
        obs = f.obstacles()
        alive[t] = {k: bool(obs.mask(k)[cell[k]]) for k in where}
        semantic, classic = f.full_recompute()
        assert np.array_equal(semantic, f.semantic) and np.array_equal(classic, f.classic)
    assert alive[11.0] == {"static": True, "dynamic": True, "human": True}  # age = 1.0 s
    assert alive[11.5] == {"static": True, "dynamic": True, "human": False}
    assert alive[12.0]["dynamic"] and not alive[12.5]["dynamic"]
    assert alive[100.0] == {"static": True, "dynamic": False, "human": False}
    assert upd.decayed == 0 and f.semantic[cell["static"]] == 254
    # A decayed label leaves the obstacle: the cell is default now, lethal in both maps (the
    # obstacle layer's persistence is inf by default, costmap_2d's obstacle layer).
    obs = f.obstacles()
    for k in ("dynamic", "human"):
        assert obs.mask("default")[cell[k]] and not obs.mask(k)[cell[k]]
        assert f.semantic[cell[k]] == 254 and f.classic[cell[k]] == 254
    # ... and its margin is default's (1.0 m, k 3: the classic one), no longer the human's
    # (2.0 m, k 1.5): 0.9 m towards the sensor the cost fell to the classic map's.
    assert 0 < f.semantic[near] == f.classic[near] < human_cost


def test_persistence_and_ranges_come_from_yaml_and_overrides(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("obstacle_max_range: 4.0\nclasses:\n  dynamic: {persistence_s: 0.5}\n"
                    "classic: {persistence_s: 3}\n")
    p = load_params(path)
    assert p.obstacle_max_range == 4.0 and p.raytrace_max_range == 3.0
    assert p.classes["dynamic"].persistence_s == 0.5 and p.classic.persistence_s == 3.0
    p = apply_overrides(p, ["human.persistence_s=inf", "raytrace_max_range=6"])
    assert p.classes["human"].persistence_s == math.inf and p.raytrace_max_range == 6.0
    grid = centred_grid()
    f = FusedCostmap(p, grid)
    f.update({"dynamic": square(0.0, 3.5)}, (0, 0), square(0.0, 3.5), 0.0)  # 3.5 m < 4 m
    cell = grid.world_to_cell(0.0, 3.5)
    assert f.obstacles().mask("dynamic")[cell]
    f.update({}, (0, 0), [(0.0, -1.0)], 0.6)
    assert not f.obstacles().mask("dynamic")[cell] and f.classic[cell] == 254
    with pytest.raises(CostmapParamError, match="persistence_s .* must be >= 0"):
        apply_overrides(p, ["dynamic.persistence_s=-1"])
    with pytest.raises(CostmapParamError, match="raytrace_max_range .* must be > 0"):
        apply_overrides(p, ["raytrace_max_range=0"])


def test_person_cost_follows_the_tracker_between_frames_and_is_dropped_later():
    params = apply_overrides(CostmapParams(), ["track_unknown=false"])
    grid = centred_grid()
    f = FusedCostmap(params, grid)
    y = 0.025  # cell centres: the proxemic peak is one cell
    f.update({}, (0, -2), [], 0.0, humans=[(-0.975, y)])
    assert not f.semantic.any()  # one sighting: no velocity yet, no proxemic cost
    f.update({}, (0, -2), [], 0.5, humans=[(-0.475, y)])  # walks +x at 1 m/s
    row = grid.world_to_cell(0.0, y)[0]
    peak = {0.5: int(np.argmax(f.semantic[row]))}
    assert f.semantic[row, peak[0.5]] == params.social.amplitude
    for t in (0.7, 0.9, 1.5):  # unseen: the prediction walks on
        f.update({}, (0, -2), [], t)
        (h,) = f.humans
        assert h.x == pytest.approx(-0.475 + 1.0 * (t - 0.5)) and h.vx == pytest.approx(1.0)
        peak[t] = int(np.argmax(f.semantic[row]))
        semantic, _ = f.full_recompute()
        assert np.array_equal(semantic, f.semantic)
    for t in (0.7, 0.9, 1.5):
        assert peak[t] - peak[0.5] == round((t - 0.5) * 1.0 / RES)
    assert f.semantic[row, :peak[1.5]].max() < f.semantic[row, peak[1.5]:].max()
    f.update({}, (0, -2), [], 1.6)  # unseen for 1.1 s > the human persistence (1 s)
    assert f.humans == [] and not f.semantic.any()


def test_a_tracked_person_keeps_the_human_label_through_missed_frames_then_decays():
    """The detector sees a walking person twice, then misses it: the tracker's prediction
    labels the person's depth cluster human until the track is dropped (unseen for the human
    persistence, 1 s), and those labels decay like any other after it."""
    def drive(params, frames):
        grid = centred_grid()
        f = FusedCostmap(params, grid)
        out = {}
        for t, detected in frames:
            body = square(-1.0 + 1.0 * t, 1.0)  # walks +x at 1 m/s at y = 1 m
            cell = grid.world_to_cell(-1.0 + 1.0 * t, 1.0)
            upd = f.update({"human": body} if detected else {}, (0.0, -1.0), body, t,
                           humans=[(-1.0 + t, 1.0)] if detected else [], obstacles=body)
            obs = f.obstacles()
            out[t] = (bool(obs.mask("human")[cell]), bool(obs.mask("default")[cell]),
                      upd.track_labelled, cell)
            semantic, classic = f.full_recompute()
            assert np.array_equal(semantic, f.semantic) and np.array_equal(classic, f.classic)
        return f, out

    frames = [(0.0, True), (0.2, True), (0.4, False), (0.8, False), (1.4, False)]
    f, on = drive(CostmapParams(), frames)
    assert on[0.2][:2] == (True, False) and on[0.2][2] == 0  # detected: its own label
    for t in (0.4, 0.8):  # missed: labelled by the track (age 0.2 and 0.6 s)
        assert on[t][:2] == (True, False) and on[t][2] > 0, t
    assert on[1.4][:2] == (False, True) and on[1.4][2] == 0  # track dropped (1.2 s unseen)
    # the human margin holds where the person was last labelled: 253 within the keep-out
    # radius, and the cost right beside the body stays above the classic map's
    r, c = on[0.8][3]
    beside = (r - int(round(0.7 / RES)), c)  # towards the sensor: known cells
    assert f.semantic[beside] == 253 > f.classic[beside]
    _, off = drive(apply_overrides(CostmapParams(), ["social.track_label_radius=0"]), frames)
    for t in (0.4, 0.8):  # without track labels the missed person is a default obstacle
        assert off[t][:2] == (False, True) and off[t][2] == 0
    # labels from the track decay by the human persistence like detected ones
    f.update({}, (0.0, -1.0), [(0.0, -2.0)], 2.0)
    assert not f.obstacles().mask("human").any()


# ---------------------------------------------------------------------------- incremental

@pytest.mark.parametrize("rolling", [False, True])
def test_incremental_updates_equal_a_full_recompute_on_random_sequences(rolling):
    params = apply_overrides(CostmapParams(), FAST_DECAY)
    grid = GridSpec(220, 180, 0.1, -11.0, -9.0)
    whole = grid.width * grid.height
    for seed in range(2):
        f = FusedCostmap(params, grid, rolling=rolling)
        rng = np.random.default_rng(seed)
        partial = shifts = decayed = cleared = 0
        for i, upd in enumerate(random_sequence(f, rng, 40)):
            semantic, classic = f.full_recompute()
            assert np.array_equal(semantic, f.semantic), (seed, i, (semantic != f.semantic).sum())
            assert np.array_equal(classic, f.classic), (seed, i)
            assert np.array_equal(f.class_bits()[0], f.bits)
            partial += sum((b[1] - b[0]) * (b[3] - b[2]) for b in upd.windows) < 0.9 * whole
            shifts += upd.shift != (0, 0)
            decayed += upd.decayed
            cleared += upd.cleared
        # The sequences exercised what they should: windows, decay, clearing, people.
        assert partial >= 30 and decayed > 0 and cleared > 0
        assert (shifts > 20) == rolling
        assert 0 < (f.semantic < 254).sum() < whole


def test_the_equality_check_catches_a_window_without_its_padding(monkeypatch):
    def unpadded(self, i, b):  # inflates the box alone: obstacles just outside are missed
        bits = self.obstacle.channel_bit(self.channels[i])[0]
        out = inflate_layers(bits[b[0]:b[1], b[2]:b[3]], [self.kernels[i]])
        self.costs[i][b[0]:b[1], b[2]:b[3]] = out

    monkeypatch.setattr(InflationLayer, "_inflate", unpadded)
    params = apply_overrides(CostmapParams(), FAST_DECAY)
    f = FusedCostmap(params, GridSpec(220, 180, 0.1, -11.0, -9.0))
    differ = 0
    for _ in random_sequence(f, np.random.default_rng(0), 25):
        differ += not np.array_equal(f.full_recompute()[0], f.semantic)
    assert differ > 0


# ---------------------------------------------------------------------------- rolling window

def test_rolling_window_keeps_world_fixed_cells_aligned():
    params = CostmapParams()
    grid = GridSpec(100, 80, RES, -2.5, -2.0)  # 5 m x 4 m around the robot
    f = FusedCostmap(params, grid, rolling=True)
    box = square(1.0, 0.55, half=0.04)
    f.update({"static": box}, (0.0, 0.0), box, 0.0, robot_pose=(0.0, 0.0))
    world = {(round(x, 6), round(y, 6)) for x, y in _marked_centres(f)}
    assert len(world) >= 4
    total = np.zeros(2, int)
    robot = np.zeros(2)
    for i in range(1, 15):  # off-cell steps, both ways; rays look away from the box
        robot += (0.083 * (-1) ** (i // 5), -0.061)
        upd = f.update({}, robot, fan(robot, -100, -80, 1.0, 20), i * 0.1, robot_pose=robot)
        total += upd.shift
        g = f.grid
        assert {(round(x, 6), round(y, 6)) for x, y in _marked_centres(f)} == world
        # The origin stays whole cells away from the anchor, the robot in the centre cell.
        assert (g.origin_x + 2.5) / RES == pytest.approx(round((g.origin_x + 2.5) / RES))
        assert g.world_to_cell(*robot) == (g.height // 2, g.width // 2)
        assert np.array_equal(f.full_recompute()[0], f.semantic)
    assert total.tolist() == [round((f.grid.origin_y + 2.0) / RES),
                              round((f.grid.origin_x + 2.5) / RES)]
    assert abs(total[0]) > 10
    # Driven far away the box leaves the window and is dropped, as in Nav2's rolling window.
    f.update({}, robot + 10, [], 2.0, robot_pose=robot + 10)
    assert not f.bits.any() and (f.semantic == 255).all()


def _marked_centres(f):
    rows, cols = np.nonzero(f.obstacles().mask("static"))
    xs, ys = f.grid.cell_centres()
    return list(zip(xs[cols], ys[rows], strict=True))


# ---------------------------------------------------------------------------- bad input

def test_bad_input_raises_fusion_errors_that_name_the_field():
    f = FusedCostmap(CostmapParams(), centred_grid(40))
    f.update({}, (0, 0), [], 1.0)
    with pytest.raises(FusionError, match="t_s must increase"):
        f.update({}, (0, 0), [], 1.0)
    with pytest.raises(FusionError, match=r"points\['static'\]: expected N x 2"):
        f.update({"static": np.zeros(3)}, (0, 0), [], 2.0)
    with pytest.raises(FusionError, match="unknown class name 'wall'"):
        f.update({"wall": np.zeros((1, 2))}, (0, 0), [], 2.0)
    with pytest.raises(FusionError, match="ray_ends_xy: points must be finite"):
        f.update({}, (0, 0), [(np.nan, 1.0)], 2.0)
    with pytest.raises(FusionError, match="robot_pose"):
        FusedCostmap(CostmapParams(), centred_grid(40), rolling=True).update(
            {}, (0, 0), [], 0.0, robot_pose="here")
    assert issubclass(FusionError, ValueError)
