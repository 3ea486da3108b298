"""``tools/costmap.py --sequence``: a synthetic raw sequence (a camera 4 m above the floor
looking down, driving +x; a rack, a lift truck that moves, a person walking at 1 m/s) fused
over time, world-fixed and rolling; the tracker's velocity error; bad input exits 2."""

import importlib.util
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import riskmap.engine.predictor
from riskmap.costmap.params import CostmapParams
from riskmap.costmap.pipeline.drive import fuse_sequence
from riskmap.costmap.pipeline.sequence import (
    TrackingQuality,
    ground_truth_detector,
    path_grid,
    sequence_frames,
    truth_at,
    velocity_errors,
)
from riskmap.costmap.types import Human
from riskmap.data.exr import write_exr
from riskmap.data.sequence import read_sequence

REPO = Path(__file__).resolve().parent.parent
W, H, F, CAM_Z = 160, 120, 80.0, 4.0
FPS, FRAMES, ROBOT_V = 10.0, 12, 0.5  # the camera drives +x at 0.5 m/s
RACK = (1.5, -1.0)
TRUCK_BEFORE, TRUCK_AFTER, TRUCK_MOVES = (0.0, -1.5), (-1.0, -1.5), 6
PERSON_START, PERSON_V = np.array([-1.0, 1.0]), np.array([1.0, 0.0])


def camera(x):
    """Camera file of a camera CAM_Z m above (x, 0) looking straight down (image x = world x,
    image y = -world y)."""
    K = [[F, 0.0, W / 2], [0.0, F, H / 2], [0.0, 0.0, 1.0]]
    T = [[1.0, 0.0, 0.0, x], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, CAM_Z], [0, 0, 0, 1.0]]
    return {"width": W, "height": H, "K": K, "world_from_camera": T}


def render(cx, objects):
    """Depth (m) and index of boxes (pass index, centre (x, y) m, half side m, top m) seen
    from above; the floor at CAM_Z; taller boxes hide lower ones."""
    depth = np.full((H, W), CAM_Z, np.float32)
    index = np.zeros((H, W), np.float32)
    u, v = np.arange(W), np.arange(H)
    for idx, (ox, oy), half, top in sorted(objects, key=lambda o: o[3]):
        z = CAM_Z - top
        inside = ((np.abs(-(v - H / 2) * z / F - oy) <= half)[:, None]
                  & (np.abs(cx + (u - W / 2) * z / F - ox) <= half)[None, :])
        depth[inside], index[inside] = z, idx
    return depth, index


def write_sequence(raw: Path) -> Path:
    """The raw layout folder of the synthetic sequence (docs/dataset.md, Sequences)."""
    for sub in ("depth", "index", "cameras", "images"):
        (raw / sub).mkdir(parents=True, exist_ok=True)
    stems = [f"{k:06d}" for k in range(FRAMES)]
    frames, person = [], {}
    for k, stem in enumerate(stems):
        t = k / FPS
        x = ROBOT_V * t
        walker = PERSON_START + PERSON_V * t
        truck = TRUCK_BEFORE if k < TRUCK_MOVES else TRUCK_AFTER
        depth, index = render(x, [(1, RACK, 0.2, 1.0), (2, truck, 0.3, 0.8),
                                  (3, tuple(walker), 0.15, 1.7)])
        write_exr(raw / "depth" / f"{stem}.exr", {"depth": depth})
        write_exr(raw / "index" / f"{stem}.exr", {"index": index})
        # The image carries the index for FakePredictor: blue = 60 x pass index.
        image = np.zeros((H, W, 3), np.uint8)
        image[..., 0] = (index * 60).astype(np.uint8)
        cv2.imwrite(str(raw / "images" / f"{stem}.png"), image)
        cam = camera(x)
        (raw / "cameras" / f"{stem}.json").write_text(json.dumps(cam))
        frames.append({"stem": stem, "frame": k, "t": t, "robot": {"x": x, "y": 0.0, "yaw": 0.0},
                       "camera_file": f"cameras/{stem}.json",
                       "world_from_camera": cam["world_from_camera"]})
        person[stem] = {"t": t, "position": [*walker.tolist(), 0.0], "yaw": 0.0,
                        "velocity": [*PERSON_V.tolist(), 0.0]}
    (raw / "sequence.json").write_text(json.dumps({"fps": FPS, "num_frames": FRAMES,
                                                   "frames": frames}))
    scene = {"instances": {"1": {"object": "rack1", "category": "rack"},
                           "2": {"object": "truck1", "category": "lift truck"},
                           "3": {"object": "person1", "category": "human"}},
             "people": {"3": {"object": "person1", "speed_mps": 1.0, "heading_rad": 0.0,
                              "frames": person}}}
    (raw / "scene.json").write_text(json.dumps(scene))
    return raw


@pytest.fixture(scope="module")
def seq_raw(tmp_path_factory):
    return write_sequence(tmp_path_factory.mktemp("seq") / "raw" / "layout_0000").parent


def load_cli():
    spec = importlib.util.spec_from_file_location("cli_costmap", REPO / "tools" / "costmap.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


CATEGORIES = {1: ("rack", "static"), 2: ("lift truck", "dynamic"), 3: ("human", "human")}


class FakePredictor:
    """RunPredictor's interface: the pass indices that write_sequence put into the image's
    blue channel, as perfect predictions."""

    def __init__(self, run, score_thresh=0.5, operating_points=None):
        self.run = run

    def predict_safety(self, image_bgr):
        out = []
        for idx, (cls, safety) in CATEGORIES.items():
            mask = image_bgr[..., 0] == idx * 60
            if mask.any():
                v, u = np.nonzero(mask)
                out.append({"mask": mask, "box": [u.min(), v.min(), u.max() + 1.0, v.max() + 1.0],
                            "score": 0.9, "cls": cls, "safety": safety})
        return out


def cell(grid, xy):
    return grid.world_to_cell(*xy)


def test_velocity_errors_match_tracks_one_to_one_within_the_gate():
    truth_xy = np.array([[0.0, 0.0], [3.0, 0.0]])
    truth_v = np.array([[1.0, 0.0], [0.0, -1.0]])
    tracks = [Human(0.1, 0.0, 1.0, 0.3), Human(0.2, 0.0, 0.0, 0.0),  # both near person 0
              Human(3.0, 1.5, 0.0, -1.0),  # 1.5 m from person 1: beyond the 1 m gate
              Human(2.9, 0.0)]  # no velocity yet
    err = velocity_errors(tracks, truth_xy, truth_v)
    assert err.tolist() == pytest.approx([0.3])  # the nearer track takes person 0
    q = TrackingQuality.of([err, np.array([0.1, 0.5]), np.empty(0)])
    assert (q.samples, q.frames) == (3, 2)
    assert q.mean_mps == pytest.approx(0.3) and q.p95_mps == pytest.approx(0.48)
    assert TrackingQuality.of([np.empty(0)]).as_dict()["mean_mps"] is None


def test_library_fuses_the_raw_sequence_with_clearing_and_tracking(seq_raw):
    seq = read_sequence(seq_raw)
    params = CostmapParams()
    grid = path_grid(seq.robot[:, :2], params, 0.05)
    # The grid covers the path with the ranges and the widest margin, on whole cells.
    assert grid.origin_x <= -4.5 and grid.origin_x + grid.width * 0.05 >= ROBOT_V * 1.1 + 4.5
    assert grid.origin_x / 0.05 == pytest.approx(round(grid.origin_x / 0.05))
    fused = list(fuse_sequence(sequence_frames(seq, ground_truth_detector(seq)), params, grid))
    assert [f.name for f in fused] == seq.stems and [f.index for f in fused] == list(range(12))
    before, last = fused[TRUCK_MOVES - 1], fused[-1]
    assert before.semantic[cell(grid, TRUCK_BEFORE)] == 254
    assert before.semantic[cell(grid, TRUCK_AFTER)] != 254
    # The truck moved: rays to the floor cleared its old cells, its new ones are marked;
    # the rack stays; the person is tracked at about 1 m/s.
    assert last.semantic[cell(grid, TRUCK_BEFORE)] < 254
    assert last.semantic[cell(grid, TRUCK_AFTER)] == 254
    assert last.semantic[cell(grid, RACK)] == 254
    assert sum(f.update.cleared for f in fused[TRUCK_MOVES:]) > 0
    (person,) = last.humans
    assert person.vx == pytest.approx(1.0, abs=0.1) and abs(person.vy) < 0.1
    errors = [velocity_errors(f.observed, *truth_at(seq, f.index)) for f in fused]
    q = TrackingQuality.of(errors)
    assert q.samples == FRAMES - 1 and q.p95_mps < 0.1  # every frame after the first
    # The yielded costmaps are copies: the first frame's map is not the last one's.
    assert not np.array_equal(fused[0].semantic, last.semantic)


def test_cli_fuses_a_sequence_from_ground_truth_and_reports_the_tracking_error(seq_raw, tmp_path):
    out = tmp_path / "fused"
    r = subprocess.run([sys.executable, str(REPO / "tools" / "costmap.py"), "--sequence",
                        str(seq_raw), "--ground-truth", "--out", str(out)],
                       capture_output=True, text=True, cwd=REPO, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "tracking velocity error: mean 0.0" in r.stdout and "over 11 track-frames" in r.stdout
    summary = json.loads((out / "fused_fusion.json").read_text())
    assert summary["frames"] == FRAMES and len(summary["per_frame"]) == FRAMES
    assert summary["source"] == "ground truth" and summary["rolling"] is False
    tq = summary["tracking_velocity_error"]
    assert tq["samples"] == FRAMES - 1 and tq["p95_mps"] < 0.1
    assert summary["per_frame"][-1]["stem"] == "000011"
    sem = np.load(out / "fused_semantic_costs.npy")
    g = summary["grid"]
    assert sem.shape == (g["height"], g["width"])
    col = int(np.floor((RACK[0] - g["origin"][0]) / 0.05))  # as GridSpec.world_to_cell
    row = int(np.floor((RACK[1] - g["origin"][1]) / 0.05))
    assert sem[row, col] == 254
    assert (out / "fused_comparison.png").is_file() and (out / "fused_classic.yaml").is_file()


def test_cli_rolling_window_moves_by_whole_cells_with_the_robot(seq_raw, tmp_path, capsys):
    cli = load_cli()
    out = tmp_path / "rolling"
    assert cli.main(["--sequence", str(seq_raw), "--ground-truth", "--rolling", "--size", "3",
                     "3", "--resolution", "0.1", "--max-frames", "8", "--name", "r",
                     "--out", str(out)]) == 0
    summary = json.loads((out / "r_fusion.json").read_text())
    assert summary["frames"] == 8 and summary["grid"]["width"] == 30
    origins = np.array([f["origin"] for f in summary["per_frame"]])
    steps = (origins - origins[0]) / 0.1
    assert np.allclose(steps, np.round(steps)) and steps[-1, 0] >= 3  # 0.35 m driven
    for f in summary["per_frame"]:  # the robot sits in the window's centre cell
        assert int(np.floor((f["robot"][0] - f["origin"][0]) / 0.1)) == 15
    assert "tracking velocity error" in capsys.readouterr().out


def _swap_times(raw):
    p = raw / "sequence.json"
    d = json.loads(p.read_text())
    d["frames"][2]["t"], d["frames"][3]["t"] = d["frames"][3]["t"], d["frames"][2]["t"]
    p.write_text(json.dumps(d))


def _drop_pose(raw):
    (raw / "cameras" / "000004.json").unlink()


def _move_camera(raw):
    p = raw / "cameras" / "000005.json"
    d = json.loads(p.read_text())
    d["world_from_camera"][0][3] += 0.5
    p.write_text(json.dumps(d))


def _small_depth(raw):
    write_exr(raw / "depth" / "000003.exr", {"depth": np.full((60, 80), 4.0, np.float32)})


@pytest.mark.parametrize("edit, message", [
    (_swap_times, r"sequence\.json: frames out of time order: frame 000003"),
    (_drop_pose, r"cameras/000004\.json not found"),
    (_move_camera, r"cameras/000005\.json: world_from_camera differs"),
    (_small_depth, r"depth/000003\.exr: depth is 80x60 px but the camera .* is 160x120"),
])
def test_cli_bad_sequence_exits_2_naming_the_file(seq_raw, tmp_path, capsys, edit, message):
    raw = tmp_path / "raw"
    shutil.copytree(seq_raw, raw)
    edit(raw / "layout_0000")
    assert load_cli().main(["--sequence", str(raw), "--ground-truth",
                            "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err
    assert len(re.findall(message, err)) == 1, err


@pytest.mark.parametrize("args, message", [
    (["--stem", "000001"], "drop --stem"),
    (["--ground-truth", "somewhere"], "without a folder"),
    (["--rolling", "--origin", "0", "0"], "drop --origin"),
])
def test_cli_sequence_option_conflicts_exit_2(seq_raw, tmp_path, capsys, args, message):
    argv = ["--sequence", str(seq_raw), "--out", str(tmp_path)]
    argv += args if "--ground-truth" in args else ["--ground-truth", *args]
    with pytest.raises(SystemExit) as e:
        load_cli().parse_args(argv)
    assert e.value.code == 2 and message in capsys.readouterr().err


def test_cli_sequence_from_a_run_uses_its_detections(seq_raw, tmp_path, monkeypatch):
    """--run: each frame's image goes through the run's predictor; perfect predictions
    labelling by their masks give the ground truth's costmaps."""
    monkeypatch.setattr(riskmap.engine.predictor, "RunPredictor", FakePredictor)
    cli = load_cli()
    common = ["--sequence", str(seq_raw), "--max-frames", "6", "--resolution", "0.1"]
    assert cli.main([*common, "--run", str(tmp_path / "run"), "--out", str(tmp_path / "r"),
                     "--set", "labels.method=mask"]) == 0
    assert cli.main([*common, "--ground-truth", "--out", str(tmp_path / "g")]) == 0
    run = json.loads((tmp_path / "r" / "fused_fusion.json").read_text())
    assert run["source"] == "run (score >= 0.5)"
    assert run["tracking_velocity_error"]["samples"] == 5
    got, want = (np.load(tmp_path / d / "fused_semantic_costs.npy") for d in ("r", "g"))
    assert np.array_equal(got, want) and (got == 254).any()
