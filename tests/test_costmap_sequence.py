"""``tools/costmap.py --sequence``: a synthetic raw sequence (a camera 4 m above the floor
looking down, driving +x; a rack, a lift truck that moves, a person walking at 1 m/s) fused
over time, world-fixed and rolling; the tracker's velocity error; bad input exits 2."""

import json
import re
import shutil

import numpy as np
import pytest
from inprocess import load_tool, run_tool
from scenes import FRAMES, RACK, ROBOT_V, TRUCK_AFTER, TRUCK_BEFORE, TRUCK_MOVES, write_sequence

import riskmap.engine.predictor
from riskmap.costmap.params import CostmapParams
from riskmap.costmap.pipeline.drive import fuse_drive, fuse_sequence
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
from riskmap.experiments.costmap_table import fused_drive

COSTMAP = "tools/costmap.py"


@pytest.fixture(scope="module")
def seq_raw(tmp_path_factory):
    return write_sequence(tmp_path_factory.mktemp("seq") / "raw" / "layout_0000").parent


CATEGORIES = {1: ("rack", "static"), 2: ("lift truck", "dynamic"), 3: ("human", "human")}


class FakePredictor:
    """RunPredictor's interface: the pass indices that scenes.write_sequence put into the
    image's blue channel, as perfect predictions."""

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


def test_table3_drive_fuses_each_map_as_the_one_drive_path(seq_raw, tmp_path):
    """Table 3's drive (the truth's map and each run's from the same frames) yields, frame by
    frame, the maps that fuse_sequence makes of each detector's frames alone, and its truth's
    last map is the one tools/costmap.py --sequence --ground-truth writes (fuse_drive)."""
    seq = read_sequence(seq_raw / "layout_0000")
    params = CostmapParams()
    truth = ground_truth_detector(seq)
    static_only = lambda paths: [d for d in truth(paths) if d.safety == "static"]
    drive = [(d.k, d.truth.semantic.copy(), d.truth.classic.copy(), d.maps["run"].semantic.copy(),
              d.detections["run"]) for d in fused_drive(seq.raw, {"run": static_only}, params)]
    assert [k for k, *_ in drive] == list(range(FRAMES))
    grid = path_grid(seq.robot[:, :2], params, 0.05)
    alone_truth = fuse_sequence(sequence_frames(seq, truth), params.for_ground_truth(), grid)
    alone_run = fuse_sequence(sequence_frames(seq, static_only), params, grid)
    for (k, semantic, classic, run, dets), t, r in zip(drive, alone_truth, alone_run,
                                                       strict=True):
        assert np.array_equal(semantic, t.semantic) and np.array_equal(classic, t.classic), k
        assert np.array_equal(run, r.semantic), k
        assert [d.safety for d in dets] == [d.safety for d in r.detections] == ["static"]
    # the run misses the truck and the person: its map differs, so the check is not vacuous
    assert not np.array_equal(drive[-1][1], drive[-1][3])
    paths = fuse_drive(params, tmp_path / "fused", sequence=seq.raw)
    assert np.array_equal(np.load(paths["semantic_costs"]), drive[-1][1])


def test_cli_fuses_a_sequence_from_ground_truth_and_reports_the_tracking_error(seq_raw, tmp_path):
    out = tmp_path / "fused"
    r = run_tool(COSTMAP, "--sequence", seq_raw, "--ground-truth", "--out", out)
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
    assert "warning" not in r.stderr


def test_a_drive_that_marks_nothing_warns_with_the_ranges_to_set(seq_raw, tmp_path):
    # a camera 4 m above the floor: with a 1 m marking range no point marks anything
    r = run_tool(COSTMAP, "--sequence", seq_raw, "--ground-truth", "--out", tmp_path,
                 "--set", "obstacle_max_range=1", "--max-frames", "3")
    assert r.returncode == 0, r.stderr
    warning = [line for line in r.stderr.splitlines() if line.startswith("warning:")]
    assert len(warning) == 1 and "obstacle_max_range (1 m" in warning[0], r.stderr
    assert "--set obstacle_max_range=8" in warning[0] and "costmap.yaml" in warning[0]


def test_cli_rolling_window_moves_by_whole_cells_with_the_robot(seq_raw, tmp_path, capsys):
    cli = load_tool(COSTMAP)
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
    assert load_tool(COSTMAP).main(["--sequence", str(raw), "--ground-truth",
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
        load_tool(COSTMAP).parse_args(argv)
    assert e.value.code == 2 and message in capsys.readouterr().err


def test_cli_sequence_from_a_run_uses_its_detections(seq_raw, tmp_path, monkeypatch):
    """--run: each frame's image goes through the run's predictor; perfect predictions
    labelling by their masks give the ground truth's costmaps."""
    monkeypatch.setattr(riskmap.engine.predictor, "RunPredictor", FakePredictor)
    cli = load_tool(COSTMAP)
    common = ["--sequence", str(seq_raw), "--max-frames", "6", "--resolution", "0.1"]
    assert cli.main([*common, "--run", str(tmp_path / "run"), "--out", str(tmp_path / "r"),
                     "--set", "labels.method=mask"]) == 0
    assert cli.main([*common, "--ground-truth", "--out", str(tmp_path / "g")]) == 0
    run = json.loads((tmp_path / "r" / "fused_fusion.json").read_text())
    assert run["source"] == "run (score >= 0.5)"
    assert run["tracking_velocity_error"]["samples"] == 5
    got, want = (np.load(tmp_path / d / "fused_semantic_costs.npy") for d in ("r", "g"))
    assert np.array_equal(got, want) and (got == 254).any()
