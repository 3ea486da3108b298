"""The one drive path: a sequence of RGB-D frames (a rendered drive or a recorded bag) fused
into writers, behind ``tools/costmap.py --sequence/--from-rosbag``, the drive's video and
strip and Table 3's drives.

:func:`fuse_maps` is the one loop over a drive's frames: it fuses each frame into one or more
named maps (e.g. the ground truth's and each run's, every map with its own detections of the
same frames) and yields, per frame, the frame and each map after it (a
:class:`~riskmap.costmap.types.CostmapFrame`); :func:`fuse_sequence` is that loop for one
map; :func:`fuse_to_sinks` hands every update to each sink (a
:class:`~riskmap.costmap.types.StreamWriter`: a ROS 2 bag, a video, a frame strip), scores the
tracker's velocities against the ground truth when given and returns a
:class:`FusionSummary`; :func:`fuse_drive` reads a drive, picks its grid and detections (a
predictor's, or the sequence's ground truth) and writes the outputs
(:func:`write_drive_outputs`). :func:`sequence_grid` is the grid choice the tools share;
:func:`add_drive_arguments` and :func:`check_drive_arguments` are ``tools/costmap.py``'s
options of a drive.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from riskmap.costmap.fusion import FusedCostmap, FusionError
from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.io.bag import (
    DEPTH_ENCODINGS,
    MAP_FRAME,
    BagError,
    CostmapBagWriter,
    Topics,
    export_sequence_bag,
    read_rgbd_bag,
)
from riskmap.costmap.io.video import StripWriter, VideoWriter
from riskmap.costmap.labels import Observation
from riskmap.costmap.params import (
    DEFAULT_CLASS,
    MAP_SIZE_M,
    MAX_RAYS,
    RESOLUTION_M,
    CostmapParams,
)
from riskmap.costmap.pipeline.frame import FRAME_ONLY, detections_from_run, save_costmaps
from riskmap.costmap.pipeline.sequence import (
    TrackingQuality,
    ground_truth_detector,
    path_grid,
    run_detector,
    sequence_frames,
    truth_at,
    velocity_errors,
)
from riskmap.costmap.types import CostmapFrame, Detection, FrameError, RgbdFrame, RobotPose
from riskmap.data.sequence import SequenceError, read_sequence
from riskmap.utils.atomic import write_json

log = logging.getLogger(__name__)

# frame index -> ground-truth people's floor positions (P, 2, m) and velocities (P, 2, m/s)
Truth = Callable[[int], tuple[np.ndarray, np.ndarray]]
# (frame index, frame) -> a map's detections of that frame
FrameDetector = Callable[[int, RgbdFrame], list[Detection]]


def sequence_grid(xy: np.ndarray, params: CostmapParams, *, rolling: bool = False,
                  size: tuple[float, float] = MAP_SIZE_M, resolution: float = RESOLUTION_M,
                  origin: tuple[float, float] | None = None) -> GridSpec:
    """The map of a drive over robot positions ``xy`` (N, 2, m): a ``size`` (m) window on the
    first position with ``rolling``, a ``size`` map from ``origin`` (m) when given, else a
    world-fixed map over the whole path (:func:`~riskmap.costmap.pipeline.sequence.path_grid`)."""
    if rolling:
        return GridSpec.centred(float(xy[0, 0]), float(xy[0, 1]), *size, resolution)
    if origin is not None:
        return GridSpec.from_origin(*origin, *size, resolution)
    return path_grid(xy, params, resolution)


def fuse_maps(frames: Iterable[RgbdFrame], fusions: Mapping[str, FusedCostmap],
              detect: Mapping[str, FrameDetector] | None = None, *, max_rays: int = MAX_RAYS,
              copy: bool = True) -> Iterator[tuple[RgbdFrame, dict[str, CostmapFrame]]]:
    """Fuse ``frames`` (strictly increasing ``t_s``) one by one into every map of ``fusions``
    (name -> :class:`FusedCostmap`, updated in order) and yield, per frame, the frame and
    each map after it. Map ``name`` fuses ``detect[name](k, frame)``'s detections of frame
    ``k`` when given, else the frame's own. Each :class:`CostmapFrame` has the update's
    ``index``, ``name``, ``t_s``, the map's ``grid`` (its origin moves with a rolling window),
    ``semantic`` and ``classic`` (copies; ``copy=False``: the live arrays, valid until the next
    frame), the robot's pose (the frame's, else the camera's floor position and heading),
    ``humans`` (every track at ``t_s``, predicted at constant velocity), ``observed`` (the
    tracks this frame saw), ``params``, ``detections``, the ``update`` and its ``seconds``
    (wall time of the update, the frame's projection included; a detector's time is not).
    ``obstacles`` and ``unknown`` are left None (``fusion.obstacles()`` and ``~fusion.seen``
    make them)."""
    detect = detect or {}
    for i, fr in enumerate(frames):
        robot = fr.robot or RobotPose(float(fr.camera.position[0]),
                                      float(fr.camera.position[1]), fr.camera.yaw)
        maps = {}
        for key, fusion in fusions.items():
            dets = detect[key](i, fr) if key in detect else fr.detections
            start = time.perf_counter()
            try:
                upd = fusion.update_frame(dets, fr.depth, fr.camera, fr.t_s, robot, max_rays)
            except FusionError as e:
                raise FusionError(f"frame {fr.name or i}: {e}") from None
            seconds = time.perf_counter() - start
            semantic, classic = ((fusion.semantic.copy(), fusion.classic.copy()) if copy
                                 else (fusion.semantic, fusion.classic))
            maps[key] = CostmapFrame(
                float(fr.t_s), fusion.grid, semantic, classic, robot, tuple(fusion.humans),
                params=fusion.params, detections=dets, index=i, name=fr.name,
                observed=tuple(fusion.observed), update=upd, seconds=seconds)
        yield fr, maps


def fuse_sequence(frames: Iterable[RgbdFrame], params: CostmapParams, grid: GridSpec, *,
                  rolling: bool = False, max_rays: int = MAX_RAYS, copy: bool = True,
                  fusion: FusedCostmap | None = None) -> Iterator[CostmapFrame]:
    """:func:`fuse_maps` for one map of the frames' own detections: a :class:`FusedCostmap`
    on ``grid`` (world-fixed, or with ``rolling`` the window's size and anchor), the map
    after each frame; ``fusion``: continue an existing map instead (``params``, ``grid`` and
    ``rolling`` are then its own)."""
    fusion = FusedCostmap(params, grid, rolling=rolling) if fusion is None else fusion
    for _, maps in fuse_maps(frames, {"": fusion}, max_rays=max_rays, copy=copy):
        yield maps[""]


ALL_POINTS = "all"  # frame_points' key of every obstacle point (the classic map's)


def _rows_in(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Bool (len(a),): which rows of ``a`` (N, 3) occur in ``b`` (M, 3) (exact bytes)."""
    row = np.dtype((np.void, 3 * 8))
    va = np.ascontiguousarray(a, np.float64).view(row).ravel()
    vb = np.ascontiguousarray(b, np.float64).view(row).ravel()
    return np.isin(va, vb)


def frame_points(obs: Observation | None, track_points: np.ndarray | None,
                 params: CostmapParams) -> dict[str, np.ndarray]:
    """The obstacle points of one fused frame by topic name (float64 (N, 3) world m, z up):
    ``"all"`` (:data:`ALL_POINTS`) every obstacle point of the frame (valid depth in the height
    band), each class of ``params.classes`` the points its detections label, ``default`` the
    obstacle points no detection of a safety class labels (those of detections without one
    included). ``obs``: the frame's :class:`~riskmap.costmap.labels.Observation`
    (:attr:`FusedCostmap.observation <riskmap.costmap.fusion.FusedCostmap>` after
    ``update_frame``). The human class also gets ``track_points``, the points a tracked person
    labelled (:attr:`~riskmap.costmap.fusion.FusionUpdate.track_points`, x, y only: their z is
    the middle of the height band)."""
    if obs is None:
        raise FusionError("frame_points needs the frame's observation: fuse it with "
                          "FusedCostmap.update_frame (a plain update has no points)")
    empty = np.empty((0, 3), np.float64)
    labelled: dict[str, list[np.ndarray]] = {}
    for safety, pts in obs.labelled:
        if safety is not None and len(pts):
            labelled.setdefault(safety, []).append(np.asarray(pts, np.float64)[:, :3])
    out = {ALL_POINTS: np.asarray(obs.obstacles, np.float64).reshape(-1, 3)}
    for name in params.classes:
        out[name] = np.concatenate(labelled[name]) if name in labelled else empty
    human = params.social.human_class
    if track_points is not None and len(track_points) and human in out:
        z = np.full((len(track_points), 1), 0.5 * (params.min_height + params.max_height))
        out[human] = np.concatenate([out[human], np.hstack([track_points[:, :2], z])])
    if DEFAULT_CLASS in out:
        lab = [p for k, v in labelled.items() if k != DEFAULT_CLASS for p in v]
        every = out[ALL_POINTS]
        out[DEFAULT_CLASS] = (every[~_rows_in(every, np.concatenate(lab))] if lab
                              else every)
    return out


@dataclass
class FusionSummary:
    """What :func:`fuse_to_sinks` did: one record per frame (times, counts, update ms, and
    with a ground truth the tracker's velocity errors), the tracking quality (None without a
    ground truth), the last update and the fused map itself."""

    records: list[dict]
    tracking: TrackingQuality | None
    last: CostmapFrame
    fusion: FusedCostmap

    @property
    def frames(self) -> int:
        return len(self.records)

    def update_ms(self) -> np.ndarray:
        return np.array([r["update_ms"] for r in self.records])

    def as_dict(self, **header) -> dict:
        """``header`` + grid + update-time statistics + tracking + per-frame records (the
        ``<name>_fusion.json`` of ``tools/costmap.py``)."""
        ms, g = self.update_ms(), self.last.grid
        out = dict(header)
        out["grid"] = {"width": g.width, "height": g.height, "resolution": g.resolution,
                       "origin": [g.origin_x, g.origin_y]}
        out["update_ms"] = {"median": float(np.median(ms)), "p90": float(np.percentile(ms, 90)),
                            "max": float(ms.max())}
        if self.tracking is not None:
            out["tracking_velocity_error"] = self.tracking.as_dict()
        out["per_frame"] = self.records
        return out


def fuse_to_sinks(frames: Iterable[RgbdFrame], params: CostmapParams, grid: GridSpec,
                  sinks: Sequence = (), truth: Truth | None = None, *, rolling: bool = False,
                  max_rays: int = MAX_RAYS, total: int | None = None,
                  progress: bool | None = None) -> FusionSummary:
    """Fuse ``frames`` on ``grid`` (with ``rolling``, a window that follows the robot) and add
    each update to every sink (closed on success, aborted on an error: no partial file).
    ``truth``: the ground truth of frame k's people, for the tracker's velocity errors. Sinks
    whose ``needs_obstacles`` is true get the fused marks (for class colours), those whose
    ``needs_points`` is true the frame's obstacle points (:func:`frame_points`; the bag's
    PointCloud2 topics). A tqdm bar of the frames (``total`` of them, the last update's ms as
    postfix) goes to stderr: ``progress`` None shows it where stderr is a terminal, False
    never; each frame's counts are logged at DEBUG."""
    fusion = FusedCostmap(params, grid, rolling=rolling)
    records, errors, last = [], [], None
    marks = any(getattr(s, "needs_obstacles", False) for s in sinks)
    points = any(getattr(s, "needs_points", False) for s in sinks)
    with contextlib.ExitStack() as stack:
        bar = stack.enter_context(tqdm(total=total, desc="fuse", unit="frame", file=sys.stderr,
                                       disable=None if progress is None else not progress))
        for s in sinks:
            stack.enter_context(s)
        for fused in fuse_sequence(frames, params, grid, max_rays=max_rays, copy=False,
                                   fusion=fusion):
            upd, g, r = fused.update, fused.grid, fused.robot
            record = {
                "stem": fused.name, "t": fused.t_s, "robot": [r.x, r.y, r.yaw],
                "origin": [g.origin_x, g.origin_y], "shift": list(upd.shift),
                "windows": len(upd.windows), "marked": upd.marked, "cleared": upd.cleared,
                "decayed": upd.decayed, "people_seen": len(fused.observed),
                "people_tracked": len(fused.humans), "update_ms": fused.seconds * 1e3}
            if truth is not None:
                err = velocity_errors(fused.observed, *truth(fused.index))
                errors.append(err)
                record["velocity_errors_mps"] = err.tolist()
            records.append(record)
            if sinks:
                extra = {}
                if marks:
                    extra["obstacles"] = fusion.obstacles()
                if points:
                    extra["points"] = frame_points(fusion.observation, upd.track_points,
                                                   params)
                out = dataclasses.replace(fused, **extra) if extra else fused
                for s in sinks:
                    s.add(out)
            log.debug("frame %s (t = %.2f s): %d marked, %d cleared, %d decayed, %d people, "
                      "%.1f ms", fused.name, fused.t_s, upd.marked, upd.cleared, upd.decayed,
                      len(fused.humans), fused.seconds * 1e3)
            bar.set_postfix_str(f"{fused.seconds * 1e3:.1f} ms", refresh=False)
            bar.update()
            last = fused
    if last is None:
        raise FusionError("no frames to fuse")
    return FusionSummary(records, TrackingQuality.of(errors) if truth is not None else None,
                         last, fusion)


def write_drive_outputs(frames: Iterable[RgbdFrame], params: CostmapParams, grid: GridSpec,
                        out: str | os.PathLike, name: str, *, n: int, fps: float, title: str,
                        map_title: str, header: dict, truth: Truth | None = None,
                        rolling: bool = False, max_rays: int = MAX_RAYS,
                        rosbag: str | None = None,
                        video: str | None = None, strip: str | None = None,
                        strip_count: int = 4, progress: bool | None = None) -> dict:
    """Fuse ``frames`` (``n`` of them, ``fps`` per second) and write the outputs under
    ``out`` named ``name``: the video and strip titled ``title``, the last map's figure
    ``map_title``; ``header`` opens the fusion json; ``progress``: :func:`fuse_to_sinks`'
    bar. Returns ``{output: path}``."""
    sinks = {}
    if rosbag:
        sinks["rosbag"] = CostmapBagWriter(rosbag)
    if video:
        sinks["video"] = VideoWriter(video, fps=fps, params=params, title=title)
    if strip:
        sinks["strip"] = StripWriter(strip, n, count=strip_count, params=params, title=title)
    summary = fuse_to_sinks(frames, params, grid, list(sinks.values()), truth,
                            rolling=rolling, max_rays=max_rays, total=n, progress=progress)
    fusion, last = summary.fusion, summary.last
    result = dataclasses.replace(last, obstacles=fusion.obstacles(),
                                 unknown=~fusion.seen if params.track_unknown else None)
    paths = save_costmaps(result, out, name, title=map_title)
    paths["fusion_json"] = write_json(Path(out) / f"{name}_fusion.json",
                                      summary.as_dict(**header), indent=1)
    paths.update({key: sink.path for key, sink in sinks.items()})
    ms, g = summary.update_ms(), last.grid
    print(f"fused {summary.frames} frames of {header.get('sequence', '')} "
          f"({header.get('source', '')}) on {g.width}x{g.height} cells of {g.resolution} m: "
          f"update median {np.median(ms):.1f} ms")
    if summary.tracking is not None:
        print(f"tracking velocity error: {summary.tracking.describe()}")
    empty = no_marks_warning(summary.records, params)
    if empty:
        print(f"warning: {empty}", file=sys.stderr)
    return paths


def no_marks_warning(records: list[dict], params: CostmapParams) -> str | None:
    """What to tell a user whose fused drive marked no obstacle cell in any frame (every
    reading beyond ``obstacle_max_range``: a fused map as empty as the floor), with the fix;
    None when some frame marked one."""
    if any(r["marked"] for r in records):
        return None
    return (f"no frame of the drive marked an obstacle: every depth point in the height band "
            f"lies beyond obstacle_max_range ({params.obstacle_max_range:g} m from the "
            f"sensor), so the fused maps hold no obstacle; set the ranges to the scene, e.g. "
            f"--set obstacle_max_range=8 --set raytrace_max_range=10 (the demo's "
            f"runs/demo/costmap.yaml: --params runs/demo/costmap.yaml)")


def fuse_drive(params: CostmapParams, out: str | os.PathLike, *, sequence=None, bag=None,
               topics: Topics | None = None, bag_options: dict | None = None,
               make_predictor=None,
               source: str = "ground truth", name: str = "fused", max_frames: int | None = None,
               rolling: bool = False, size: tuple[float, float] = MAP_SIZE_M,
               resolution: float = RESOLUTION_M, origin: tuple[float, float] | None = None,
               max_rays: int = MAX_RAYS, rosbag: str | None = None, video: str | None = None,
               strip: str | None = None, strip_count: int = 4,
               export_rosbag: str | None = None, depth_encoding: str = "32FC1",
               progress: bool | None = None) -> dict:
    """Fuse a rendered ``sequence`` folder or a recorded ``bag`` (with ``topics`` and
    :func:`~riskmap.costmap.io.bag.read_rgbd_bag`'s ``bag_options``) and write its outputs under
    ``out`` (:func:`write_drive_outputs`). Detections: ``make_predictor()`` (e.g. a
    ``RunPredictor``, named ``source``; called once the drive is read and checked, so a bad
    input fails before the model loads), else the sequence's ground truth (a bag has none).
    ``export_rosbag``: also write the sequence as a camera recording, first, so a frame it
    cannot export fails before the fusion's work. ``progress``: the frames' bar on stderr
    (None: where stderr is a terminal; False: never). Returns ``{output: path}``."""
    seq, recorded = None, None
    if bag is not None:
        bag_dir = Path(bag)
        if bag_dir.is_dir() and not (bag_dir / "metadata.yaml").is_file():
            raise BagError(f"--from-rosbag {bag}: not a ROS 2 bag (no metadata.yaml in it); pass "
                           "the folder `ros2 bag record` wrote (metadata.yaml + .mcap or .db3), "
                           "or --sequence for a rendered sequence")
        if make_predictor is None:
            raise BagError(f"{bag}: a bag holds no annotations; detections need a run")
        recorded = read_rgbd_bag(bag, topics or Topics(), max_frames=max_frames,
                                 **(bag_options or {}))
        n = len(recorded)
        # the robot's floor position from tf's base_link, else the camera's
        xy = np.array([(f.robot.x, f.robot.y) if f.robot is not None
                       else f.camera.position[:2] for f in recorded], np.float64)
        times = np.array([f.t_s for f in recorded])
        label = str(bag)
    else:
        try:
            seq = read_sequence(sequence)
        except SequenceError as e:
            raise FrameError(str(e)) from None
        n = len(seq) if max_frames is None else min(len(seq), max_frames)
        xy, times, label = seq.robot[:n, :2], seq.times[:n], str(seq.raw)
    fps = 1.0 / float(np.median(np.diff(times))) if n > 1 else 10.0  # the recording's rate
    grid = sequence_grid(xy, params, rolling=rolling, size=size, resolution=resolution,
                         origin=origin)
    predictor = None if make_predictor is None else make_predictor()
    if predictor is None:
        detect, params = ground_truth_detector(seq), params.for_ground_truth()
    else:
        detect = run_detector(predictor)
    if recorded is not None:
        frames = (dataclasses.replace(f, detections=detections_from_run(predictor,
                                                                       f.image_bgr))
                  for f in recorded)
    else:
        frames = sequence_frames(seq, detect, range(n))
    exported = {}
    if export_rosbag:
        exported["export_rosbag"] = export_sequence_bag(seq.raw, export_rosbag,
                                                        depth_encoding=depth_encoding)
    paths = write_drive_outputs(
        frames, params, grid, out, name, n=n, fps=fps, title=f"{name}: {source}",
        map_title=f"{name}: {n} frames fused, {source}{', rolling window' if rolling else ''}",
        header={"sequence": label, "source": source, "frames": n, "rolling": rolling},
        truth=(lambda k: truth_at(seq, k)) if seq is not None else None, rolling=rolling,
        max_rays=max_rays, rosbag=rosbag, video=video, strip=strip, strip_count=strip_count,
        progress=progress)
    paths.update(exported)
    return paths


def add_drive_arguments(p: argparse.ArgumentParser) -> None:
    """``tools/costmap.py``'s options of a drive: its source (``--sequence``, or
    ``--from-rosbag`` and the bag's topics), the map (``--rolling``), the outputs (``--rosbag``,
    ``--video``, ``--strip``, ``--export-rosbag``), ``--max-frames`` and ``--max-rays``."""
    p.add_argument("--sequence", metavar="RAW_SEQUENCE_DIR",
                   help="a rendered sequence (the --out folder of tools/render_dataset.py "
                        "--sequence, or its layout_0000): fuse its frames over time")
    p.add_argument("--rolling", action="store_true",
                   help="--sequence: a robot-centred rolling window of --size (default: a "
                        "world-fixed map over the robot's path, or --origin and --size)")
    p.add_argument("--from-rosbag", metavar="BAG",
                   help="a ROS 2 bag of an RGB-D camera (colour, depth, camera_info, tf or a "
                        "pose topic): fuse its frames over time, detections by --run")
    p.add_argument("--rgb-topic", default=Topics.rgb,
                   help=f"--from-rosbag: colour images, rgb8/bgr8 (default {Topics.rgb})")
    p.add_argument("--depth-topic", default=Topics.depth,
                   help="--from-rosbag: depth registered to the colour camera, 16UC1 mm or "
                        f"32FC1 m (default {Topics.depth})")
    p.add_argument("--camera-info-topic", default=Topics.info,
                   help=f"--from-rosbag: the colour camera's CameraInfo (default {Topics.info})")
    p.add_argument("--pose-topic",
                   help="--from-rosbag: the camera pose from this PoseStamped, "
                        "PoseWithCovarianceStamped or Odometry topic instead of tf")
    p.add_argument("--pose-frame",
                   help="--from-rosbag with --pose-topic: the frame whose pose the topic "
                        "gives (default: Odometry's child frame, else the image's frame)")
    p.add_argument("--world-frame", default=MAP_FRAME,
                   help=f"--from-rosbag: the fixed frame of tf lookups (default {MAP_FRAME})")
    p.add_argument("--sync-tolerance", type=float, default=0.01, metavar="S",
                   help="--from-rosbag: the most seconds between a colour image and its "
                        "depth and camera_info (default 0.01)")
    p.add_argument("--rosbag", metavar="OUT_BAG",
                   help="--sequence/--from-rosbag: write every fused map to this ROS 2 bag "
                        "folder (OccupancyGrid, robot pose, tf, people, and each class's "
                        "points as PointCloud2 on /riskmap/<class>/points for Nav2)")
    p.add_argument("--video", metavar="OUT_MP4",
                   help="--sequence/--from-rosbag: write the classic and semantic maps side "
                        "by side as an MP4 (a GIF where no encoder exists)")
    p.add_argument("--strip", metavar="OUT_PNG",
                   help="--sequence/--from-rosbag: write a PNG strip of --strip-count frames "
                        "evenly spread over the drive (classic above semantic)")
    p.add_argument("--strip-count", type=int, default=4, metavar="N",
                   help="--strip: frames in the strip (default 4)")
    p.add_argument("--export-rosbag", metavar="OUT_BAG",
                   help="--sequence: also write the sequence's frames as a ROS 2 camera "
                        "recording (what --from-rosbag reads)")
    p.add_argument("--depth-encoding", choices=DEPTH_ENCODINGS, default="32FC1",
                   help="--export-rosbag: depth as 32FC1 metres (exact) or 16UC1 mm")
    p.add_argument("--max-frames", type=int,
                   help="--sequence/--from-rosbag: fuse only the first N frames")
    p.add_argument("--max-rays", type=int, default=MAX_RAYS,
                   help=f"--sequence: depth rays per frame for clearing (default {MAX_RAYS})")


def check_drive_arguments(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``p.error`` for :func:`add_drive_arguments`' options that do not go together: with a
    drive (``--sequence``, ``--from-rosbag``) no single frame's option (:data:`FRAME_ONLY`),
    without one none of a drive's."""
    if args.from_rosbag:
        if args.sequence:
            p.error("--from-rosbag and --sequence are two sources of frames; give one")
        if args.export_rosbag:
            p.error("--export-rosbag writes a --sequence as a bag; the input is a bag already")
        if not args.run:
            p.error("--from-rosbag needs --run: a bag holds no annotations")
        if not args.sync_tolerance >= 0:
            p.error("--sync-tolerance must be >= 0 seconds")
    elif args.pose_frame and not args.pose_topic:
        p.error("--pose-frame needs --pose-topic")
    if args.sequence or args.from_rosbag:
        given = [f"--{k.replace('_', '-')}" for k in FRAME_ONLY if getattr(args, k)]
        if given:
            p.error(f"{'--sequence' if args.sequence else '--from-rosbag'} takes frames, "
                    f"poses and times from its input; drop {', '.join(given)}")
        if args.ground_truth:
            p.error("with --sequence, give --ground-truth without a folder: the sequence's own "
                    "ground truth is used")
        if ((args.max_frames is not None and args.max_frames < 1) or args.max_rays < 1
                or args.strip_count < 1):
            p.error("--max-frames, --max-rays and --strip-count must be >= 1")
        if args.rolling and args.origin is not None:
            p.error("--rolling centres the window on the robot; drop --origin")
        return
    if args.rolling or args.max_frames is not None:
        p.error("--rolling and --max-frames need --sequence")
    if args.rosbag or args.video or args.strip or args.export_rosbag:
        p.error("--rosbag, --video, --strip and --export-rosbag need --sequence (or "
                "--from-rosbag)")
