"""RGB-D camera recordings and costmap bags in, and the renderer's raw sequence folders
exported to such recordings (frames and topics as in :mod:`riskmap.costmap.io.bag`)."""

from __future__ import annotations

import contextlib
import logging
import math
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader, ReaderError

from riskmap.costmap.geometry import Camera, GridSpec
from riskmap.costmap.io.bag.conventions import (
    BASE_FRAME,
    CAMERA_LINK_FRAME,
    DEFAULT_START_NS,
    MAP_FRAME,
    ODOM_FRAME,
    OPTICAL_FRAME,
    ROBOT_POSE_TOPIC,
    SEMANTIC_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    BagError,
)
from riskmap.costmap.io.bag.messages import _T, TYPESTORE, _header, _transform_msg
from riskmap.costmap.io.bag.transforms import (
    LINK_FROM_OPTICAL,
    TfBuffer,
    _matrix_of,
    _slerp,
    _stamp_ns,
    pose_matrix,
)
from riskmap.costmap.io.bag.writer import _BagWriter
from riskmap.costmap.types import RgbdFrame, RobotPose
from riskmap.data.exr import ExrError, read_depth
from riskmap.data.sequence import read_sequence
from riskmap.utils.image import ImageReadError, read_rgb

log = logging.getLogger(__name__)

# With max_frames, messages up to this long (ns of receive time) after the last colour image
# still count: its depth, camera_info and the tf that brackets its stamp come a little later.
_READ_AHEAD_NS = 10**9
DEPTH_ENCODINGS = ("32FC1", "16UC1")


@dataclass(frozen=True)
class Topics:
    """Topic names of a camera recording (RealSense-style defaults)."""

    rgb: str = "/camera/color/image_raw"
    depth: str = "/camera/aligned_depth_to_color/image_raw"
    info: str = "/camera/color/camera_info"


@dataclass(frozen=True)
class GridMessage:
    """One OccupancyGrid read back: header stamp (ns), frame id, grid spec and the int8
    occupancy (H, W) with row 0 = lowest y (-1 unknown, 0..100)."""

    stamp_ns: int
    frame_id: str
    grid: GridSpec
    occupancy: np.ndarray


# ---------------------------------------------------------------------------- reading

@contextlib.contextmanager
def _open(path: str | os.PathLike) -> Iterator[Reader]:
    """An open rosbags Reader of ``path``; its errors become :class:`BagError` naming it."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"bag {path} not found; pass a ROS 2 bag folder (with metadata.yaml)")
    try:
        reader = Reader(path)
        reader.open()
    except (ReaderError, UnicodeDecodeError) as e:  # a metadata.yaml that is no text
        # rosbags' messages hold the repr of its own KeyError ("KeyError('duration')")
        why = re.sub(r"\b\w+Error\((.*?)\)", r"\1", " ".join(str(e).split()))
        raise BagError(f"bag {path} is unreadable: {why}; pass a ROS 2 bag folder "
                       "(metadata.yaml + .mcap or .db3)") from None
    try:
        yield reader
    except ReaderError as e:
        raise BagError(f"bag {path}: {e}") from None
    finally:
        reader.close()


def _need_topic(reader: Reader, bag: Path, topic: str, msgtypes: tuple[str, ...], what: str,
                option: str):
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        have = ", ".join(sorted({c.topic for c in reader.connections})) or "none"
        raise BagError(f"bag {bag}: no topic {topic} ({what}); topics in the bag: {have}; "
                       f"name the right one with {option}")
    bad = [c.msgtype for c in conns if c.msgtype not in msgtypes]
    if bad:
        raise BagError(f"bag {bag}: topic {topic} is {bad[0]}, expected "
                       f"{' or '.join(msgtypes)} ({what}); name the right one with {option}")
    return conns


def _topic_messages(path: str | os.PathLike, topic: str, msgtype: str, what: str) -> list:
    """The deserialized messages of one topic of a bag, in bag order."""
    bag = Path(path)
    with _open(bag) as reader:
        conns = _need_topic(reader, bag, topic, (msgtype,), what, "the topic argument")
        return [TYPESTORE.deserialize_cdr(raw, conn.msgtype)
                for conn, _, raw in reader.messages(connections=conns)]


def read_costmap_bag(path: str | os.PathLike, topic: str = SEMANTIC_TOPIC
                     ) -> list[GridMessage]:
    """The OccupancyGrids of one topic of a bag, in bag order."""
    out = []
    for m in _topic_messages(path, topic, "nav_msgs/msg/OccupancyGrid", "costmap"):
        info = m.info
        # MapMetaData.resolution is float32: its shortest decimal gives back 0.05, not
        # 0.0500000007.
        res = float(np.format_float_positional(np.float32(info.resolution)))
        grid = GridSpec(int(info.width), int(info.height), res,
                        float(info.origin.position.x), float(info.origin.position.y))
        occ = np.asarray(m.data, np.int8).reshape(grid.shape).copy()
        out.append(GridMessage(_stamp_ns(m.header.stamp), m.header.frame_id, grid, occ))
    return out


def read_pose_bag(path: str | os.PathLike, topic: str = ROBOT_POSE_TOPIC
                  ) -> list[tuple[int, tuple[float, float, float]]]:
    """(stamp ns, (x m, y m, yaw rad)) of a PoseStamped topic, in bag order."""
    out = []
    for m in _topic_messages(path, topic, "geometry_msgs/msg/PoseStamped", "pose"):
        T = _matrix_of(m.pose.position, m.pose.orientation)
        out.append((_stamp_ns(m.header.stamp),
                    (float(T[0, 3]), float(T[1, 3]), math.atan2(T[1, 0], T[0, 0]))))
    return out


def _image_array(msg, bag: Path, topic: str) -> np.ndarray:
    enc = msg.encoding
    chans = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "16UC1": 1, "mono16": 1,
             "32FC1": 1}
    if enc not in chans:
        raise BagError(f"bag {bag}: topic {topic} has encoding {enc!r}; colour must be rgb8 "
                       "or bgr8 (rgba8, bgra8), depth 16UC1 (mm) or 32FC1 (m)")
    base = {"16UC1": np.dtype(np.uint16), "mono16": np.dtype(np.uint16),
            "32FC1": np.dtype(np.float32)}.get(enc, np.dtype(np.uint8))
    dtype = base.newbyteorder(">" if msg.is_bigendian else "<")
    h, w, c = int(msg.height), int(msg.width), chans[enc]
    row = w * c * dtype.itemsize
    data = np.asarray(msg.data, np.uint8)
    if msg.step < row or len(data) < msg.step * h:
        raise BagError(f"bag {bag}: topic {topic}: an image of {w}x{h} {enc} needs step >= "
                       f"{row} and {row * h} bytes, got step {msg.step}, {len(data)} bytes")
    # Rows may be padded to ``step`` bytes.
    rows = data[:msg.step * h].reshape(h, msg.step)[:, :row]
    img = np.ascontiguousarray(rows).view(dtype).reshape(h, w, c)
    if enc in ("16UC1", "mono16"):
        depth = img[..., 0].astype(np.float32) / 1000.0
        depth[img[..., 0] == 0] = np.inf  # 0 mm is "no reading" (REP 118)
        return depth
    if enc == "32FC1":
        depth = img[..., 0].astype(np.float32)
        depth[~(np.isfinite(depth) & (depth > 0))] = np.inf
        return depth
    rgb = img[..., :3]
    return np.ascontiguousarray(rgb[..., ::-1] if enc.startswith("bgr") else rgb)


def _nearest(stamps: np.ndarray, t: int) -> int:
    i = int(np.searchsorted(stamps, t))
    if i == len(stamps) or (i > 0 and t - stamps[i - 1] <= stamps[i] - t):
        i -= 1
    return i


def _check_increasing(stamps: list[int], bag: Path, topic: str) -> None:
    for k in range(1, len(stamps)):
        if stamps[k] <= stamps[k - 1]:
            raise BagError(
                f"bag {bag}: topic {topic}: header stamps out of time order at message {k} "
                f"({stamps[k] * 1e-9:.6f} s after {stamps[k - 1] * 1e-9:.6f} s); frames must "
                "have strictly increasing stamps: re-record or reorder the bag")


def read_rgbd_bag(path: str | os.PathLike, topics: Topics = Topics(), *,
                  world_frame: str = MAP_FRAME, pose_topic: str | None = None,
                  pose_frame: str | None = None, base_frame: str = BASE_FRAME,
                  sync_tolerance_s: float = 0.01, max_frames: int | None = None
                  ) -> list[RgbdFrame]:
    """The RGB-D frames of a ROS 2 bag, in time order, ready for the fusion.

    Colour ``topics.rgb`` (sensor_msgs/Image rgb8/bgr8), depth ``topics.depth`` (16UC1 mm or
    32FC1 m, registered to the colour camera: same frame id and size), ``topics.info``
    (CameraInfo of the colour camera; K is used, so images should be rectified). Each colour
    image takes the depth image and camera info nearest in header stamp within
    ``sync_tolerance_s`` (frames without are skipped, with a log line). The camera pose at the
    image's stamp: from tf (``world_frame`` -> the image's frame id, ``/tf`` interpolated,
    ``/tf_static``), or with ``pose_topic`` (PoseStamped, PoseWithCovarianceStamped or
    Odometry; its header frame is the world) the pose of ``pose_frame`` (default: the
    Odometry's child frame, else the image's frame), joined to the image's frame by tf.
    ``max_frames``: decode only the first N colour images (and what arrives up to 1 s after
    the last); all frames are held in memory. Raises :class:`BagError` naming the bag and
    topic for a missing topic, a mismatched camera or depth, stamps out of order or a
    missing transform.
    """
    bag = Path(path)
    tol = int(round(sync_tolerance_s * 1e9))
    pose_types = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped",
                  "nav_msgs/msg/Odometry")
    with _open(bag) as reader:
        rgb_c = _need_topic(reader, bag, topics.rgb, ("sensor_msgs/msg/Image",),
                            "colour images", "--rgb-topic")
        depth_c = _need_topic(reader, bag, topics.depth, ("sensor_msgs/msg/Image",),
                              "depth images", "--depth-topic")
        info_c = _need_topic(reader, bag, topics.info, ("sensor_msgs/msg/CameraInfo",),
                             "camera_info", "--camera-info-topic")
        pose_c = (_need_topic(reader, bag, pose_topic, pose_types, "camera or robot pose",
                              "--pose-topic") if pose_topic else [])
        tf_c = [c for c in reader.connections if c.topic in (TF_TOPIC, TF_STATIC_TOPIC)
                and c.msgtype == "tf2_msgs/msg/TFMessage"]
        tf = TfBuffer(str(bag), tol)
        rgb, depth, infos, poses = [], [], [], []
        sink = {}
        for conns, msgs in ((rgb_c, rgb), (depth_c, depth), (info_c, infos), (pose_c, poses)):
            sink.update({c.id: msgs for c in conns})
        rgb_ids, enough_ns = {c.id for c in rgb_c}, None
        for conn, log_ns, raw in reader.messages(connections=rgb_c + depth_c + info_c + pose_c
                                                 + tf_c):
            if enough_ns is not None and log_ns > enough_ns:
                break  # --max-frames: what comes this long after the last image is not needed
            if conn.id in rgb_ids and enough_ns is not None:
                continue
            m = TYPESTORE.deserialize_cdr(raw, conn.msgtype)
            if conn.id in sink:
                sink[conn.id].append(m)
            else:
                tf.add(m, conn.topic == TF_STATIC_TOPIC)
            if conn.id in rgb_ids and max_frames is not None and len(rgb) >= max_frames:
                # depth, camera_info and tf of the last frame may arrive later; a frame
                # dropped for want of them leaves fewer than max_frames frames
                enough_ns = log_ns + tol + _READ_AHEAD_NS
    tf.finish()
    for msgs, topic in ((rgb, topics.rgb), (depth, topics.depth), (infos, topics.info)):
        if not msgs:
            raise BagError(f"bag {bag}: topic {topic} has no messages")
    _check_increasing([_stamp_ns(m.header.stamp) for m in rgb], bag, topics.rgb)
    d_stamps = np.array(sorted(_stamp_ns(m.header.stamp) for m in depth), np.int64)
    depth.sort(key=lambda m: _stamp_ns(m.header.stamp))
    infos.sort(key=lambda m: _stamp_ns(m.header.stamp))
    i_stamps = np.array([_stamp_ns(m.header.stamp) for m in infos], np.int64)
    pose_track = _pose_track(poses, bag, pose_topic) if pose_topic else None

    frames: list[RgbdFrame] = []
    skipped, t0 = 0, None
    for m in rgb:
        stamp = _stamp_ns(m.header.stamp)
        di, ii = _nearest(d_stamps, stamp), _nearest(i_stamps, stamp)
        if abs(int(d_stamps[di]) - stamp) > tol or abs(int(i_stamps[ii]) - stamp) > tol:
            skipped += 1
            continue
        dm, info = depth[di], infos[ii]
        frame_id = m.header.frame_id.lstrip("/")
        image = _image_array(m, bag, topics.rgb)
        if image.ndim != 3:
            raise BagError(f"bag {bag}: topic {topics.rgb} holds {m.encoding} images; it "
                           "must be the colour stream (rgb8 or bgr8)")
        d = _image_array(dm, bag, topics.depth)
        if d.ndim != 2:
            raise BagError(f"bag {bag}: topic {topics.depth} holds {dm.encoding} images; "
                           "depth must be 16UC1 (mm) or 32FC1 (m)")
        h, w = image.shape[:2]
        if d.shape != (h, w) or dm.header.frame_id.lstrip("/") != frame_id:
            raise BagError(
                f"bag {bag}: depth topic {topics.depth} ({d.shape[1]}x{d.shape[0]} px, frame "
                f"{dm.header.frame_id!r}) is not registered to colour topic {topics.rgb} "
                f"({w}x{h} px, frame {m.header.frame_id!r}); record depth aligned to the "
                "colour camera (e.g. /camera/aligned_depth_to_color/image_raw)")
        if (int(info.width), int(info.height)) != (w, h) \
                or info.header.frame_id.lstrip("/") != frame_id:
            raise BagError(
                f"bag {bag}: camera_info topic {topics.info} is for a {info.width}x"
                f"{info.height} px camera in frame {info.header.frame_id!r}, but the images of "
                f"{topics.rgb} are {w}x{h} px in frame {m.header.frame_id!r}; name the colour "
                "camera's camera_info with --camera-info-topic")
        K = np.asarray(info.k, np.float64).reshape(3, 3)
        if not (K[0, 0] > 0 and K[1, 1] > 0):
            raise BagError(f"bag {bag}: camera_info topic {topics.info}: K has fx, fy <= 0 "
                           "(an uncalibrated camera)")
        if pose_track is None:
            world = world_frame
            T = tf.lookup(world_frame, frame_id, stamp)
        else:
            world, body, Tb = pose_track.at(stamp, tol)
            body = pose_frame or body or frame_id
            T = Tb @ tf.lookup(body, frame_id, stamp)
        robot = None
        if tf.has_path(world, base_frame):
            B = tf.lookup(world, base_frame, stamp)
            robot = RobotPose(float(B[0, 3]), float(B[1, 3]), math.atan2(B[1, 0], B[0, 0]))
        t0 = stamp if t0 is None else t0
        # detectron2's predictors take BGR: one copy, made once.
        frames.append(RgbdFrame((stamp - t0) * 1e-9, None, d, Camera(w, h, K, T), robot,
                                str(stamp), np.ascontiguousarray(image[..., ::-1]), stamp,
                                world))
        if max_frames is not None and len(frames) >= max_frames:
            break
    if skipped:
        log.info("%s: %d colour images without depth or camera_info within %.3f s skipped",
                 bag, skipped, sync_tolerance_s)
    if not frames:
        raise BagError(f"bag {bag}: no colour image of {topics.rgb} has a depth image of "
                       f"{topics.depth} and camera_info within {sync_tolerance_s} s; check "
                       "the topics or raise the sync tolerance")
    return frames


@dataclass
class _PoseTrack:
    bag: Path
    topic: str
    world: str
    body: str | None
    stamps: np.ndarray
    mats: list

    def at(self, stamp: int, tol: int) -> tuple[str, str | None, np.ndarray]:
        i = int(np.searchsorted(self.stamps, stamp))
        if i < len(self.stamps) and self.stamps[i] == stamp:
            return self.world, self.body, self.mats[i]
        if 0 < i < len(self.stamps):
            f = (stamp - self.stamps[i - 1]) / (self.stamps[i] - self.stamps[i - 1])
            return self.world, self.body, _slerp(self.mats[i - 1], self.mats[i], f)
        near = 0 if i == 0 else len(self.stamps) - 1
        if abs(int(self.stamps[near]) - stamp) <= tol:
            return self.world, self.body, self.mats[near]
        raise BagError(f"bag {self.bag}: pose topic {self.topic} has no pose at t = "
                       f"{stamp * 1e-9:.3f} s (it covers {self.stamps[0] * 1e-9:.3f} .. "
                       f"{self.stamps[-1] * 1e-9:.3f} s)")


def _pose_track(msgs: list, bag: Path, topic: str) -> _PoseTrack:
    if not msgs:
        raise BagError(f"bag {bag}: pose topic {topic} has no messages")
    msgs = sorted(msgs, key=lambda m: _stamp_ns(m.header.stamp))
    mats, world, body = [], msgs[0].header.frame_id.lstrip("/"), None
    for m in msgs:
        pose = m.pose.pose if hasattr(m.pose, "pose") else m.pose  # WithCovariance, Odometry
        mats.append(_matrix_of(pose.position, pose.orientation))
        if m.header.frame_id.lstrip("/") != world:
            raise BagError(f"bag {bag}: pose topic {topic} changes its frame from {world!r} "
                           f"to {m.header.frame_id!r}")
        if hasattr(m, "child_frame_id") and m.child_frame_id:
            body = m.child_frame_id.lstrip("/")
    stamps = np.array([_stamp_ns(m.header.stamp) for m in msgs], np.int64)
    return _PoseTrack(bag, topic, world, body, stamps, mats)


# ---------------------------------------------------------------------------- export

def _image_msg(stamp_ns: int, frame_id: str, array: np.ndarray, encoding: str):
    array = np.ascontiguousarray(array)
    h, w = array.shape[:2]
    step = array.strides[0]
    return _T["sensor_msgs/msg/Image"](
        header=_header(stamp_ns, frame_id), height=h, width=w, encoding=encoding,
        is_bigendian=0, step=step, data=array.view(np.uint8).ravel())


def _depth_msg(stamp_ns: int, depth: np.ndarray, encoding: str):
    if encoding == "32FC1":
        d = np.asarray(depth, np.float32).astype("<f4")
        return _image_msg(stamp_ns, OPTICAL_FRAME, d, "32FC1")
    mm = np.round(np.asarray(depth, np.float64) * 1000.0)
    # 0 = no reading (REP 118); beyond 65.535 m 16 bits cannot hold the range.
    mm[~np.isfinite(mm) | (mm <= 0) | (mm > 65535)] = 0
    return _image_msg(stamp_ns, OPTICAL_FRAME, mm.astype("<u2"), "16UC1")


def camera_info_msg(camera: Camera, stamp_ns: int, frame_id: str = OPTICAL_FRAME):
    """``sensor_msgs/msg/CameraInfo`` of a pinhole camera without distortion (plumb_bob)."""
    K = np.asarray(camera.K, np.float64)
    P = np.zeros((3, 4))
    P[:, :3] = K
    roi = _T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                 do_rectify=False)
    return _T["sensor_msgs/msg/CameraInfo"](
        header=_header(stamp_ns, frame_id), height=camera.height, width=camera.width,
        distortion_model="plumb_bob", d=np.zeros(5), k=K.ravel(), r=np.eye(3).ravel(),
        p=P.ravel(), binning_x=0, binning_y=0, roi=roi)


def export_sequence_bag(raw_dir: str | os.PathLike, out: str | os.PathLike, *,
                        topics: Topics = Topics(), depth_encoding: str = "32FC1",
                        start_ns: int = DEFAULT_START_NS, storage: str = "mcap") -> Path:
    """Write a raw sequence folder (``sequence.json``, images, depth, cameras; read and
    checked by :func:`riskmap.data.sequence.read_sequence`, whose SequenceError names the bad
    file) as a ROS 2 camera recording that :func:`read_rgbd_bag` reads back; replaces
    ``out`` atomically.

    Per frame at ``start_ns + t``: colour (rgb8) on ``topics.rgb``, depth on ``topics.depth``
    (``32FC1`` metres exactly, or ``16UC1`` millimetres, 0 = none), CameraInfo on
    ``topics.info``, all in ``camera_color_optical_frame``, and ``/tf``: ``map`` -> ``odom``
    (identity), ``odom`` -> ``base_link`` (the robot of sequence.json), ``base_link`` ->
    ``camera_link`` (from the camera file's ``world_from_camera``) and ``camera_link`` ->
    ``camera_color_optical_frame`` (:data:`LINK_FROM_OPTICAL`). Every transform goes on
    ``/tf`` each frame, so a player that starts mid-bag still has the whole tree.
    """
    if depth_encoding not in DEPTH_ENCODINGS:
        raise BagError(f"depth encoding {depth_encoding!r}: use one of "
                       f"{', '.join(DEPTH_ENCODINGS)}")
    seq = read_sequence(raw_dir)
    writer = _BagWriter(out, storage)
    try:
        optical_from_link = np.linalg.inv(LINK_FROM_OPTICAL)
        for k in range(len(seq)):
            paths = seq.paths(k)
            stamp = int(start_ns) + int(round(float(seq.times[k]) * 1e9))
            for key, what in (("images", "colour image"), ("depth", "depth EXR")):
                if not paths[key].is_file():
                    raise BagError(f"{paths[key]} not found: frame {seq.stems[k]} of {seq.raw} "
                                   f"has no {what}, which a camera recording needs")
            try:
                rgb = read_rgb(paths["images"])
                depth = read_depth(paths["depth"])
            except (ImageReadError, ExrError, OSError) as e:
                raise BagError(f"frame {seq.stems[k]} of {seq.raw}: {e}") from None
            camera = Camera(seq.width, seq.height, seq.K, seq.world_from_camera[k])
            if rgb.shape[:2] != (camera.height, camera.width) or depth.shape != rgb.shape[:2]:
                raise BagError(
                    f"frame {seq.stems[k]} of {seq.raw}: image {rgb.shape[1]}x{rgb.shape[0]}, "
                    f"depth {depth.shape[1]}x{depth.shape[0]} and camera {paths['cameras']} "
                    f"({camera.width}x{camera.height}) disagree; re-render the frame")
            base = pose_matrix(*(float(v) for v in seq.robot[k]))
            base_from_link = np.linalg.inv(base) @ camera.world_from_camera @ optical_from_link
            writer.write(TF_TOPIC, stamp, _T["tf2_msgs/msg/TFMessage"](transforms=[
                _transform_msg(stamp, MAP_FRAME, ODOM_FRAME, np.eye(4)),
                _transform_msg(stamp, ODOM_FRAME, BASE_FRAME, base),
                _transform_msg(stamp, BASE_FRAME, CAMERA_LINK_FRAME, base_from_link),
                _transform_msg(stamp, CAMERA_LINK_FRAME, OPTICAL_FRAME, LINK_FROM_OPTICAL)]))
            writer.write(topics.info, stamp, camera_info_msg(camera, stamp))
            writer.write(topics.rgb, stamp, _image_msg(stamp, OPTICAL_FRAME, rgb, "rgb8"))
            writer.write(topics.depth, stamp, _depth_msg(stamp, depth, depth_encoding))
        return writer.commit()
    except BaseException:
        writer.abort()
        raise
