"""The costmap's shared types: detections, poses, people, the input frame (:class:`RgbdFrame`),
the costmap result (:class:`CostmapFrame`), the writers' interface (:class:`StreamWriter`),
and their checks. Imports no plotting and no ROS, so every module (the real-time fusion core
included) can use them.

Units: image pixels for masks and boxes, world metres (z up, floor z = 0) for positions, m/s
for velocities, radians (world frame, x axis = 0, counter-clockwise) for headings.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from riskmap.costmap.errors import CostmapError
from riskmap.costmap.geometry import Camera, GeometryError, GridSpec
from riskmap.costmap.params import CostmapParams, check_class_name, valid_class_names


class FrameError(CostmapError):
    """A frame's files are missing or inconsistent."""


@dataclass(frozen=True)
class Detection:
    """One instance: ``mask`` (H, W) bool in image pixels, its safety class (None = no class:
    labels nothing), a score in 0..1, the predicted/annotated class name and its ``box``
    (x0, y0, x1, y1) in pixels (detectron2's XYXY; None: the mask's own box)."""

    mask: np.ndarray
    safety: str | None
    score: float = 1.0
    label: str | None = None
    box: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class RobotPose:
    """Robot position (world m) and heading (rad)."""

    x: float
    y: float
    yaw: float = 0.0

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)


@dataclass(frozen=True)
class Human:
    """A person at world (x, y) m; velocity (vx, vy) m/s and/or heading (rad) when known."""

    x: float
    y: float
    vx: float | None = None
    vy: float | None = None
    heading: float | None = None
    track_id: int | None = None

    @property
    def has_motion(self) -> bool:
        return (self.vx is not None and self.vy is not None) or self.heading is not None

    def motion(self, assumed_speed: float) -> tuple[float, float] | None:
        """(speed m/s, heading rad), or None when neither velocity nor heading is known.

        A known velocity wins; a known heading without speed moves at ``assumed_speed``; a
        person standing still gets heading 0 and speed 0 (a round Gaussian).
        """
        if self.vx is not None and self.vy is not None:
            speed = math.hypot(self.vx, self.vy)
            if speed > 1e-6:
                return speed, math.atan2(self.vy, self.vx)
            return 0.0, 0.0 if self.heading is None else self.heading
        if self.heading is not None:
            return assumed_speed, self.heading
        return None


@dataclass(frozen=True)
class RgbdFrame:
    """One RGB-D frame, the drive path's input: its time ``t_s`` (s from the drive's start),
    its detections (None until a detector has run on ``image_bgr``), depth (H, W) float32
    planar metres (inf, NaN, <= 0: no reading), the camera with this frame's pose, the robot's
    floor pose (None: the camera's floor position and heading), a name for messages (the
    frame's stem, or a bag's stamp), the colour image (H, W, 3) uint8 in BGR (detectron2's
    order; None when the detections are given), and a bag frame's header stamp (ns) and world
    frame."""

    t_s: float
    detections: list[Detection] | None
    depth: np.ndarray
    camera: Camera
    robot: RobotPose | None = None
    name: str = ""
    image_bgr: np.ndarray | None = None
    stamp_ns: int = 0
    world_frame: str = "map"

    @property
    def rgb(self) -> np.ndarray | None:
        """The colour image in RGB order (a view of ``image_bgr``)."""
        return None if self.image_bgr is None else self.image_bgr[..., ::-1]


@dataclass(frozen=True)
class CostmapFrame:
    """Both costmaps of one frame, or of the fused map after one update, and what they were
    made from: the one costmap result, yielded by the single-frame and the drive paths and
    taken by ``save_costmaps``, the comparison figure and the sinks (video, strip, bag).

    ``t_s`` s (from the drive's start; a single frame's tracker time), ``grid`` (its origin
    moves with a rolling window), uint8 costs ``semantic`` and ``classic`` (H, W; row 0 =
    lowest y; None in a strip's frames that are not drawn), the robot's floor pose (a
    :class:`RobotPose`, (x m, y m, yaw rad) or None), ``humans`` (:class:`Human`, with
    ``track_id`` when tracked), ``obstacles`` (the
    :class:`~riskmap.costmap.layers.obstacle.ObstacleGrid` of the marks, for class colours;
    None where not made), ``unknown`` (bool (H, W) of unobserved cells, or None), the
    ``params`` they were made with and the ``detections`` that labelled them.

    A fused update adds ``index`` (the frame's number in the drive), ``name`` (the frame's),
    ``observed`` (the tracks this frame saw), ``update`` (the
    :class:`~riskmap.costmap.fusion.FusionUpdate`) and ``seconds`` (wall time of the whole
    update, the frame's projection included). For the video: ``paths`` (``"classic"``/
    ``"semantic"`` -> (N, 2) world m, a path planned on that map) and ``truth_people`` ((P, 2)
    world m, the people's true floor positions). For the bag: ``points`` (the frame's obstacle
    points, float (N, 3) world m by topic name: each class of ``params.classes`` -> the points
    that class labels, ``"all"`` -> every obstacle point; None unless a sink asks for them,
    see :func:`~riskmap.costmap.pipeline.drive.frame_points`)."""

    t_s: float
    grid: GridSpec
    semantic: np.ndarray | None
    classic: np.ndarray | None
    robot: RobotPose | tuple[float, float, float] | None = None
    humans: tuple[Human, ...] = ()
    obstacles: object = None  # an ObstacleGrid (layers sit above this module)
    unknown: np.ndarray | None = None
    params: CostmapParams | None = field(default=None, repr=False)
    detections: list[Detection] | None = None
    index: int = 0
    name: str = ""
    observed: tuple[Human, ...] = ()
    update: object = None  # a FusionUpdate (the fusion sits above this module)
    seconds: float = 0.0
    paths: dict | None = None
    truth_people: np.ndarray | None = None
    points: dict | None = None


def check_detections(detections: list[Detection], depth: np.ndarray) -> None:
    """Raise unless each detection has a valid class name (or None) and depth's size."""
    valid = valid_class_names()  # once: reading the class table costs 0.1 ms a call
    for i, det in enumerate(detections):
        if det.safety is not None and det.safety not in valid:
            check_class_name(det.safety, f"detection {i}")
        if det.mask.shape != depth.shape:
            raise GeometryError(
                f"detection {i} ({det.label or det.safety}): mask is {det.mask.shape[1]}x"
                f"{det.mask.shape[0]} px but depth is {depth.shape[1]}x{depth.shape[0]} px; "
                "masks and depth must come from the same frame and resolution")


def people_of(class_points: list[tuple[str | None, np.ndarray]], params: CostmapParams
              ) -> list[Human]:
    """One person (no motion yet) at the centroid of each human instance's points."""
    return [Human(float(pts[:, 0].mean()), float(pts[:, 1].mean()))
            for safety, pts in class_points
            if safety == params.social.human_class and len(pts)]


def floor_pose(robot) -> tuple[float, float, float] | None:
    """(x m, y m, yaw rad) of a pose given as a tuple or an object with ``x``, ``y``, ``yaw``
    (e.g. :class:`~riskmap.costmap.pipeline.frame.RobotPose`); None stays None."""
    if robot is None:
        return None
    if hasattr(robot, "x"):
        return float(robot.x), float(robot.y), float(getattr(robot, "yaw", 0.0))
    x, y, yaw = (float(v) for v in robot)
    return x, y, yaw


class StreamWriter:
    """A writer of frames, one :meth:`add` at a time, finished by :meth:`close` or dropped
    by :meth:`abort`; as a context manager it closes on success and aborts on an error."""

    path: Path

    def add(self, frame) -> None:
        raise NotImplementedError

    def close(self) -> Path:
        raise NotImplementedError

    def abort(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    @classmethod
    def write_all(cls, path: str | os.PathLike, frames: Iterable, **options) -> Path:
        """Add every frame of ``frames`` to a new writer; returns the path written."""
        with cls(path, **options) as w:
            for f in frames:
                w.add(f)
        return w.path
