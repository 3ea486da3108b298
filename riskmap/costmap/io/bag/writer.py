"""Fused costmaps out: OccupancyGrid and PointCloud2 messages, the staged rosbag2 writer and
the costmap bag writer (REP 105 frames, Nav2's topics and latched QoS; see
:mod:`riskmap.costmap.io.bag`)."""

from __future__ import annotations

import math
import os
import shutil
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime as _QosTime
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

from riskmap.costmap.costs import translate_to_occupancy
from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.io.bag.conventions import (
    BASE_FRAME,
    CLASSIC_TOPIC,
    DEFAULT_START_NS,
    MAP_FRAME,
    ODOM_FRAME,
    PEOPLE_TOPIC,
    ROBOT_POSE_TOPIC,
    SEMANTIC_TOPIC,
    TF_TOPIC,
    BagError,
)
from riskmap.costmap.io.bag.messages import (
    _T,
    TYPESTORE,
    _header,
    _pose_msg,
    _time_msg,
    _transform_msg,
)
from riskmap.costmap.io.bag.transforms import pose_matrix
from riskmap.costmap.layers.inflation import POINTS_TOPIC
from riskmap.costmap.types import StreamWriter, floor_pose
from riskmap.utils.atomic import remove_stale, replace_dir

_ZERO = _QosTime(0, 0)  # rmw: 0 = unspecified (the default, infinite)
# Map topics are latched (transient local) as Nav2 publishes them: RViz's Map display asks
# for transient local and gets nothing from a volatile publisher.
LATCHED_QOS = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE,
                  QosDurability.TRANSIENT_LOCAL, _ZERO, _ZERO, QosLiveliness.AUTOMATIC, _ZERO,
                  False)

_STORAGE = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
# With max_frames, messages up to this long (ns of receive time) after the last colour image


def check_bag_output(path: str | os.PathLike, option: str = "--rosbag") -> Path:
    """``path`` if a bag may be written there: nothing yet, an empty folder or a bag (a
    folder with ``metadata.yaml``, replaced whole by the new one); BagError naming
    ``option`` for a file (a bag is a folder) or a folder of other files (they would go)."""
    path = Path(path)
    if path.is_dir() and not path.is_symlink():
        if (path / "metadata.yaml").is_file() or not any(path.iterdir()):
            return path
        raise BagError(f"{option} {path} is a folder of other files, not a ROS 2 bag (no "
                       "metadata.yaml): writing the bag there would replace them; give a new "
                       "folder name, e.g. a bag folder beside them")
    if os.path.lexists(path):
        raise BagError(f"{option} {path} is a file; a ROS 2 bag is a folder: give a new folder "
                       "name (or remove the file)")
    return path


def _staged_bag(path: Path) -> tuple[Path, Path]:
    """(hidden temp parent, bag folder inside it): the bag's files are named after its folder,
    so the staged folder already has the final name. A killed run's staged folders go first."""
    check_bag_output(path, "bag")
    remove_stale(path)
    tmp_parent = path.with_name(f".{path.name}.tmp{os.getpid()}")
    shutil.rmtree(tmp_parent, ignore_errors=True)
    tmp_parent.mkdir(parents=True)
    return tmp_parent, tmp_parent / path.name


class _BagWriter:
    """A rosbag2 writer into a staged folder that replaces ``path`` on :meth:`commit`."""

    def __init__(self, path: str | os.PathLike, storage: str):
        if storage not in _STORAGE:
            raise BagError(f"bag storage {storage!r}: use one of {', '.join(_STORAGE)}")
        self.path = Path(path)
        self.tmp_parent, staged = _staged_bag(self.path)
        self.staged = staged
        self.writer = Writer(staged, version=9, storage_plugin=_STORAGE[storage])
        self.writer.open()
        self.conns: dict[str, object] = {}

    def topic(self, name: str, msgtype: str, qos: Qos | None = None):
        if name not in self.conns:
            self.conns[name] = self.writer.add_connection(
                name, msgtype, typestore=TYPESTORE,
                offered_qos_profiles=[qos] if qos is not None else ())
        return self.conns[name]

    def write(self, topic: str, stamp_ns: int, msg, qos: Qos | None = None) -> None:
        conn = self.topic(topic, msg.__msgtype__, qos)
        self.writer.write(conn, int(stamp_ns), TYPESTORE.serialize_cdr(msg, msg.__msgtype__))

    def commit(self) -> Path:
        self.writer.close()
        return replace_dir(self.staged, self.path, root=self.tmp_parent)

    def abort(self) -> None:
        try:
            self.writer.close()
        except (WriterError, OSError):
            pass  # the staged folder is removed whole anyway
        shutil.rmtree(self.tmp_parent, ignore_errors=True)


def occupancy_grid_msg(costs: np.ndarray, grid: GridSpec, stamp_ns: int,
                       frame_id: str = MAP_FRAME):
    """``nav_msgs/msg/OccupancyGrid`` of uint8 costs (H, W; row 0 = lowest y) on ``grid``."""
    costs = np.asarray(costs)
    if costs.shape != grid.shape or costs.dtype != np.uint8:
        raise BagError(f"costs must be uint8 of the grid's shape {grid.shape}, got "
                       f"{costs.dtype} {costs.shape}")
    occ = translate_to_occupancy(costs)
    info = _T["nav_msgs/msg/MapMetaData"](
        map_load_time=_time_msg(stamp_ns), resolution=float(grid.resolution),
        width=grid.width, height=grid.height,
        origin=_pose_msg(pose_matrix(grid.origin_x, grid.origin_y, 0.0)))
    return _T["nav_msgs/msg/OccupancyGrid"](header=_header(stamp_ns, frame_id), info=info,
                                            data=np.ascontiguousarray(occ.ravel()))


def pointcloud2_msg(points: np.ndarray, stamp_ns: int, frame_id: str = MAP_FRAME):
    """``sensor_msgs/msg/PointCloud2`` of (N, 3) points (m): one row (height 1, width N) of
    little-endian float32 ``x``, ``y``, ``z`` (offsets 0, 4, 8; point_step 12), dense."""
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    if not np.isfinite(pts).all():
        raise BagError("PointCloud2: points must be finite (N, 3) metres")
    data = np.ascontiguousarray(pts, "<f4").view(np.uint8).ravel()
    f32 = _T["sensor_msgs/msg/PointField"].FLOAT32
    fields = [_T["sensor_msgs/msg/PointField"](name=n, offset=4 * i, datatype=f32, count=1)
              for i, n in enumerate("xyz")]
    return _T["sensor_msgs/msg/PointCloud2"](
        header=_header(stamp_ns, frame_id), height=1, width=len(pts), fields=fields,
        is_bigendian=False, point_step=12, row_step=12 * len(pts), data=data, is_dense=True)


def _pose_array(humans, stamp_ns: int):
    poses = []
    for h in humans:
        vx, vy = getattr(h, "vx", None), getattr(h, "vy", None)
        heading = getattr(h, "heading", None)
        if vx is not None and vy is not None and math.hypot(vx, vy) > 1e-6:
            heading = math.atan2(vy, vx)
        poses.append(_pose_msg(pose_matrix(float(h.x), float(h.y), heading or 0.0)))
    return _T["geometry_msgs/msg/PoseArray"](header=_header(stamp_ns, MAP_FRAME), poses=poses)


class CostmapBagWriter(StreamWriter):
    """Streams fused costmaps into a ROS 2 bag at ``path`` (a folder), replaced atomically
    on :meth:`close`; use as a context manager (an error leaves the old bag, if any).

    Per :meth:`add` (a :class:`CostmapFrame` or an object with its attributes, times
    strictly increasing) at ``start_ns + t_s``: an OccupancyGrid on ``semantic_topic`` and
    ``classic_topic`` (latched QoS, frame ``map``), the robot on ``/robot_pose``
    (PoseStamped in ``map``) and in ``/tf`` (``map`` -> ``odom`` identity, ``odom`` ->
    ``base_link``), and the people on ``/tracked_people`` (PoseArray in ``map``, each
    orientation the direction of motion). With ``points`` (default) and a frame's
    ``points`` (a fused drive's, :func:`~riskmap.costmap.pipeline.drive.frame_points`):
    each of them as ``sensor_msgs/msg/PointCloud2`` (x, y, z float32, frame ``map``) on
    ``/riskmap/<class>/points`` and ``/riskmap/all/points``, what the Nav2 parameter file's
    obstacle layers read (:mod:`riskmap.costmap.io.nav2`). ``storage``: ``mcap`` (ROS 2
    Jazzy's default; Foxglove opens it as it is) or ``sqlite3``.
    """

    def __init__(self, path: str | os.PathLike, *, start_ns: int = DEFAULT_START_NS,
                 storage: str = "mcap", semantic_topic: str = SEMANTIC_TOPIC,
                 classic_topic: str = CLASSIC_TOPIC, points: bool = True):
        self.path = Path(path)
        self.start_ns = int(start_ns)
        self.topics = (semantic_topic, classic_topic)
        self.needs_points = bool(points)  # fuse_to_sinks then hands each frame's points
        self._out = _BagWriter(path, storage)
        self._last: float | None = None
        self.count = 0

    def add(self, frame) -> None:
        t = float(frame.t_s)
        if self._last is not None and not t > self._last:
            raise BagError(f"{self.path}: frame times must increase, got t = {t} s after "
                           f"{self._last} s")
        self._last = t
        stamp = self.start_ns + int(round(t * 1e9))
        out = self._out
        for topic, costs in zip(self.topics, (frame.semantic, frame.classic)):
            out.write(topic, stamp, occupancy_grid_msg(costs, frame.grid, stamp), LATCHED_QOS)
        robot = floor_pose(frame.robot)
        if robot is not None:
            T = pose_matrix(*robot)
            out.write(ROBOT_POSE_TOPIC, stamp, _T["geometry_msgs/msg/PoseStamped"](
                header=_header(stamp, MAP_FRAME), pose=_pose_msg(T)))
            out.write(TF_TOPIC, stamp, _T["tf2_msgs/msg/TFMessage"](transforms=[
                _transform_msg(stamp, MAP_FRAME, ODOM_FRAME, np.eye(4)),
                _transform_msg(stamp, ODOM_FRAME, BASE_FRAME, T)]))
        out.write(PEOPLE_TOPIC, stamp, _pose_array(getattr(frame, "humans", ()) or (), stamp))
        points = getattr(frame, "points", None) if self.needs_points else None
        for name, pts in (points or {}).items():
            out.write(POINTS_TOPIC.format(name), stamp, pointcloud2_msg(pts, stamp))
        self.count += 1

    def close(self) -> Path:
        """Finish the bag and move it to ``path``."""
        if self.count == 0:
            self.abort()
            raise BagError(f"{self.path}: no frames to write")
        return self._out.commit()

    def abort(self) -> None:
        """Drop the staged bag; ``path`` stays as it was."""
        self._out.abort()


def write_costmap_bag(path: str | os.PathLike, frames: Iterable, **options) -> Path:
    """Write ``frames`` with a :class:`CostmapBagWriter` (same options); returns ``path``."""
    return CostmapBagWriter.write_all(path, frames, **options)
