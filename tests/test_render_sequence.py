"""Sequence renders (``--sequence``) on real, tiny Cycles renders (128x96 pixels, 1 sample,
6 frames at 2 frames per second) and the path and walk planning on synthetic floors."""

import json
import math
import re
import shutil

import numpy as np
import pytest
from inprocess import run_python, run_tool
from scenes import RENDER, image_files

from riskmap.costmap.geometry import backproject, load_camera
from riskmap.data import exr
from riskmap.data.sequence import SequenceError, read_sequence
from riskmap.render.dataset import layout_dir, stem_of
from riskmap.render.sequence import (
    CAMERA_HEIGHT_M,
    CAMERA_PITCH_DEG,
    PATH_SLACK_M,
    WALL_MARGIN_M,
    FloorGrid,
    plan_path,
    plan_walks,
)

W, H = 128, 96
# seed 8 shows one person in all six frames, walking 1.3 m
FRAMES, FPS, SPEED, SEED = 6, 2.0, 1.0, 8
SEQ = ["--sequence", "--num-images", str(FRAMES), "--fps", str(FPS), "--speed", str(SPEED),
       "--seed", str(SEED), "--resolution", f"{W}x{H}", "--samples", "1", "--no-progress"]
STEMS = [stem_of(k, FRAMES) for k in range(FRAMES)]


@pytest.fixture(scope="module")
def seq_raw(tmp_path_factory):
    out = tmp_path_factory.mktemp("sequence") / "raw"
    run_python(RENDER, "--out", out, *SEQ, check=True)
    return out


def records(raw):
    """(sequence.json, scene.json's people) of a sequence's layout folder."""
    lay = layout_dir(raw, 0)
    return (json.loads((lay / "sequence.json").read_text()),
            json.loads((lay / "scene.json").read_text())["people"])


def test_same_seed_same_sequence_and_resume(seq_raw, tmp_path):
    """A second render of the same seed, three of whose frames are deleted and rendered again
    after the others, equals the first in index and depth EXRs, cameras, sequence.json and
    people records."""
    out = tmp_path / "raw"
    run_python(RENDER, "--out", out, *SEQ, check=True)
    for stem in STEMS[1::2]:  # drop frames 1, 3, 5: the rerun renders them after 0, 2, 4
        for sub, ext in (("images", "png"), ("index", "exr")):
            (layout_dir(out, 0) / sub / f"{stem}.{ext}").unlink()
    p = run_python(RENDER, "--out", out, *SEQ, check=True)
    assert "rendered 3 images (3 already complete)" in p.stdout
    assert sorted(image_files(out)) == sorted(image_files(seq_raw)) == STEMS
    assert records(out) == records(seq_raw)
    a, b = layout_dir(seq_raw, 0), layout_dir(out, 0)
    for stem in STEMS:
        assert np.array_equal(exr.read_index(a / "index" / f"{stem}.exr"),
                              exr.read_index(b / "index" / f"{stem}.exr"))
        assert np.array_equal(exr.read_depth(a / "depth" / f"{stem}.exr"),
                              exr.read_depth(b / "depth" / f"{stem}.exr"), equal_nan=True)
        assert (json.loads((a / "cameras" / f"{stem}.json").read_text())
                == json.loads((b / "cameras" / f"{stem}.json").read_text()))


def test_times_and_robot_poses(seq_raw):
    """t_k = k / fps; consecutive poses are speed / fps apart along a straight or gently
    curving path; the camera files hold the poses sequence.json lists."""
    seq, _ = records(seq_raw)
    assert (seq["fps"], seq["robot_speed_mps"], seq["num_frames"]) == (FPS, SPEED, FRAMES)
    assert [f["stem"] for f in seq["frames"]] == STEMS
    assert [f["t"] for f in seq["frames"]] == [k / FPS for k in range(FRAMES)]
    xy = np.array([[f["robot"]["x"], f["robot"]["y"]] for f in seq["frames"]])
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    # a chord is at most the arc; corners are rounded over >= 0.1 m, so it is close to it
    assert np.all(step <= SPEED / FPS + 1e-9) and np.all(step >= 0.9 * SPEED / FPS), step
    for f in seq["frames"]:
        cam = json.loads((layout_dir(seq_raw, 0) / f["camera_file"]).read_text())
        assert cam["world_from_camera"] == f["world_from_camera"]
        assert cam["robot"] == f["robot"] and cam["t"] == f["t"]
        T = np.array(f["world_from_camera"])
        assert np.allclose(T[:3, 3], [*xy[f["frame"]], CAMERA_HEIGHT_M])
        fwd = T[:3, 2]  # the optical axis: along the robot's heading, pitched down a little
        assert math.isclose(math.atan2(fwd[1], fwd[0]), f["robot"]["yaw"], abs_tol=1e-9)
        assert math.isclose(math.degrees(math.asin(fwd[2])), CAMERA_PITCH_DEG, abs_tol=1e-9)


def test_recorded_velocities_match_rendered_displacement(seq_raw):
    """Back-projected pixels of each person seen in at least three frames move by the recorded
    velocity: the median of their floor positions stays near the recorded feet, moves by
    velocity * dt between the first and the last of those frames, and its least-squares
    slope over time is the recorded velocity.

    The median of a person's visible surface points moves with the person, except that the
    moving camera sees another side of the body: the shift stays within the body's
    half-width (about 0.25 m for 1.5-1.95 m figures), and pixels on the silhouette mix depths,
    hence the median and a tolerance of 0.3 m, against displacements of at least 1 m.
    """
    seq, people = records(seq_raw)
    lay = layout_dir(seq_raw, 0)
    checked = 0
    for index, person in people.items():
        recs = [person["frames"][stem] for stem in STEMS]
        v = np.array(recs[0]["velocity"])
        assert all(r["velocity"] == recs[0]["velocity"] for r in recs) and v[2] == 0
        for r in recs:
            assert np.allclose(np.subtract(r["position"], recs[0]["position"]), v * r["t"])
        seen = []  # (t, median floor point) of the frames showing >= 20 pixels of the person
        for stem, rec in zip(STEMS, recs):
            mask = exr.read_index(lay / "index" / f"{stem}.exr") == int(index)
            pts = backproject(load_camera(lay / "cameras" / f"{stem}.json"),
                              exr.read_depth(lay / "depth" / f"{stem}.exr"), mask)
            if len(pts) >= 20:
                c = np.median(pts[:, :2], axis=0)
                assert np.linalg.norm(c - rec["position"][:2]) < 0.3, (index, stem, c, rec)
                seen.append((rec["t"], c))
        if len(seen) < 3:
            continue
        (t0, c0), (t1, c1) = seen[0], seen[-1]
        assert np.linalg.norm(v[:2]) * (t1 - t0) >= 1.0
        assert np.linalg.norm((c1 - c0) - v[:2] * (t1 - t0)) < 0.3, (index, c1 - c0, v)
        t = np.array([s[0] for s in seen])
        fitted = np.polyfit(t, np.array([s[1] for s in seen]), 1)[0]  # m/s along x and y
        assert np.linalg.norm(fitted - v[:2]) < 0.15, (index, fitted, v)
        checked += 1
    assert checked >= 1, f"no person is seen in three frames of seed {SEED}"


def test_sequence_builds_coco(seq_raw, tmp_path):
    out = tmp_path / "coco"
    p = run_tool("tools/build_coco.py", "--src", seq_raw, "--out", out, "--split", f"{FRAMES},0,0",
                 "--seed", "0", "--workers", "1", "--min-area", "1", "--groupings", "safety")
    assert p.returncode == 0, p.stderr[-3000:]
    coco = json.loads((out / "annotations" / "safety_train.json").read_text())
    assert sorted(i["file_name"].rsplit("/", 1)[-1] for i in coco["images"]) == [
        f"{s}.png" for s in STEMS]
    assert any(a["category_id"] == next(c["id"] for c in coco["categories"]
                                        if c["name"] == "human")
               for a in coco["annotations"])


def test_read_sequence(seq_raw):
    """The reader returns what the files hold, from the --out folder or its layout folder."""
    seq, people = records(seq_raw)
    r = read_sequence(seq_raw)
    assert r.raw == layout_dir(seq_raw, 0) and read_sequence(r.raw).stems == r.stems == STEMS
    assert r.fps == FPS and len(r) == FRAMES and (r.width, r.height) == (W, H)
    assert np.array_equal(r.times, [k / FPS for k in range(FRAMES)])
    assert np.array_equal(r.world_from_camera, [f["world_from_camera"] for f in seq["frames"]])
    cam = json.loads(r.paths(2)["cameras"].read_text())
    assert np.array_equal(r.K, cam["K"]) and r.paths(2)["images"].is_file()
    assert np.array_equal(r.robot[:, 2], [f["robot"]["yaw"] for f in seq["frames"]])
    assert sorted(r.people) == sorted(int(k) for k in people)
    for k, track in r.people.items():
        rec = people[str(k)]["frames"]
        assert track.positions.shape == track.velocities.shape == (FRAMES, 3)
        assert np.array_equal(track.positions, [rec[s]["position"] for s in STEMS])
        assert np.allclose(track.positions - track.positions[0],
                           track.velocities * r.times[:, None])


def _edit_json(path, edit):
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def _swap_first_times(d):
    d["frames"][0]["t"], d["frames"][1]["t"] = d["frames"][1]["t"], d["frames"][0]["t"]


def _move_camera(d):
    d["world_from_camera"][0][3] += 0.5


def _other_k(d):
    d["K"][0][0] *= 2


def _drop_person_frame(d):
    del next(iter(d["people"].values()))["frames"][STEMS[4]]


@pytest.mark.parametrize("file, edit, message", [
    ("sequence.json", _swap_first_times, "sequence.json: frames out of time order"),
    (f"cameras/{STEMS[3]}.json", None, f"cameras/{STEMS[3]}.json not found: the pose of frame"),
    (f"cameras/{STEMS[1]}.json", _move_camera, "world_from_camera differs from"),
    (f"cameras/{STEMS[2]}.json", _other_k, "a sequence has one camera"),
    ("scene.json", _drop_person_frame, "scene.json: people["),
])
def test_read_sequence_bad_input(seq_raw, tmp_path, file, edit, message):
    lay = tmp_path / "layout_0000"
    shutil.copytree(layout_dir(seq_raw, 0), lay)
    if edit is None:
        (lay / file).unlink()
    else:
        _edit_json(lay / file, edit)
    with pytest.raises(SequenceError, match=re.escape(message)):
        read_sequence(tmp_path)
    with pytest.raises(SequenceError, match="no sequence.json here"):
        read_sequence(tmp_path / "nowhere")


@pytest.mark.parametrize("args, message", [
    (["--sequence", "--fps", "0"], "--fps must be a positive number"),
    (["--sequence", "--speed", "-1"], "--speed must be a positive robot speed"),
    (["--fps", "5"], "--fps and --speed set the frames of a --sequence render"),
    (["--sequence", "--distractors"], "cannot be combined with --distractors"),
    (["--sequence", "--num-images", "8", "--images-per-layout", "4"],
     "drop --images-per-layout or make it >= --num-images"),
])
def test_bad_options_exit_2(tmp_path, args, message):
    p = run_python(RENDER, "--out", tmp_path / "raw", *args, "--no-progress")
    assert p.returncode == 2 and message in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert not (tmp_path / "raw").exists()


@pytest.mark.parametrize("args", [
    [*SEQ, "--num-images", "8"],  # another sequence: longer
    ["--num-images", "8", "--seed", str(SEED), "--resolution", f"{W}x{H}", "--samples", "1"],
])
def test_a_sequence_folder_takes_no_other_dataset(seq_raw, tmp_path, args):
    """Frames 6 and 7 remain to render, and the folder's scene.json is another dataset's."""
    out = tmp_path / "raw"
    shutil.copytree(seq_raw, out)
    p = run_python(RENDER, "--out", out, *args, "--no-progress")
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert "scene.json holds a different layout" in p.stderr and "--sequence" in p.stderr
    assert sorted(image_files(out)) == STEMS


def test_sequence_refuses_a_user_scene(tmp_path):
    scene = tmp_path / "room.blend"
    scene.write_bytes(b"")
    p = run_python(RENDER, "--out", tmp_path / "raw", "--sequence", "--scene", scene)
    assert p.returncode == 2 and "cannot be combined with --scene" in p.stderr, p.stderr


# -- planning on synthetic floors (no Blender) ----------------------------------------------

def floor(kind: str) -> np.ndarray:
    """Camera positions (N, 3) m of a 1 m grid: a hall with a block ('block') or with rack
    rows along x that only a cross aisle at x = 15 m crosses ('racks': dead-end aisles)."""
    pos = []
    for x in range(1, 30):
        for y in range(1, 22):
            if kind == "block" and 5 <= x <= 14 and 5 <= y <= 9:
                continue
            if kind == "racks" and y >= 8 and (y - 8) % 4 in (0, 1) and x != 15:
                continue
            pos.append((x, y, 1.0))
    return np.array(pos, float)


@pytest.mark.parametrize("kind", ["block", "racks"])
def test_path_is_smooth_free_and_deterministic(kind):
    pos = floor(kind)
    grid = FloorGrid.from_positions(pos)
    path = plan_path(pos, 80.0, np.random.default_rng(1))
    again = plan_path(pos, 80.0, np.random.default_rng(1))
    assert np.array_equal(path.xy, again.xy) and path.length >= 80.0
    assert all(grid.point_free(p, PATH_SLACK_M) for p in path.xy)
    seg = np.diff(path.waypoints, axis=0)
    assert np.all(np.sum(seg[:-1] * seg[1:], axis=1) >= -1e-9)  # no corner beyond 90 degrees
    poses = np.array([path.pose(s) for s in np.arange(0.0, 80.0, 0.1)])
    step = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)
    turn = np.abs(np.angle(np.exp(1j * np.diff(poses[:, 2]))))
    assert step.min() > 0.09 and step.max() <= 0.1 + 1e-9
    assert turn.max() < 0.4  # rad per 0.1 m: rounded corners, no U-turn on the spot


def test_walks_stay_inside_the_hall():
    starts = np.array([[1.0, 1.0, 0.0], [10.0, 5.0, 0.0], [18.5, 11.5, 0.0]])
    for duration in (2.0, 600.0):  # long: too long for any heading at the drawn speed
        walks = plan_walks(starts, (20.0, 12.0), duration, np.random.default_rng(0))
        for w in walks:
            for t in (0.0, duration):
                x, y, z = w.position(t)
                assert WALL_MARGIN_M - 1e-9 <= x <= 20.0 - WALL_MARGIN_M + 1e-9
                assert WALL_MARGIN_M - 1e-9 <= y <= 12.0 - WALL_MARGIN_M + 1e-9 and z == 0
            assert w.speed <= 1.5
        if duration == 2.0:
            assert all(w.speed >= 0.5 for w in walks)


def test_fused_drive_keeps_every_obstacle_whatever_the_detections(seq_raw):
    """The rendered drive fused from its ground truth, from no detections and from the
    ground truth less one class: the lethal cells are the same in every frame, and the
    semantic map's equal the classic map's."""
    from riskmap.costmap.fusion import FusedCostmap
    from riskmap.costmap.params import CostmapParams, apply_overrides
    from riskmap.costmap.pipeline.sequence import ground_truth_detector, path_grid, sequence_frames

    seq = read_sequence(layout_dir(seq_raw, 0))
    params = apply_overrides(CostmapParams(), ["obstacle_max_range=8", "raytrace_max_range=10"])
    grid = path_grid(seq.robot[:, :2], params, 0.05)
    fused = {k: FusedCostmap(params.for_ground_truth(), grid)
             for k in ("truth", "none", "no_static", "no_human")}
    drop = {"truth": (), "none": ("static", "dynamic", "human"), "no_static": ("static",),
            "no_human": ("human",)}
    labelled = 0
    for fr in sequence_frames(seq, ground_truth_detector(seq)):
        for key, f in fused.items():
            dets = [d for d in fr.detections if d.safety not in drop[key]]
            f.update_frame(dets, fr.depth, fr.camera, fr.t_s, fr.robot)
        lethal = fused["none"].semantic == 254
        assert lethal.any()
        for key, f in fused.items():
            assert np.array_equal(f.semantic == 254, lethal), (fr.name, key)
            assert np.array_equal(f.classic == 254, lethal), (fr.name, key)
        obs = fused["truth"].obstacles()
        labelled += int(((obs.bits & ~obs.default_mask) != 0).sum())
    assert labelled > 0  # the ground truth labelled cells: the comparison is not vacuous
