"""Scenario drives (``--sequence --scenario``): the plans on synthetic rack floors (pure
numpy), one real tiny Cycles render of two drives (64x48 pixels, 1 sample, 3 frames at
1 frame per second), a narrow aisle built in Blender, and bad input through the CLI."""

import json
import math
import shutil

import numpy as np
import pytest
from inprocess import run_python
from scenes import RENDER, image_files

from riskmap.data import exr
from riskmap.data.sequence import find_sequence, find_sequences, read_sequence
from riskmap.render import RenderError
from riskmap.render.dataset import layout_dir, stem_of
from riskmap.render.scenarios import (
    CLEARANCE_M,
    NARROW_AISLE_M,
    DriveFloor,
    people_in_view,
    plan_scenario,
    scenario_request,
)
from riskmap.render.sequence import Person, SequencePlan, Walk
from riskmap.render.settings import SCENARIOS

FRAMES, FPS, SPEED = 30, 5.0, 1.0  # the demo's drives
SEEDS = range(6)


def floor(narrow: bool = False, hall=(26.0, 22.0), aisle: int = 0, extra=()) -> DriveFloor:
    """Rack rows from y = 8 m as the built-in hall lays them out (narrow_aisle: a 1.85 m
    aisle and the cross aisle past the middle), a trolley-sized block in the front zone."""
    X, Y = hall
    return DriveFloor.from_racks(hall, 8.0, 1.85 if narrow else 3.2,
                                 X / 2 + (0.2 * X if narrow else 1.0), aisle,
                                 [(4.0, 3.0, 5.5, 4.0), *extra])


def plan(name: str, seed: int, fl: DriveFloor | None = None, frames: int = FRAMES,
         fps: float = FPS) -> SequencePlan:
    n = len(scenario_request(name, seed, 0).poses)
    return plan_scenario(name, fl or floor(name == "narrow_aisle"), frames, fps, SPEED,
                         np.random.default_rng([seed, 0, 4, 2]),
                         [(10 + i, f"human_{i:03d}") for i in range(n)])


def tracks(p: SequencePlan, times):
    """Robot (n, 2) m, unit heading (2,), and per person positions (n, 2) m and velocities
    (n, 2) m/s at ``times`` s (the robot stops at the path's end)."""
    s = np.minimum(SPEED * np.asarray(times), p.path.length)
    robot = np.array([p.path.pose(v)[:2] for v in s])
    heading = np.array([math.cos(p.path.pose(0)[2]), math.sin(p.path.pose(0)[2])])
    people = [(np.array([q.state(t)[0][:2] for t in times]),
               np.array([q.state(t)[2][:2] for t in times])) for q in p.people]
    return robot, heading, people


def drive_times(p: SequencePlan) -> np.ndarray:
    return np.linspace(0.0, (p.num_frames - 1) / p.fps, 291)


def path_frame(p: SequencePlan, xy, times):
    """(ahead, lateral) m of points (n, 2) relative to the robot at ``times``."""
    robot, h, _ = tracks(p, times)
    rel = np.asarray(xy) - robot
    return rel @ h, rel @ np.array([-h[1], h[0]])


@pytest.mark.parametrize("seed", SEEDS)
def test_crossing(seed):
    """The person is on the path line when the robot is 2-5 m short of the crossing point,
    inside the drive, walking 0.8-1.4 m/s within 10 degrees of perpendicular."""
    p = plan("crossing", seed)
    times = drive_times(p)
    (xy, vel), = tracks(p, times)[2]
    _, lateral = path_frame(p, xy, np.zeros(len(times)))  # offset from the robot's line
    k = int(np.flatnonzero(np.diff(np.sign(lateral)) != 0)[0])
    ahead, _ = path_frame(p, xy[k:k + 1], times[k:k + 1])
    assert 2.0 - 0.05 <= ahead[0] <= 5.0 + 0.05, ahead
    v = vel[k]
    heading = tracks(p, [0.0])[1]
    assert 0.8 - 1e-9 <= np.hypot(*v) <= 1.4 + 1e-9
    assert abs(v @ heading) / np.hypot(*v) <= math.sin(math.radians(10)) + 1e-9


@pytest.mark.parametrize("seed", SEEDS)
def test_head_on_overtaking_standing(seed):
    """head_on walks against the robot, overtaking with it (slower, passed inside the
    drive), both 0.8-1.2 m off its line; standing does not move and is passed at 0.7-1.5 m
    inside the drive."""
    for name in ("head_on", "overtaking", "standing"):
        p = plan(name, seed)
        times = drive_times(p)
        robot, heading, [(xy, vel)] = tracks(p, times)
        ahead, lateral = path_frame(p, xy, times)
        assert np.all((np.abs(lateral) >= 0.8 - 1e-9) & (np.abs(lateral) <= 1.2 + 1e-9)), name
        speed = np.hypot(vel[:, 0], vel[:, 1])
        if name == "head_on":
            assert np.allclose(vel @ heading, -speed) and speed.min() > 0.2
        elif name == "overtaking":
            assert np.allclose(vel @ heading, speed)
            assert np.all((speed >= 0.3 - 1e-9) & (speed <= 0.6 + 1e-9) & (speed < SPEED))
            assert ahead[0] > 0 > ahead[-1]  # passed inside the drive
        else:
            assert np.all(speed == 0)
            gap = np.linalg.norm(xy - robot, axis=1).min()
            assert 0.7 <= gap <= 1.5 and ahead[0] > 0 > ahead[-1], (gap, ahead[[0, -1]])


@pytest.mark.parametrize("seed", SEEDS)
def test_group_walks_together(seed):
    p = plan("group", seed)
    assert 2 <= len(p.people) <= 3
    times = drive_times(p)
    people = tracks(p, times)[2]
    for (xy, vel), (xy2, vel2) in zip(people, people[1:]):
        assert np.allclose(vel, vel2)  # same velocity at every time: walking together
        gap = np.linalg.norm(xy - xy2, axis=1)
        assert np.allclose(gap, gap[0]) and 0.6 - 1e-9 <= gap[0] <= 0.8 + 1e-9
    assert np.hypot(people[0][1][:, 0], people[0][1][:, 1]).max() > 0.2  # they walk
    assert p.scenario_params["motion"] in ("crossing", "head_on")


@pytest.mark.parametrize("aisle", np.linspace(*NARROW_AISLE_M, 5))
def test_narrow_aisle_faces(aisle):
    """Every frame between the racks, whose faces are 0.8-0.95 m away on both sides: inside
    the classic 1.0 m margin, outside the static 0.5 m one; someone stands at the far end."""
    X, Y = 26.0, 22.0
    fl = DriveFloor.from_racks((X, Y), 8.0, float(aisle), X / 2 + 0.2 * X, 1)
    assert all(0.8 <= f <= 0.95 for f in fl.faces()), fl.faces()
    p = plan("narrow_aisle", 0, fl)
    assert p.drive["rack_faces_m"] == list(fl.faces())
    run = p.scenario_params["rack_run_x_m"]
    xs = [p.robot(k)[0] for k in range(FRAMES)]
    assert run[0] <= min(xs) and max(xs) <= run[1]
    assert all(abs(p.robot(k)[1] - fl.line_y) < 1e-9 for k in range(FRAMES))
    assert np.mean(people_in_view(p)) >= 0.5


@pytest.mark.parametrize("name", SCENARIOS)
def test_clearance_free_floor_path_and_determinism(name):
    """Over the whole path (the robot driving on past the last frame), nobody comes within
    0.7 m of the robot at the same time and every person stays on free floor in the hall;
    the path runs >= 6 m past the last frame; a seed gives the same plan, another seed
    another."""
    for seed in SEEDS:
        p = plan(name, seed)
        end = p.path.length / SPEED
        times = np.arange(0.0, end, 0.02)
        robot, _, people = tracks(p, times)
        fl = floor(name == "narrow_aisle")
        for xy, _ in people:
            assert np.linalg.norm(xy - robot, axis=1).min() >= CLEARANCE_M
            assert fl.free(xy).all()
        assert p.path.length >= SPEED * (FRAMES - 1) / FPS + 6.0
        stems = [stem_of(k, FRAMES) for k in range(FRAMES)]
        again = plan(name, seed)
        assert again.sequence_record(stems, 0, seed) == p.sequence_record(stems, 0, seed)
        assert again.people_record(stems) == p.people_record(stems)
    other = plan(name, 99)
    assert other.people_record(stems) != p.people_record(stems)


@pytest.mark.parametrize("name", ["crossing", "head_on", "overtaking", "standing", "group"])
def test_in_view_at_the_demo_timing(name):
    """A person in view within 6 m in >= 60 % of 30 frames at 5 fps, on two floors."""
    for seed in SEEDS:
        for fl in (floor(), floor(hall=(23.0, 21.0), aisle=1)):
            assert np.mean(people_in_view(plan(name, seed, fl))) >= 0.6, (seed, fl.hall_xy)


def test_people_in_view_geometry():
    """Horizontal field of view 2 * atan(18 / 24) = 73.7 degrees, 6 m of floor distance."""
    path = plan("standing", 0).path
    x, y, yaw = path.pose(0.0)
    c, s = math.cos(yaw), math.sin(yaw)
    for ahead, side, seen in ((3.0, 0.0, True), (5.9, 0.5, True), (6.5, 0.0, False),
                              (-2.0, 0.0, False), (3.0, 2.0, True), (3.0, 2.4, False)):
        start = np.array([x + c * ahead - s * side, y + s * ahead + c * side, 0.0])
        person = Person(1, "h", Walk(start, 0.0, 0.0))
        got = SequencePlan(FPS, SPEED, 1, path, [person]).people_in_view()
        assert bool(got[0]) is seen, (ahead, side)


def test_plans_refuse_what_does_not_fit():
    with pytest.raises(RenderError, match="unknown scenario 'dance'; valid scenarios: crossing"):
        scenario_request("dance", 0, 0)
    short = floor(hall=(12.0, 22.0))  # 10 m of aisle: no room for 5.8 m and 6 m beyond
    with pytest.raises(RenderError, match="cannot be placed.*try another --seed"):
        plan("head_on", 0, short)


# -- a real render of two drives ---------------------------------------------------------

N, RENDER_FPS, W, H = 3, 1.0, 64, 48
DRIVES = ("standing", "head_on")
ARGS = ["--sequence", "--scenario", ",".join(DRIVES), "--num-images", str(N), "--fps",
        str(RENDER_FPS), "--seed", "0", "--resolution", f"{W}x{H}", "--samples", "1",
        "--no-progress"]


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    out = tmp_path_factory.mktemp("scenarios") / "raw"
    p = run_python(RENDER, "--out", out, *ARGS, check=True)
    assert "drive layout_0001 (head_on): a person in view within 6 m in" in p.stdout
    return out


def test_rendered_drives(drives):
    """One layout per drive, globally unique stems, each drive's frames from t = 0; the
    scenario's people (no others), their keyframes and per-frame records agreeing; every
    frame the plan has a person in view shows that person in the index EXR."""
    assert sorted(d.name for d in drives.iterdir()) == ["layout_0000", "layout_0001"]
    assert sorted(image_files(drives)) == [stem_of(k, 2 * N) for k in range(2 * N)]
    assert find_sequences(drives) == [layout_dir(drives, 0), layout_dir(drives, 1)]
    assert find_sequence(drives) == layout_dir(drives, 0)
    shown = 0
    for i, name in enumerate(DRIVES):
        lay = layout_dir(drives, i)
        seq = json.loads((lay / "sequence.json").read_text())
        scene = json.loads((lay / "scene.json").read_text())
        assert seq["scenario"] == name and seq["path"]["spacing_m"] == 0.1
        assert [f["frame"] for f in seq["frames"]] == list(range(N))
        assert [f["stem"] for f in seq["frames"]] == [stem_of(i * N + k, 2 * N)
                                                       for k in range(N)]
        samples = np.array(seq["path"]["samples_xy"])
        assert np.allclose(np.linalg.norm(np.diff(samples[:-1], axis=0), axis=1), 0.1)
        assert seq["path"]["length_m"] >= (N - 1) / RENDER_FPS + 6.0
        humans = [k for k, v in scene["instances"].items() if v["category"] == "human"]
        assert sorted(humans) == sorted(scene["people"])  # only the scenario's people
        r = read_sequence(lay)
        assert r.scenario == name and len(r.path_xy) == len(samples)
        in_view = people_in_view(r)
        assert seq["people_in_view_6m"] == pytest.approx(in_view.mean())
        for person in scene["people"].values():
            assert person["role"] == name
            tr = person["trajectory"]
            for f in seq["frames"]:
                rec = person["frames"][f["stem"]]
                x = np.interp(f["t"], tr["t"], [q[0] for q in tr["xy"]])
                y = np.interp(f["t"], tr["t"], [q[1] for q in tr["xy"]])
                assert np.allclose(rec["position"][:2], [x, y], atol=1e-5)
                if np.hypot(*rec["velocity"][:2]) > 0:
                    assert math.isclose(rec["yaw"], math.atan2(rec["velocity"][1],
                                                               rec["velocity"][0]))
        for k in range(N):
            index = exr.read_index(r.paths(k)["index"])
            seen = any((index == int(key)).any() for key in scene["people"])
            assert seen or not in_view[k], (name, k)
            shown += int(seen and in_view[k])
        # point_ahead: along the straight run, 5 m past each frame's robot
        for k in range(N):
            x, y, yaw = r.robot[k]
            assert np.allclose(r.point_ahead(k, 5.0), [x + 5 * math.cos(yaw),
                                                       y + 5 * math.sin(yaw)], atol=1e-6)
        with pytest.raises(ValueError, match="outside its"):
            r.point_ahead(N - 1, seq["path"]["length_m"])
    assert shown >= N  # the head-on walker is in view in every frame


def test_shards_and_resume_give_the_same_drives(drives, tmp_path):
    out = tmp_path / "raw"
    run_python(RENDER, "--out", out, *ARGS, "--shard", "1/2", check=True)
    run_python(RENDER, "--out", out, *ARGS, "--shard", "0/2", check=True)
    (layout_dir(out, 1) / "images" / f"{stem_of(4, 2 * N)}.png").unlink()
    p = run_python(RENDER, "--out", out, *ARGS, check=True)
    assert "rendered 1 images (5 already complete)" in p.stdout
    for i in range(2):
        a, b = layout_dir(drives, i), layout_dir(out, i)
        for name in ("sequence.json", "scene.json"):
            assert json.loads((a / name).read_text()) == json.loads((b / name).read_text())
        for k in range(i * N, (i + 1) * N):
            stem = stem_of(k, 2 * N)
            assert np.array_equal(exr.read_index(a / "index" / f"{stem}.exr"),
                                  exr.read_index(b / "index" / f"{stem}.exr"))


def test_an_older_sequence_json_is_brought_up_to_date(tmp_path):
    """A plain sequence whose sequence.json predates the path samples resumes, and gains
    them; nothing else in it changes."""
    out = tmp_path / "raw"
    plain = ["--sequence", "--num-images", "2", "--fps", "2", "--seed", "8", "--resolution",
             "32x24", "--samples", "1", "--no-progress"]
    run_python(RENDER, "--out", out, *plain, check=True)
    path = layout_dir(out, 0) / "sequence.json"
    new = json.loads(path.read_text())
    old = {k: v for k, v in new.items() if k != "people_in_view_6m"}
    old["path"] = {k: v for k, v in new["path"].items() if k in ("length_m", "waypoints")}
    path.write_text(json.dumps(old))
    (layout_dir(out, 0) / "images" / f"{stem_of(1, 2)}.png").unlink()
    assert "rendered 1 images" in run_python(RENDER, "--out", out, *plain, check=True).stdout
    assert json.loads(path.read_text()) == new


def test_narrow_aisle_in_blender(tmp_path):
    """The built hall: at every frame the nearest rack, pallet or carton on each side of
    the robot is 0.8-0.95 m away (the objects' real bounding boxes)."""
    import bpy
    from mathutils import Vector

    from riskmap.render.dataset import prepare_layout
    from riskmap.render.settings import RenderSettings

    s = RenderSettings(out=tmp_path, num_images=FRAMES, width=W, height=H, samples=1,
                       sequence=True, fps=FPS, scenarios=("narrow_aisle",))
    plan_ = prepare_layout(s, 0).sequence
    boxes = []
    for obj in bpy.data.objects:
        if obj.get("category") in ("rack", "europallet", "carton"):
            corners = np.array([obj.matrix_world @ Vector(c) for c in obj.bound_box])
            boxes.append((*corners[:, :2].min(axis=0), *corners[:, :2].max(axis=0)))
    boxes = np.array(boxes)
    for k in range(FRAMES):
        x, y, _ = plan_.robot(k)
        here = boxes[(boxes[:, 0] <= x) & (boxes[:, 2] >= x)]
        below, above = y - here[here[:, 3] < y, 3].max(), here[here[:, 1] > y, 1].min() - y
        assert 0.8 <= below <= 0.95 and 0.8 <= above <= 0.95, (k, below, above)


# -- bad input -----------------------------------------------------------------------------

@pytest.mark.parametrize("args, message", [
    (["--sequence", "--scenario", "crossing,dance"],
     "unknown scenario 'dance'; valid scenarios: " + ", ".join(SCENARIOS)),
    (["--scenario", "crossing"], "--scenario sets the drives of a --sequence render"),
    (["--sequence", "--scenario", "head_on", "--speed", "5", "--fps", "5", "--num-images", "30"],
     "cannot be placed"),
])
def test_bad_scenarios_exit_2(tmp_path, args, message):
    p = run_python(RENDER, "--out", tmp_path / "raw", *args, "--resolution", "32x24", "--samples",
                   "1", "--no-progress")
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert not (tmp_path / "raw").exists()


def test_copy_of_a_drive_reads_alone(drives, tmp_path):
    """find_sequences on a layout folder is that folder; read_sequence reads it anywhere."""
    lay = tmp_path / "layout_0007"
    shutil.copytree(layout_dir(drives, 1), lay)
    assert find_sequences(lay) == [lay] and find_sequences(tmp_path) == [lay]
    assert read_sequence(lay).scenario == "head_on"
