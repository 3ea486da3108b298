"""One RGB-D frame -> semantic and classic costmaps, from ground truth or a trained run.

Detections are instance masks (image pixels) with a safety class. Their valid-depth pixels are
back-projected into the world (metres), kept within the height band above the floor and marked
as their class's obstacle cells; each human instance also gives a person at the centroid of its
points (for the proxemic cost). Ground truth comes from a raw dataset folder (contract 1: index
EXR + scene.json, individual category -> safety class by the class table); a trained run comes
through :class:`riskmap.engine.predictor.RunPredictor`. :func:`pick_contrast_frame` picks, among
frames, one with an instance of every safety class inside the map (for the comparison figure).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from riskmap.classes import INDIVIDUAL, ClassTableError, load_class_table
from riskmap.costmap.costs import translate_to_occupancy
from riskmap.costmap.errors import CostmapError
from riskmap.costmap.geometry import (
    Camera,
    GeometryError,
    GridSpec,
    backproject,
    check_depth,
    check_sizes,
    load_camera,
    observed_cells,
    points_in_band,
)
from riskmap.costmap.io.figure import write_comparison_figure
from riskmap.costmap.io.map_server import save_npy, write_map_server
from riskmap.costmap.labels import mask_box, observe
from riskmap.costmap.layers.obstacle import ObstacleGrid
from riskmap.costmap.master import classic_costmap, semantic_costmap
from riskmap.costmap.params import (
    MAP_SIZE_M,
    RESOLUTION_M,
    CostmapParams,
    check_class_name,
    safety_class_names,
)
from riskmap.costmap.tracker import HumanTracker, match_motions
from riskmap.costmap.types import (
    CostmapFrame,
    Detection,
    FrameError,
    Human,
    RobotPose,
)
from riskmap.data.exr import ExrError, read_depth, read_index
from riskmap.data.schemas import SceneFile, validate
from riskmap.utils.image import ImageReadError, read_rgb

log = logging.getLogger(__name__)

# Options of a single frame that a drive (--sequence, --from-rosbag) takes from its input.
FRAME_ONLY = ("stem", "image", "depth", "camera", "robot", "laser", "human", "prev",
              "prev_frame", "dt")
FRAME_DT_S = 0.1  # seconds between a single frame's earlier frames (--dt), unless given


class DetectorError(CostmapError):
    """The detector (a trained run) cannot be used: no model, bad operating points."""


# ---------------------------------------------------------------------------- inputs

def frame_paths(raw_dir: str | os.PathLike, stem: str) -> dict[str, Path]:
    """The raw dataset files of one frame.

    ``raw_dir`` is a raw (layout) folder with ``scene.json``, or a folder one or two levels
    above such folders (e.g. ``datasets/industrial/raw`` or ``datasets/industrial``).
    """
    raw = Path(raw_dir)
    if not raw.is_dir():
        raise FrameError(f"raw dataset folder {raw} not found")
    if not (raw / "scene.json").is_file():
        hits = sorted({p.parent.parent for pattern in (f"*/index/{stem}.exr",
                                                        f"*/*/index/{stem}.exr")
                       for p in raw.glob(pattern) if (p.parent.parent / "scene.json").is_file()})
        if not hits:
            raise FrameError(f"{raw}: no scene.json, and no raw folder one or two levels below "
                             f"holds index/{stem}.exr; pass the raw folder of the frame")
        if len(hits) > 1:
            raise FrameError(f"{raw}: stem {stem} is in several raw folders "
                             f"({', '.join(str(h) for h in hits)}); pass the one to use")
        raw = hits[0]
    return {
        "raw": raw,
        "scene": raw / "scene.json",
        "image": raw / "images" / f"{stem}.png",
        "index": raw / "index" / f"{stem}.exr",
        "depth": raw / "depth" / f"{stem}.exr",
        "camera": raw / "cameras" / f"{stem}.json",
    }


def read_depth_file(path: str | os.PathLike) -> np.ndarray:
    """Depth (H, W) metres from an EXR (channel ``depth``) or ``.npy``; clear errors."""
    path = Path(path)
    if not path.is_file():
        raise FrameError(f"depth file {path} not found")
    try:
        depth = np.load(path) if path.suffix == ".npy" else read_depth(path)
    except (ExrError, ValueError, OSError) as e:
        raise FrameError(f"depth file {path} is unreadable: {e}") from None
    return check_depth(depth, str(path))


def detections_from_ground_truth(index_path: str | os.PathLike, scene_path: str | os.PathLike,
                                 shape: tuple[int, int] | None = None) -> list[Detection]:
    """Ground-truth instances of a frame: one per object pass index in the index EXR.

    Each instance's individual category (scene.json) maps to its safety class by the class
    table; instances whose category is background in the safety grouping are dropped.
    ``shape``: (H, W) px of the frame's camera, which the index must have (a FrameError
    otherwise, also when no instance is in view).
    """
    scene_path = Path(scene_path)
    if not scene_path.is_file():
        raise FrameError(f"scene file {scene_path} not found")
    try:
        scene = json.loads(scene_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise FrameError(f"{scene_path}: not readable JSON ({e}); it needs an 'instances' "
                         "mapping (docs/schemas.md)") from None
    instances = {k: v.model_dump() for k, v in validate(
        SceneFile, scene, scene_path, FrameError,
        "mend the file or render the layout again (format: docs/schemas.md)").instances.items()}
    try:
        index = read_index(index_path)
    except ExrError as e:
        raise FrameError(str(e)) from None
    if shape is not None and index.shape != tuple(shape):
        raise FrameError(f"{index_path}: index is {index.shape[1]}x{index.shape[0]} px but the "
                         f"frame's camera is {shape[1]}x{shape[0]} px; index, depth and camera "
                         "must come from the same render")
    table = load_class_table()
    to_safety = table.to_safety(INDIVIDUAL)
    dets = []
    for idx in np.unique(index):
        if idx == 0:
            continue
        info = instances.get(str(int(idx)))
        if info is None or "category" not in info:
            raise FrameError(f"{index_path}: pass index {idx} has no entry with a 'category' "
                             f"in {scene_path}")
        cat = info["category"]
        try:
            table.check_individual(cat, str(scene_path))
        except ClassTableError as e:
            raise FrameError(str(e)) from None
        safety = to_safety[cat]
        if safety is None:
            continue
        mask = index == idx
        dets.append(Detection(mask, safety, 1.0, cat, mask_box(mask)))
    return dets


def ground_truth_frame(raw_dir: str | os.PathLike, stem: str
                       ) -> tuple[Camera, np.ndarray, list[Detection]]:
    """Camera, depth (metres) and ground-truth detections of one raw-dataset frame."""
    paths = frame_paths(raw_dir, stem)
    camera = load_camera(paths["camera"])
    depth = read_depth_file(paths["depth"])
    if depth.shape != (camera.height, camera.width):
        raise FrameError(f"{paths['depth']}: depth is {depth.shape[1]}x{depth.shape[0]} px but "
                         f"the camera {paths['camera']} is {camera.width}x{camera.height} px; "
                         "depth and camera must come from the same render")
    return camera, depth, detections_from_ground_truth(paths["index"], paths["scene"],
                                                       depth.shape)


def detections_from_run(predictor, image_bgr: np.ndarray) -> list[Detection]:
    """Detections of a trained run (``RunPredictor``) on a BGR uint8 image.

    Predictions whose class is background in the safety grouping (safety None) are dropped;
    a prediction without mask uses its box.
    """
    dets = []
    h, w = image_bgr.shape[:2]
    for p in predictor.predict_safety(image_bgr):
        if p["safety"] is None:
            continue
        mask = p.get("mask")
        if mask is None:  # a model without mask head: its box is the footprint in the image
            x0, y0, x1, y1 = (int(round(v)) for v in p["box"])
            mask = np.zeros((h, w), bool)
            mask[max(0, y0):max(0, y1), max(0, x0):max(0, x1)] = True
        dets.append(Detection(np.asarray(mask, dtype=bool), p["safety"], float(p["score"]),
                              p["cls"], tuple(float(v) for v in p["box"])))
    return dets


def read_image(path: str | os.PathLike) -> np.ndarray:
    """BGR uint8 image (OpenCV order, as detectron2's predictors expect)."""
    path = Path(path)
    if not path.is_file():
        raise FrameError(f"image file {path} not found")
    try:  # the project's one image reader: PIL where OpenCV fails, an image bomb refused
        return cv2.cvtColor(read_rgb(path), cv2.COLOR_RGB2BGR)
    except ImageReadError as e:
        raise FrameError(str(e)) from None


def read_laser(path: str | os.PathLike) -> np.ndarray:
    """Class-less obstacle points (N, 2) in world metres from ``.npy`` or ``.csv`` (x,y)."""
    path = Path(path)
    if not path.is_file():
        raise FrameError(f"laser points file {path} not found")
    try:
        arr = (np.load(path) if path.suffix == ".npy"
               else np.loadtxt(path, delimiter=",", ndmin=2))
        arr = np.asarray(arr, dtype=np.float64)
    except (ValueError, TypeError, OSError, EOFError) as e:  # numpy's own for a bad file
        raise FrameError(f"laser points file {path} is unreadable ({' '.join(str(e).split())}"
                         "); write N x 2 world points (x, y in metres) as .npy or .csv") from None
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise FrameError(f"{path}: expected N x 2 world points (x, y in metres)")
    return arr[:, :2]


# ---------------------------------------------------------------------------- costmaps

def obstacles_from_detections(detections: list[Detection], depth: np.ndarray, camera: Camera,
                              grid: GridSpec, params: CostmapParams,
                              laser_xy: np.ndarray | None = None
                              ) -> tuple[ObstacleGrid, list[Human]]:
    """Obstacle cells (every depth point in the band, and ``laser_xy`` (N, 2, world m)) with
    the classes the detections label them with, and one person per human instance with
    labelled points (:func:`~riskmap.costmap.labels.observe`, the fused map's preprocessing
    too)."""
    obs = observe(detections, depth, camera, params)
    geometry = obs.obstacles[:, :2]
    if laser_xy is not None and len(laser_xy):
        geometry = np.concatenate([geometry, np.asarray(laser_xy, np.float64)[:, :2]])
    return ObstacleGrid.from_points(grid, geometry, obs.labelled), obs.humans


def forward_grid(camera: Camera, params: CostmapParams, resolution: float = RESOLUTION_M
                 ) -> GridSpec:
    """A single frame's default map: what the camera sees, not a square around it.

    The axis-aligned box (whole cells) of the image's floor footprint: the rays through the
    image's border pixels, each to where it meets the floor or to ``params.obstacle_max_range``
    (floor-plane distance from the camera), whichever is nearer; grown by the widest margin, so
    an obstacle at the edge keeps its whole margin, except behind a forward-looking camera (its
    optical axis within 60 degrees of the floor plane), where the box stops at the camera: the
    camera lies on the map's edge. A map centred on a forward-looking camera is three-quarters
    unknown, and one that stops at 5 m cuts off what the camera sees at 8."""
    reach = params.obstacle_max_range
    w, h = camera.width, camera.height
    t = np.linspace(0.0, 1.0, 17)
    u = np.concatenate([t * (w - 1), t * (w - 1), np.zeros_like(t), np.full_like(t, w - 1)])
    v = np.concatenate([np.zeros_like(t), np.full_like(t, h - 1), t * (h - 1), t * (h - 1)])
    K, T = camera.K, camera.world_from_camera
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)])
    d = T[:3, :3] @ rays  # world directions of the border pixels' rays
    c = T[:3, 3]
    flat = np.hypot(d[0], d[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        to_floor = np.where(d[2] < 0, -c[2] / d[2], np.inf)  # ray parameter at z = 0
        to_range = np.where(flat > 0, reach / flat, np.inf)
    s_ = np.minimum(to_floor, to_range)
    s_ = np.where(np.isfinite(s_), s_, 0.0)
    xs = np.concatenate([[c[0]], c[0] + s_ * d[0]])
    ys = np.concatenate([[c[1]], c[1] + s_ * d[1]])
    m = params.max_radius
    x0, x1, y0, y1 = xs.min() - m, xs.max() + m, ys.min() - m, ys.max() + m
    axis = T[:3, 2]
    if np.hypot(axis[0], axis[1]) >= math.cos(math.radians(60.0)):  # looks forward
        yaw = camera.yaw
        if math.cos(yaw) >= math.cos(math.radians(45.0)):
            x0 = max(x0, c[0])
        elif math.cos(yaw) <= -math.cos(math.radians(45.0)):
            x1 = min(x1, c[0])
        if math.sin(yaw) >= math.cos(math.radians(45.0)):
            y0 = max(y0, c[1])
        elif math.sin(yaw) <= -math.cos(math.radians(45.0)):
            y1 = min(y1, c[1])
    x0 = math.floor(x0 / resolution) * resolution
    y0 = math.floor(y0 / resolution) * resolution
    return GridSpec.from_origin(x0, y0, math.ceil(x1 / resolution) * resolution - x0,
                                math.ceil(y1 / resolution) * resolution - y0, resolution)


def costmap_from_frame(detections: list[Detection], depth: np.ndarray, camera: Camera, *,
                       params: CostmapParams | None = None, grid: GridSpec | None = None,
                       robot: RobotPose | None = None,
                       size: tuple[float, float] | None = None,
                       resolution: float = RESOLUTION_M, laser_xy: np.ndarray | None = None,
                       human_motions: list[Human] | None = None,
                       tracker: HumanTracker | None = None, time_s: float = 0.0
                       ) -> CostmapFrame:
    """Semantic and classic costmaps of one frame (a :class:`CostmapFrame` at ``time_s``
    with its obstacles, people, unknown cells, parameters and detections).

    ``robot`` defaults to the camera's floor position and heading; ``grid`` to ``size``
    metres (x, y) at ``resolution`` m centred on the robot, or without ``size`` to the
    camera's :func:`forward_grid`. People get velocities from
    ``human_motions`` (nearest given person within 1 m) or from ``tracker`` (updated with
    this frame's people at ``time_s`` seconds).
    """
    params = CostmapParams() if params is None else params
    if robot is None:
        robot = RobotPose(float(camera.position[0]), float(camera.position[1]), camera.yaw)
    if grid is None:
        grid = (forward_grid(camera, params, resolution) if size is None else
                GridSpec.centred(robot.x, robot.y, size[0], size[1], resolution))
    depth = check_depth(depth)
    obstacles, humans = obstacles_from_detections(detections, depth, camera, grid, params,
                                                  laser_xy)
    if tracker is not None:
        humans = tracker.update(time_s, [(h.x, h.y) for h in humans])
    if human_motions:
        humans = match_motions(humans, list(human_motions))
    unknown = ~observed_cells(grid, camera, depth) if params.track_unknown else None
    semantic = semantic_costmap(obstacles, params, humans, unknown)
    classic = classic_costmap(obstacles, params, unknown)
    return CostmapFrame(float(time_s), grid, semantic, classic, robot, tuple(humans), obstacles,
                        unknown, params, detections)


# ---------------------------------------------------------------------------- frame choice

@dataclass(frozen=True)
class FrameChoice:
    """A frame picked for the figure: its raw folder and stem, and per safety class how many
    ground-truth instances lie inside the map."""

    raw_dir: Path
    stem: str
    counts: dict[str, int]


def obstacles_inside(camera: Camera, depth: np.ndarray, detections: list[Detection],
                     grid: GridSpec, params: CostmapParams) -> dict[str, int]:
    """Per safety class, the instances inside ``grid``: the centroid of an instance's points in
    the height band lies within the grid's extent (instances without such points are out)."""
    x0, x1, y0, y1 = grid.extent
    counts = {n: 0 for n in safety_class_names()}
    for det in detections:
        if det.safety is None:
            continue
        pts = points_in_band(backproject(camera, depth, det.mask), params.min_height,
                             params.max_height)
        if len(pts):
            cx, cy = pts[:, 0].mean(), pts[:, 1].mean()
            if x0 <= cx < x1 and y0 <= cy < y1:
                counts[det.safety] = counts.get(det.safety, 0) + 1
    return counts


def pick_contrast_frame(frames, *, classes: tuple[str, ...] | None = None,
                        params: CostmapParams | None = None,
                        size: tuple[float, float] | None = None,
                        resolution: float = RESOLUTION_M) -> FrameChoice | None:
    """The frame, among ``frames`` ((raw folder, stem) pairs, as for
    :func:`write_costmap_outputs`), in which every class of ``classes`` (default: every safety
    class) has a ground-truth instance inside the map, or None if no frame has all of them.

    The map is the one :func:`write_costmap_outputs` draws: the camera's :func:`forward_grid`,
    or with ``size`` a map of ``size`` metres centred on the camera. Preferred: the most
    instances of the rarest class, then the most in all; ties go to the earlier frame.
    """
    params = CostmapParams() if params is None else params
    classes = tuple(safety_class_names() if classes is None else classes)
    for name in classes:
        check_class_name(name, "classes")
    best, best_key = None, None
    for raw_dir, stem in frames:
        camera, depth, dets = ground_truth_frame(raw_dir, stem)
        grid = (forward_grid(camera, params, resolution) if size is None else
                GridSpec.centred(float(camera.position[0]), float(camera.position[1]),
                                 size[0], size[1], resolution))
        counts = obstacles_inside(camera, depth, dets, grid, params)
        if not all(counts.get(c, 0) for c in classes):
            continue
        key = (min(counts[c] for c in classes), sum(counts[c] for c in classes))
        if best_key is None or key > best_key:
            best = FrameChoice(frame_paths(raw_dir, stem)["raw"], stem, counts)
            best_key = key
    return best


def save_costmaps(result: CostmapFrame, out_dir: str | os.PathLike, name: str,
                  title: str = "", kinds: tuple[str, ...] = ("semantic", "classic")
                  ) -> dict[str, Path]:
    """Write the costmaps ``kinds`` (map_server PGM+YAML, raw ``.npy``, OccupancyGrid int8
    ``.npy``) and the comparison figure (always both maps) into ``out_dir``; returns the paths
    by key. (The classic map needs no detections: a frame's is the same for every run.)"""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    for kind in kinds:
        costs = {"semantic": result.semantic, "classic": result.classic}[kind]
        occ = translate_to_occupancy(costs)
        paths[f"{kind}_costs"] = save_npy(out / f"{name}_{kind}_costs.npy", costs)
        paths[f"{kind}_occupancy"] = save_npy(out / f"{name}_{kind}_occupancy.npy", occ)
        paths[f"{kind}_yaml"] = write_map_server(out / f"{name}_{kind}.yaml", occ, result.grid)
        paths[f"{kind}_pgm"] = paths[f"{kind}_yaml"].with_suffix(".pgm")
    paths["figure"] = write_comparison_figure(out / f"{name}_comparison.png", result, title)
    return paths


def read_frame_files(depth_file: str | os.PathLike, camera_file: str | os.PathLike
                     ) -> tuple[np.ndarray, Camera]:
    """Depth (H, W) in metres and the camera of one frame; GeometryError naming both files
    when their sizes differ."""
    camera = load_camera(camera_file)
    depth = read_depth_file(depth_file)
    try:
        check_sizes(camera, depth)
    except GeometryError as e:
        raise GeometryError(f"depth file {depth_file} and camera file {camera_file}: {e}"
                            ) from None
    return depth, camera


def costmap_from_run_frames(make_predictor, frames, *, frame_dt: float = FRAME_DT_S, **options
                            ) -> CostmapFrame:
    """The costmaps of the last of ``frames`` ((image, depth, camera) files, oldest first)
    with a trained run's detections; the earlier frames feed the people tracker, ``frame_dt``
    seconds apart. Every file is read and checked before ``make_predictor()`` loads the model;
    ``options``: :func:`costmap_from_frame`'s."""
    inputs = []
    for img, dep, cam in frames:
        depth, camera = read_frame_files(dep, cam)
        image = read_image(img)
        if image.shape[:2] != depth.shape:
            raise FrameError(f"image file {img} is {image.shape[1]}x{image.shape[0]} px but "
                             f"the camera file {cam} says {camera.width}x{camera.height} px; "
                             "image, depth and camera must be of one frame")
        inputs.append((img, image, depth, camera))
    predictor = make_predictor()
    tracker = HumanTracker() if len(inputs) > 1 else None
    result = None
    for i, (img, image, depth, camera) in enumerate(inputs):
        log.info("frame %d/%d: %s", i + 1, len(inputs), img)
        dets = detections_from_run(predictor, image)
        result = costmap_from_frame(dets, depth, camera, tracker=tracker, time_s=i * frame_dt,
                                    **options)
    return result


def write_costmap_outputs(raw_dir: str | os.PathLike, stem: str, out_dir: str | os.PathLike, *,
                          params: CostmapParams | None = None, grid: GridSpec | None = None,
                          robot: RobotPose | None = None,
                          size: tuple[float, float] | None = None,
                          resolution: float = RESOLUTION_M, laser_xy: np.ndarray | None = None,
                          human_motions: list[Human] | None = None,
                          previous_stems: tuple[str, ...] = (), frame_dt: float = FRAME_DT_S,
                          name: str | None = None) -> dict[str, Path]:
    """All outputs + the figure of one raw-dataset frame, from its ground truth (its true
    masks label the obstacle cells: ``labels.method`` ``mask``).

    ``previous_stems``: earlier frames of the same sequence (oldest first, ``frame_dt``
    seconds apart) whose people feed the tracker for velocities. Files are named
    ``<name>_...`` (default: the stem).
    """
    params = (CostmapParams() if params is None else params).for_ground_truth()
    tracker = HumanTracker() if previous_stems else None
    for i, prev in enumerate(previous_stems):
        camera, depth, dets = ground_truth_frame(raw_dir, prev)
        # People's positions do not depend on the grid: any grid around the camera serves.
        grid_prev = grid or forward_grid(camera, params, resolution)
        _, humans = obstacles_from_detections(dets, depth, camera, grid_prev, params)
        tracker.update(i * frame_dt, [(h.x, h.y) for h in humans])
    camera, depth, dets = ground_truth_frame(raw_dir, stem)
    result = costmap_from_frame(dets, depth, camera, params=params, grid=grid, robot=robot,
                                size=size, resolution=resolution, laser_xy=laser_xy,
                                human_motions=human_motions, tracker=tracker,
                                time_s=len(previous_stems) * frame_dt)
    return save_costmaps(result, out_dir, name or stem, title=f"frame {stem} (ground truth)")


def robot_from_args(values: list[float] | None) -> RobotPose | None:
    """``[x, y, yaw_degrees]`` -> RobotPose, None passes through."""
    if values is None:
        return None
    return RobotPose(float(values[0]), float(values[1]), math.radians(float(values[2])))


def write_frame_outputs(out_dir: str | os.PathLike, params: CostmapParams, *,
                        raw_dir: str | os.PathLike | None = None, stem: str | None = None,
                        frames: Sequence[tuple[str, str, str]] = (),
                        make_predictor: Callable | None = None, source: str = "",
                        name: str | None = None, origin: tuple[float, float] | None = None,
                        size: tuple[float, float] | None = None,
                        resolution: float = RESOLUTION_M, robot: Sequence[float] | None = None,
                        laser: str | os.PathLike | None = None,
                        human_velocities: Sequence[Sequence[float]] = (),
                        previous_stems: Sequence[str] = (), frame_dt: float | None = None
                        ) -> dict[str, Path]:
    """The single-frame path of ``tools/costmap.py``: every output and the figure of one frame
    in ``out_dir``. From the ground truth of ``stem`` in ``raw_dir`` (``previous_stems`` feed
    the people tracker), or, without ``raw_dir``, from ``make_predictor()``'s detections on
    ``frames`` ((image, depth, camera) files, oldest first, the last one the frame; files named
    after its image unless ``name``), titled ``source``.

    ``origin``: a ``size`` (m, default :data:`MAP_SIZE_M`) map from this lower-left corner
    (m); without it a ``size`` map centred on the robot, or without ``size`` the camera's
    :func:`forward_grid`; ``robot``: (x m, y m, yaw degrees), default the camera's;
    ``laser``: a file of class-less points (:func:`read_laser`); ``human_velocities``: (x m,
    y m, vx m/s, vy m/s) of people whose motion is known; ``frame_dt``: seconds between frames
    (default :data:`FRAME_DT_S`). Returns ``{output: path}``.
    """
    frame_dt = FRAME_DT_S if frame_dt is None else frame_dt
    grid = (None if origin is None else
            GridSpec.from_origin(*origin, *(size or MAP_SIZE_M), resolution))
    motions = [Human(x, y, vx, vy) for x, y, vx, vy in human_velocities]
    common = dict(params=params, grid=grid, robot=robot_from_args(robot),
                  size=None if size is None else tuple(size),
                  resolution=resolution, laser_xy=read_laser(laser) if laser else None,
                  human_motions=motions or None)
    if raw_dir is not None:
        return write_costmap_outputs(raw_dir, stem, out_dir, name=name,
                                     previous_stems=tuple(previous_stems), frame_dt=frame_dt,
                                     **common)
    result = costmap_from_run_frames(make_predictor, frames, frame_dt=frame_dt, **common)
    name = name or Path(frames[-1][0]).stem
    return save_costmaps(result, out_dir, name, title=f"{name}: {source}")


def add_frame_arguments(p: argparse.ArgumentParser) -> None:
    """``tools/costmap.py``'s options of a single frame (:data:`FRAME_ONLY`)."""
    p.add_argument("--stem", help="frame stem in the raw folder (with --ground-truth)")
    p.add_argument("--image", help="RGB image (with --run)")
    p.add_argument("--depth", help="depth EXR (channel 'depth', metres) or .npy (with --run)")
    p.add_argument("--camera",
                   help="camera JSON: width, height, K, world_from_camera (with --run)")
    p.add_argument("--robot", nargs=3, type=float, metavar=("X", "Y", "YAW_DEG"),
                   help="robot pose in the world (default: the camera's floor position/heading)")
    p.add_argument("--laser", help="class-less obstacle points (N x 2 world m, .npy or .csv); "
                                   "they get the 'default' margin")
    p.add_argument("--human", nargs=4, type=float, action="append", default=[],
                   metavar=("X", "Y", "VX", "VY"),
                   help="known velocity (m/s) of the person nearest to X Y (repeatable)")
    p.add_argument("--prev", nargs="+", default=[], metavar="STEM",
                   help="earlier frames, oldest first, for the people tracker (--ground-truth)")
    p.add_argument("--prev-frame", nargs=3, action="append", default=[],
                   metavar=("IMAGE", "DEPTH", "CAMERA"),
                   help="an earlier frame for the people tracker (--run; repeatable, oldest first)")
    p.add_argument("--dt", type=float, help=f"seconds between frames (default {FRAME_DT_S:g})")


def check_frame_arguments(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``p.error`` unless a single frame's source (``--ground-truth RAW`` or ``--run``) has
    its files (:func:`add_frame_arguments`)."""
    if args.ground_truth == "":
        p.error("--ground-truth needs a raw folder (or --sequence)")
    if args.ground_truth and not args.stem:
        p.error("--ground-truth needs --stem")
    if args.run and not (args.image and args.depth and args.camera):
        p.error("--run needs --image, --depth and --camera")
