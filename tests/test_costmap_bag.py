"""ROS 2 bags: fused costmaps written and read back, a raw sequence folder exported and read
back frame for frame, conventions (REP 103 optical frame, OccupancyGrid order) and errors."""

import json
import math

import cv2
import imageio.v2 as imageio
import numpy as np
import pytest
import yaml
from inprocess import load_tool
from mcap_ros2.reader import read_ros2_messages
from PIL import Image
from rosbags.rosbag2 import Reader, Writer

from riskmap.costmap.costs import translate_to_occupancy
from riskmap.costmap.fusion import FusionError
from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.io.bag import (
    CLASSIC_TOPIC,
    DEFAULT_START_NS,
    LINK_FROM_OPTICAL,
    SEMANTIC_TOPIC,
    TYPESTORE,
    BagError,
    CostmapBagWriter,
    Topics,
    export_sequence_bag,
    matrix_from_quaternion,
    quaternion_from_matrix,
    read_costmap_bag,
    read_pose_bag,
    read_rgbd_bag,
    write_costmap_bag,
)
from riskmap.costmap.labels import Observation, observe
from riskmap.costmap.params import CostmapParams, apply_overrides
from riskmap.costmap.pipeline.drive import (
    RgbdFrame,
    frame_points,
    fuse_sequence,
    fuse_to_sinks,
)
from riskmap.costmap.pipeline.sequence import sequence_frames
from riskmap.costmap.types import CostmapFrame, Detection, Human
from riskmap.data.exr import read_depth, write_exr
from riskmap.data.sequence import SequenceError, read_sequence
from riskmap.utils.atomic import write_json


def _camera_rotation(yaw, pitch_deg=-5.0):
    """4x4 world-from-camera rotation (OpenCV axes) of a camera looking along ``yaw``,
    pitched down by -pitch_deg: the renderer's convention, built independently here."""
    fwd = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    left = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    p = math.radians(pitch_deg)
    z = math.cos(p) * fwd + math.sin(p) * np.array([0, 0, 1.0])  # optical axis
    x = -left  # image right
    y = np.cross(z, x)  # image down
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = x, y, z
    return T


def make_sequence(raw, n=4, w=32, h=24, fps=10.0, seed=0):
    """A raw sequence folder as the renderer writes it (sequence.json, images, depth EXR,
    camera files), with random pixels, depth with holes and a robot driving a curve."""
    rng = np.random.default_rng(seed)
    K = [[30.0, 0.0, (w - 1) / 2], [0.0, 31.0, (h - 1) / 2], [0.0, 0.0, 1.0]]
    frames = []
    for k in range(n):
        stem = f"{k:06d}"
        t = k / fps
        x, y, yaw = 1.0 + 0.1 * k, 2.0 + 0.02 * k * k, 0.3 + 0.05 * k
        T = _camera_rotation(yaw)
        T[:3, 3] = (x + 0.1 * math.cos(yaw), y + 0.1 * math.sin(yaw), 1.2)
        rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        (raw / "images").mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(raw / "images" / f"{stem}.png"), rgb[..., ::-1])
        depth = rng.uniform(0.5, 8.0, (h, w)).astype(np.float32)
        depth[rng.random((h, w)) < 0.1] = np.inf
        (raw / "depth").mkdir(exist_ok=True)
        write_exr(raw / "depth" / f"{stem}.exr", {"depth": depth})
        write_json(raw / "cameras" / f"{stem}.json",
                   {"width": w, "height": h, "K": K, "world_from_camera": T.tolist()})
        frames.append({"stem": stem, "frame": k, "t": t, "robot": {"x": x, "y": y, "yaw": yaw},
                       "camera_file": f"cameras/{stem}.json", "world_from_camera": T.tolist()})
    write_json(raw / "sequence.json", {"fps": fps, "num_frames": n, "frames": frames})
    write_json(raw / "scene.json", {"instances": {}, "people": {}})
    return frames


@pytest.fixture
def sequence(tmp_path):
    raw = tmp_path / "layout_0000"
    frames = make_sequence(raw)
    return raw, frames


def test_optical_frame_rotation_is_rep103():
    # camera_link x forward, y left, z up; optical z forward, x right, y down.
    R = LINK_FROM_OPTICAL[:3, :3]
    assert np.allclose(R @ [0, 0, 1], [1, 0, 0])  # optical z = link x (forward)
    assert np.allclose(R @ [1, 0, 0], [0, -1, 0])  # optical x = right = -link y
    assert np.allclose(R @ [0, 1, 0], [0, 0, -1])  # optical y = down = -link z
    assert np.allclose(quaternion_from_matrix(R), (-0.5, 0.5, -0.5, 0.5))


def test_quaternion_round_trip():
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.normal(size=4)
        R = matrix_from_quaternion(*q)
        assert np.allclose(matrix_from_quaternion(*quaternion_from_matrix(R)), R, atol=1e-12)


def _frames(n=3):
    rng = np.random.default_rng(7)
    out = []
    for k in range(n):
        # a rolling window: the origin moves with the robot
        grid = GridSpec(40, 30, 0.05, -1.0 + 0.05 * k, -0.75)
        sem = rng.integers(0, 256, grid.shape, dtype=np.uint8)
        sem[0, :3] = (0, 254, 255)
        cla = rng.integers(0, 256, grid.shape, dtype=np.uint8)
        out.append(CostmapFrame(0.1 * k, grid, sem, cla, (0.05 * k, 0.0, 0.2 * k),
                                (Human(0.5, 0.2 * k, 1.0, 0.0, track_id=1),)))
    return out


def test_costmap_bag_reads_back_to_the_same_grids(tmp_path):
    frames = _frames()
    bag = write_costmap_bag(tmp_path / "costmaps", frames)
    assert (bag / "metadata.yaml").is_file()
    for topic, attr in ((SEMANTIC_TOPIC, "semantic"), (CLASSIC_TOPIC, "classic")):
        msgs = read_costmap_bag(bag, topic)
        assert len(msgs) == len(frames)
        for m, f in zip(msgs, frames):
            assert m.frame_id == "map"
            assert m.stamp_ns == DEFAULT_START_NS + round(f.t_s * 1e9)
            assert m.grid == f.grid
            assert np.array_equal(m.occupancy, translate_to_occupancy(getattr(f, attr)))
    # Nav2's translation: row-major from the origin, 0 -> 0, 254 -> 100, 255 -> -1
    first = read_costmap_bag(bag, SEMANTIC_TOPIC)[0].occupancy
    assert list(first[0, :3]) == [0, 100, -1]
    poses = read_pose_bag(bag)
    assert np.allclose([p for _, p in poses], [f.robot for f in frames], atol=1e-12)


def test_costmap_bag_replaces_an_old_bag_and_leaves_no_temp(tmp_path):
    out = tmp_path / "costmaps"
    write_costmap_bag(out, _frames(2))
    write_costmap_bag(out, _frames(3))
    assert len(read_costmap_bag(out)) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["costmaps"]


def test_costmap_bag_refuses_frames_out_of_time_order(tmp_path):
    frames = _frames(2)
    with pytest.raises(BagError, match="times must increase"):
        write_costmap_bag(tmp_path / "bad", frames[::-1])
    assert not any(tmp_path.iterdir())  # nothing half-written left


@pytest.mark.parametrize("encoding", ["32FC1", "16UC1"])
def test_exported_sequence_reads_back_to_the_same_frames(tmp_path, sequence, encoding):
    raw, records = sequence
    bag = export_sequence_bag(raw, tmp_path / "walk", depth_encoding=encoding)
    frames = read_rgbd_bag(bag)
    assert len(frames) == len(records)
    for f, r in zip(frames, records):
        stem = r["stem"]
        cam = json.loads((raw / "cameras" / f"{stem}.json").read_text())
        assert f.t_s == pytest.approx(r["t"], abs=1e-9)
        rgb = cv2.imread(str(raw / "images" / f"{stem}.png"))[..., ::-1]
        assert np.array_equal(f.rgb, rgb)
        assert np.array_equal(f.image_bgr, rgb[..., ::-1])
        depth = read_depth(raw / "depth" / f"{stem}.exr")
        if encoding == "32FC1":
            assert np.array_equal(f.depth, depth)  # exact, inf kept
        else:
            ok = np.isfinite(depth)
            assert np.all(np.isinf(f.depth[~ok]))
            assert np.abs(f.depth[ok] - depth[ok]).max() <= 0.0005 + 1e-6  # mm rounding
        assert np.array_equal(f.camera.K, np.array(cam["K"]))
        assert (f.camera.width, f.camera.height) == (cam["width"], cam["height"])
        assert np.allclose(f.camera.world_from_camera, np.array(cam["world_from_camera"]),
                           atol=1e-9)
        want = (r["robot"]["x"], r["robot"]["y"], r["robot"]["yaw"])
        assert f.robot.as_tuple() == pytest.approx(want)


def test_camera_pose_from_a_pose_topic_and_tf_interpolation(tmp_path, sequence):
    raw, records = sequence
    bag = export_sequence_bag(raw, tmp_path / "walk")
    # Rewrite the bag: the optical frame's pose on a PoseStamped topic, the tf tree dropped.
    out = tmp_path / "posed"
    with Reader(bag) as r, Writer(out, version=9) as w:
        conns = {}
        for c in r.connections:
            if c.topic != "/tf":
                conns[c.id] = w.add_connection(c.topic, c.msgtype, typestore=TYPESTORE)
        pose_c = w.add_connection("/camera/pose", "geometry_msgs/msg/PoseStamped",
                                  typestore=TYPESTORE)
        for c, t, raw_msg in r.messages():
            if c.id in conns:
                w.write(conns[c.id], t, raw_msg)
        T_ = TYPESTORE.types
        # only every other pose: the frames between are interpolated (slerp + linear)
        for rec in records[::2] + ([records[-1]] if len(records) % 2 == 0 else []):
            T = np.array(rec["world_from_camera"])
            stamp = DEFAULT_START_NS + round(rec["t"] * 1e9)
            q = quaternion_from_matrix(T[:3, :3])
            msg = T_["geometry_msgs/msg/PoseStamped"](
                header=T_["std_msgs/msg/Header"](
                    stamp=T_["builtin_interfaces/msg/Time"](sec=stamp // 10**9,
                                                            nanosec=stamp % 10**9),
                    frame_id="map"),
                pose=T_["geometry_msgs/msg/Pose"](
                    position=T_["geometry_msgs/msg/Point"](x=T[0, 3], y=T[1, 3], z=T[2, 3]),
                    orientation=T_["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2],
                                                                   w=q[3])))
            w.write(pose_c, stamp, TYPESTORE.serialize_cdr(msg, msg.__msgtype__))
    with pytest.raises(BagError, match="no transform from frame 'camera_color_optical_frame'"):
        read_rgbd_bag(out)
    frames = read_rgbd_bag(out, pose_topic="/camera/pose")
    assert frames[0].robot is None  # no base_link in this bag
    for f, rec in zip(frames, records):
        T = np.array(rec["world_from_camera"])
        # sampled poses exact; interpolated ones within the curve's deviation from a chord
        assert np.allclose(f.camera.world_from_camera, T, atol=0.02)
    assert np.allclose(frames[0].camera.world_from_camera,
                       np.array(records[0]["world_from_camera"]), atol=1e-9)


def test_missing_topic_names_the_topic_and_the_bag(tmp_path, sequence):
    raw, _ = sequence
    bag = export_sequence_bag(raw, tmp_path / "walk")
    with pytest.raises(BagError) as e:
        read_rgbd_bag(bag, Topics(depth="/camera/depth/image_rect_raw"))
    msg = str(e.value)
    assert "/camera/depth/image_rect_raw" in msg and str(bag) in msg
    assert "/camera/aligned_depth_to_color/image_raw" in msg  # lists what the bag has
    with pytest.raises(BagError, match="no topic /missing/pose"):
        read_rgbd_bag(bag, pose_topic="/missing/pose")
    with pytest.raises(BagError, match="is sensor_msgs/msg/CameraInfo, expected"):
        read_rgbd_bag(bag, Topics(rgb="/camera/color/camera_info"))
    with pytest.raises(BagError, match="not found"):
        read_rgbd_bag(tmp_path / "nope")


def test_mismatched_camera_info_is_refused(tmp_path, sequence):
    raw, records = sequence
    cam = raw / "cameras" / f"{records[1]['stem']}.json"
    data = json.loads(cam.read_text())
    data["width"] = 64
    write_json(cam, data)
    with pytest.raises(SequenceError, match="a sequence has one camera"):
        export_sequence_bag(raw, tmp_path / "walk")
    assert not (tmp_path / "walk").exists()


def test_image_and_camera_of_different_sizes_are_refused(tmp_path, sequence):
    raw, records = sequence
    small = np.zeros((10, 12, 3), np.uint8)
    cv2.imwrite(str(raw / "images" / f"{records[2]['stem']}.png"), small)
    with pytest.raises(BagError, match=r"frame 000002 .*image 12x10.* disagree"):
        export_sequence_bag(raw, tmp_path / "walk")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["layout_0000"]


def test_frames_out_of_time_order_are_refused(tmp_path, sequence):
    raw, _ = sequence
    seq = json.loads((raw / "sequence.json").read_text())
    seq["frames"][1]["t"], seq["frames"][2]["t"] = seq["frames"][2]["t"], seq["frames"][1]["t"]
    write_json(raw / "sequence.json", seq)
    with pytest.raises(SequenceError, match="sequence.json: frames out of time order"):
        export_sequence_bag(raw, tmp_path / "walk")


def test_unsorted_stamps_in_a_bag_are_refused(tmp_path, sequence):
    raw, _ = sequence
    bag = export_sequence_bag(raw, tmp_path / "walk")
    out = tmp_path / "shuffled"
    with Reader(bag) as r, Writer(out, version=9) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=TYPESTORE)
                 for c in r.connections}
        msgs = list(r.messages())
        rgb = [m for m in msgs if m[0].topic == Topics().rgb]
        rest = [m for m in msgs if m[0].topic != Topics().rgb]
        # the bag orders by receive time: frame 1's image arrives first, then frame 0's
        swapped = [(rgb[0][0], rgb[0][1], rgb[1][2]), (rgb[1][0], rgb[1][1], rgb[0][2])]
        for c, t, data in rest + swapped + rgb[2:]:
            w.write(conns[c.id], t, data)
    with pytest.raises(BagError, match=r"/camera/color/image_raw: header stamps out of time"):
        read_rgbd_bag(out)


def test_a_bag_in_an_unknown_format_gives_a_clear_error(tmp_path):
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "metadata.yaml").write_text("not: a bag\n")
    with pytest.raises(BagError, match="unreadable"):
        read_rgbd_bag(tmp_path / "junk")


def _rewrite(bag, out, edit):
    """Copy a bag, passing each deserialized message of a topic through ``edit(topic, msg)``."""
    with Reader(bag) as r, Writer(out, version=9) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=TYPESTORE)
                 for c in r.connections}
        for c, t, data in r.messages():
            msg = edit(c.topic, TYPESTORE.deserialize_cdr(data, c.msgtype))
            w.write(conns[c.id], t, TYPESTORE.serialize_cdr(msg, c.msgtype))
    return out


def test_camera_info_of_another_camera_is_refused(tmp_path, sequence):
    raw, _ = sequence
    bag = export_sequence_bag(raw, tmp_path / "walk")

    def wider(topic, msg):
        if topic == Topics().info:
            msg.width = 64
        return msg

    with pytest.raises(BagError) as e:
        read_rgbd_bag(_rewrite(bag, tmp_path / "wide", wider))
    assert "camera_info topic /camera/color/camera_info is for a 64x24 px camera" in str(e.value)
    assert str(tmp_path / "wide") in str(e.value)


def test_depth_in_another_frame_is_refused(tmp_path, sequence):
    raw, _ = sequence
    bag = export_sequence_bag(raw, tmp_path / "walk")

    def other_frame(topic, msg):
        if topic == Topics().depth:
            msg.header.frame_id = "camera_depth_optical_frame"
        return msg

    with pytest.raises(BagError, match="is not registered to colour topic"):
        read_rgbd_bag(_rewrite(bag, tmp_path / "depth", other_frame))


def test_bgr8_and_padded_rows_decode_to_the_same_rgb(tmp_path, sequence):
    raw, _ = sequence
    bag = export_sequence_bag(raw, tmp_path / "walk")
    want = [f.rgb for f in read_rgbd_bag(bag)]

    def bgr_padded(topic, msg):
        if topic == Topics().rgb:
            img = np.asarray(msg.data).reshape(msg.height, msg.width, 3)[..., ::-1]
            pad = np.zeros((msg.height, msg.width * 3 + 4), np.uint8)
            pad[:, :msg.width * 3] = img.reshape(msg.height, -1)
            msg.encoding, msg.step, msg.data = "bgr8", msg.width * 3 + 4, pad.ravel()
        return msg

    got = [f.rgb for f in read_rgbd_bag(_rewrite(bag, tmp_path / "bgr", bgr_padded))]
    assert all(np.array_equal(a, b) for a, b in zip(got, want))


def test_exported_bag_fuses_to_the_same_costmaps_as_the_raw_folder(tmp_path):
    raw = tmp_path / "layout_0000"
    make_sequence(raw, n=5, w=64, h=48)
    bag = export_sequence_bag(raw, tmp_path / "walk")
    mask = np.zeros((48, 64), bool)
    mask[10:30, 20:40] = True
    dets = [Detection(mask, "static"), Detection(~mask, "dynamic")]
    params = CostmapParams()
    grid = GridSpec.centred(1.5, 2.2, 12.0, 12.0, 0.05)
    from_raw = sequence_frames(read_sequence(raw), lambda paths: dets)
    from_bag = (RgbdFrame(f.t_s, dets, f.depth, f.camera, f.robot, str(k))
                for k, f in enumerate(read_rgbd_bag(bag)))
    a = list(fuse_sequence(from_raw, params, grid))
    b = list(fuse_sequence(from_bag, params, grid))
    assert len(a) == len(b) == 5
    assert a[-1].update.marked or any(x.update.marked for x in a)  # the frames mark cells
    for x, y in zip(a, b):
        assert x.t_s == pytest.approx(y.t_s, abs=1e-9)
        assert np.array_equal(x.semantic, y.semantic)
        assert np.array_equal(x.classic, y.classic)


# ---------------------------------------------------------------------------- the CLI

COSTMAP = "tools/costmap.py"


class BoxPredictor:
    """A stand-in for a trained run: the same static box in every image."""

    def __init__(self, run, score_thresh=0.5, operating_points=None):
        self.run = run

    def predict_safety(self, image_bgr):
        mask = np.zeros(image_bgr.shape[:2], bool)
        mask[8:40, 16:48] = True
        return [{"safety": "static", "mask": mask, "score": 0.9, "cls": "rack",
                 "box": [16, 8, 48, 40]}]


@pytest.fixture
def cli(monkeypatch):
    monkeypatch.setattr("riskmap.engine.predictor.RunPredictor", BoxPredictor)
    return load_tool(COSTMAP)


def test_cli_sequence_and_its_exported_bag_give_the_same_costmap_bags(tmp_path, cli, capsys):
    raw = tmp_path / "raw" / "layout_0000"
    make_sequence(raw, n=5, w=64, h=48)
    a, b = tmp_path / "a", tmp_path / "b"
    common = ["--run", str(tmp_path / "run"), "--score-thresh", "0", "--resolution", "0.1"]
    assert cli.main(["--sequence", str(raw.parent), *common, "--out", str(a),
                     "--rosbag", str(a / "costmaps"), "--video", str(a / "walk.mp4"),
                     "--strip", str(a / "strip.png"), "--strip-count", "3",
                     "--export-rosbag", str(a / "camera")]) == 0
    out = capsys.readouterr().out
    assert f"rosbag: {a / 'costmaps'}" in out and f"video: {a / 'walk.mp4'}" in out
    assert f"strip: {a / 'strip.png'}" in out
    strip = np.asarray(Image.open(a / "strip.png"))
    assert strip.shape[1] > strip.shape[0]  # three columns side by side
    assert cli.main(["--from-rosbag", str(a / "camera"), *common, "--out", str(b),
                     "--rosbag", str(b / "costmaps")]) == 0
    for topic in (SEMANTIC_TOPIC, CLASSIC_TOPIC):
        ga, gb = read_costmap_bag(a / "costmaps", topic), read_costmap_bag(b / "costmaps", topic)
        assert len(ga) == len(gb) == 5
        assert any((m.occupancy == 100).any() for m in ga)  # the box was fused
        for x, y in zip(ga, gb):
            assert x.stamp_ns == y.stamp_ns and x.grid == y.grid
            assert np.array_equal(x.occupancy, y.occupancy)
    # the bag's last semantic map is the map the tool saved
    last = np.load(a / "fused_semantic_costs.npy")
    assert np.array_equal(translate_to_occupancy(last),
                          read_costmap_bag(a / "costmaps")[-1].occupancy)
    poses = read_pose_bag(b / "costmaps")
    assert len(poses) == 5
    reader = imageio.get_reader(a / "walk.mp4", format="FFMPEG")
    try:
        assert reader.count_frames() == 5
        assert tuple(reader.get_meta_data()["size"]) == (1280, 720)
    finally:
        reader.close()


def test_cli_bag_errors_exit_2_naming_the_topic(tmp_path, cli, capsys):
    raw = tmp_path / "raw" / "layout_0000"
    make_sequence(raw, n=2)
    bag = export_sequence_bag(raw, tmp_path / "camera")
    code = cli.main(["--from-rosbag", str(bag), "--run", str(tmp_path / "run"),
                     "--depth-topic", "/camera/depth/image_rect_raw", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: bag ") and "Traceback" not in err
    assert "no topic /camera/depth/image_rect_raw" in err and "--depth-topic" in err


@pytest.mark.parametrize("args, message", [
    (["--from-rosbag", "b", "--ground-truth"], "--from-rosbag needs --run"),
    (["--from-rosbag", "b", "--run", "r", "--sequence", "s"], "give one"),
    (["--from-rosbag", "b", "--run", "r", "--export-rosbag", "o"], "a bag already"),
    (["--run", "r", "--image", "i", "--depth", "d", "--camera", "c", "--rosbag", "o"],
     "need --sequence"),
])
def test_cli_bag_option_conflicts_exit_2(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as e:
        load_tool(COSTMAP).parse_args([*args, "--out", str(tmp_path)])
    assert e.value.code == 2 and message in capsys.readouterr().err


def test_max_frames_reads_the_first_frames_only(tmp_path):
    raw = tmp_path / "layout_0000"
    records = make_sequence(raw, n=6, fps=0.5)  # 2 s apart: beyond the 1 s read-ahead
    bag = export_sequence_bag(raw, tmp_path / "walk")
    # frames 4 and 5 swapped: a full read refuses the bag, the first two never get there
    out = tmp_path / "late_swap"
    with Reader(bag) as r, Writer(out, version=9) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=TYPESTORE)
                 for c in r.connections}
        msgs = list(r.messages())
        rgb = [m for m in msgs if m[0].topic == Topics().rgb]
        swapped = [(rgb[4][0], rgb[4][1], rgb[5][2]), (rgb[5][0], rgb[5][1], rgb[4][2])]
        for c, t, data in [m for m in msgs if m[0].topic != Topics().rgb] + rgb[:4] + swapped:
            w.write(conns[c.id], t, data)
    with pytest.raises(BagError, match="out of time order"):
        read_rgbd_bag(out)
    frames = read_rgbd_bag(out, max_frames=2)
    assert [f.t_s for f in frames] == pytest.approx([r["t"] for r in records[:2]])
    assert np.allclose(frames[1].camera.world_from_camera, records[1]["world_from_camera"])


# ---------------------------------------------------------------------------- points for Nav2


class PointsSink:
    """A sink that keeps what each frame carries (``needs_points`` as given)."""

    def __init__(self, needs_points):
        self.needs_points = needs_points
        self.points, self.path = [], None

    def add(self, frame):
        self.points.append(None if frame.points is None
                           else {k: v.copy() for k, v in frame.points.items()})

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        pass


def _cloud_xyz(msg) -> np.ndarray:
    """(N, 3) float32 of a decoded PointCloud2 of x, y, z float32 (checked)."""
    assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == [
        ("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1)]  # 7 = PointField.FLOAT32
    assert (msg.height, msg.point_step, msg.row_step) == (1, 12, 12 * msg.width)
    assert not msg.is_bigendian and msg.is_dense
    return np.frombuffer(bytes(msg.data), "<f4").reshape(msg.width, 3)


def test_the_bag_carries_each_class_s_points_as_pointcloud2(tmp_path):
    """A short drive with a static box and a person, written with the costmap bag writer and
    read back by mcap_ros2 (a reader this project does not write): on /riskmap/<class>/points
    and /riskmap/all/points one PointCloud2 per frame in ``map`` at the frame's stamp, with
    the frame's own labelled points (float32), default = the obstacle points no class
    labels; without a sink that asks for them no frame carries points (no work)."""
    raw = tmp_path / "layout_0000"
    make_sequence(raw, n=3, w=64, h=48)
    box = np.zeros((48, 64), bool)
    box[10:24, 20:40] = True
    person = np.zeros((48, 64), bool)
    person[4:20, 44:58] = True
    dets = [Detection(box, "static"), Detection(person, "human")]
    params = apply_overrides(CostmapParams(), ["labels.method=mask"])
    grid = GridSpec.centred(1.5, 2.2, 12.0, 12.0, 0.05)
    seq = read_sequence(raw)
    blind = PointsSink(False)
    fuse_to_sinks(sequence_frames(seq, lambda paths: dets), params, grid, [blind])
    assert blind.points == [None] * 3
    bag, wants = CostmapBagWriter(tmp_path / "bag"), PointsSink(True)
    fuse_to_sinks(sequence_frames(seq, lambda paths: dets), params, grid, [bag, wants])
    # what each frame's detections label, from the frame itself
    expect = []
    for fr in sequence_frames(seq, lambda paths: dets):
        obs = observe(fr.detections, fr.depth, fr.camera, params)
        lab = dict(obs.labelled)
        taken = np.zeros(len(obs.obstacles), bool)
        for pts in lab.values():
            taken |= (obs.obstacles[:, None, :] == pts[None]).all(-1).any(-1)
        expect.append({"all": obs.obstacles, "static": lab["static"], "human": lab["human"],
                       "dynamic": np.empty((0, 3)), "default": obs.obstacles[~taken]})
    assert all(len(e["static"]) and len(e["human"]) and len(e["default"]) for e in expect)
    got: dict[str, list] = {}
    (mcap,) = (tmp_path / "bag").glob("*.mcap")
    for m in read_ros2_messages(str(mcap), topics=[f"/riskmap/{k}/points" for k in expect[0]]):
        assert m.channel.message_encoding == "cdr"
        assert m.schema.name == "sensor_msgs/msg/PointCloud2"
        got.setdefault(m.channel.topic.split("/")[2], []).append(m)
    assert sorted(got) == sorted(expect[0]) == sorted(set(params.classes) | {"all"})
    for name, msgs in got.items():
        assert len(msgs) == 3, name
        for k, m in enumerate(msgs):
            stamp = DEFAULT_START_NS + round(seq.times[k] * 1e9)
            h = m.ros_msg.header
            assert (h.frame_id, h.stamp.sec * 10**9 + h.stamp.nanosec) == ("map", stamp)
            assert m.log_time_ns == stamp
            xyz = _cloud_xyz(m.ros_msg)
            assert np.array_equal(xyz, expect[k][name].astype(np.float32)), (name, k)
            assert np.array_equal(xyz, wants.points[k][name].astype(np.float32))
    # the grids are still there, one per frame
    assert len(read_costmap_bag(tmp_path / "bag")) == 3


def test_cli_drive_writes_the_nav2_file_of_its_map_and_the_points(tmp_path, cli, capsys):
    """--nav2-params beside a drive on a static map: the file has the map the drive made
    (width/height its size rounded up to whole metres, origin_x/y its origin); --rosbag
    carries the points the file's obstacle layers subscribe to."""
    raw = tmp_path / "raw" / "layout_0000"
    make_sequence(raw, n=2, w=64, h=48)
    out = tmp_path / "out"
    assert cli.main(["--sequence", str(raw.parent), "--run", str(tmp_path / "run"),
                     "--score-thresh", "0", "--resolution", "0.1", "--out", str(out),
                     "--rosbag", str(out / "costmaps"), "--nav2-params",
                     str(out / "nav2.yaml")]) == 0
    assert f"nav2_params: {out / 'nav2.yaml'}" in capsys.readouterr().out
    grid = read_costmap_bag(out / "costmaps")[-1].grid
    ros = yaml.safe_load((out / "nav2.yaml").read_text())["semantic_costmap"][
        "semantic_costmap"]["ros__parameters"]
    assert ros["rolling_window"] is False
    assert (ros["width"], ros["height"]) == (math.ceil(grid.width * 0.1 - 1e-9),
                                             math.ceil(grid.height * 0.1 - 1e-9))
    assert (ros["origin_x"], ros["origin_y"]) == pytest.approx((grid.origin_x, grid.origin_y))
    topics = {ros["semantic_static"]["static_obstacles"]["depth"]["topic"],
              ros["semantic_default"]["default_obstacles"]["depth"]["topic"]}
    (mcap,) = (out / "costmaps").glob("*.mcap")
    static = [m.ros_msg.width for m in read_ros2_messages(str(mcap), topics=sorted(topics))
              if m.channel.topic == "/riskmap/static/points"]
    assert len(static) == 2 and all(static)  # the box's points, in each frame


def test_frame_points_classes_default_and_track_labelled_points():
    """frame_points: each class its labelled points, default the obstacle points no safety
    class labels (a detection without a class's included), the human class the points a
    tracked person labelled, at the middle of the height band."""
    every = np.array([[1.0, 0.0, 0.5], [2.0, 0.0, 0.6], [3.0, 0.0, 0.7], [4.0, 0.0, 0.8]])
    obs = Observation(every, [("static", every[:1]), (None, every[1:2]), ("human", every[2:3])],
                      [], (0.0, 0.0))
    track = np.array([[4.0, 0.0]])
    params = CostmapParams()
    pts = frame_points(obs, track, params)
    assert sorted(pts) == sorted([*params.classes, "all"])
    assert np.array_equal(pts["all"], every)
    assert np.array_equal(pts["static"], every[:1]) and len(pts["dynamic"]) == 0
    assert np.array_equal(pts["default"], every[[1, 3]])
    band = (params.min_height + params.max_height) / 2
    assert np.array_equal(pts["human"], [[3.0, 0.0, 0.7], [4.0, 0.0, band]])
    assert np.array_equal(frame_points(obs, None, params)["human"], every[2:3])
    with pytest.raises(FusionError, match="update_frame"):
        frame_points(None, None, params)
