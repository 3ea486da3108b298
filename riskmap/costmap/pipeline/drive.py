"""The one drive path: a sequence of RGB-D frames (a rendered drive or a recorded bag) fused
into writers, behind ``tools/costmap.py --sequence/--from-rosbag``, the drive's video and
strip and Table 3's drives.

:func:`fuse_sequence` fuses frames (:class:`RgbdFrame`) one by one and yields the map after
each (:class:`FusedFrame`); :func:`fuse_to_sinks` hands every update, as a
:class:`~riskmap.costmap.types.CostmapFrame`, to each sink (a
:class:`~riskmap.costmap.types.StreamWriter`: a ROS 2 bag, a video, a frame strip), scores the
tracker's velocities against the ground truth when given and returns a
:class:`FusionSummary`; :func:`fuse_drive` reads a drive, picks its grid and detections (a
predictor's, or the sequence's ground truth) and writes the outputs
(:func:`write_drive_outputs`). :func:`sequence_grid` is the grid choice the tools share.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from riskmap.costmap.fusion import FusedCostmap, FusionError, FusionUpdate
from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.io.bag import (
    BagError,
    CostmapBagWriter,
    Topics,
    export_sequence_bag,
    read_rgbd_bag,
)
from riskmap.costmap.io.video import StripWriter, VideoWriter
from riskmap.costmap.params import CostmapParams
from riskmap.costmap.pipeline.frame import FrameCostmap, detections_from_run, save_costmaps
from riskmap.costmap.pipeline.sequence import (
    TrackingQuality,
    ground_truth_detector,
    path_grid,
    run_detector,
    sequence_frames,
    truth_at,
    velocity_errors,
)
from riskmap.costmap.types import CostmapFrame, Human, RgbdFrame, RobotPose
from riskmap.data.sequence import read_sequence
from riskmap.utils.atomic import write_json

log = logging.getLogger(__name__)

# frame index -> ground-truth people's floor positions (P, 2, m) and velocities (P, 2, m/s)
Truth = Callable[[int], tuple[np.ndarray, np.ndarray]]


def sequence_grid(xy: np.ndarray, params: CostmapParams, *, rolling: bool = False,
                  size: tuple[float, float] = (10.0, 10.0), resolution: float = 0.05,
                  origin: tuple[float, float] | None = None) -> GridSpec:
    """The map of a drive over robot positions ``xy`` (N, 2, m): a ``size`` (m) window on the
    first position with ``rolling``, a ``size`` map from ``origin`` (m) when given, else a
    world-fixed map over the whole path (:func:`~riskmap.costmap.pipeline.sequence.path_grid`)."""
    if rolling:
        return GridSpec.centred(float(xy[0, 0]), float(xy[0, 1]), *size, resolution)
    if origin is not None:
        return GridSpec(int(round(size[0] / resolution)), int(round(size[1] / resolution)),
                        resolution, origin[0], origin[1])
    return path_grid(xy, params, resolution)


@dataclass
class FusionSummary:
    """What :func:`fuse_to_sinks` did: one record per frame (times, counts, update ms, and
    with a ground truth the tracker's velocity errors), the tracking quality (None without a
    ground truth), the last update and the fused map itself."""

    records: list[dict]
    tracking: TrackingQuality | None
    last: FusedFrame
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
                  max_rays: int = 20000) -> FusionSummary:
    """Fuse ``frames`` on ``grid`` (with ``rolling``, a window that follows the robot) and add
    each update to every sink (closed on success, aborted on an error: no partial file).
    ``truth``: the ground truth of frame k's people, for the tracker's velocity errors. Sinks
    whose ``needs_obstacles`` is true get the fused marks (for class colours)."""
    fusion = FusedCostmap(params, grid, rolling=rolling)
    records, errors, last = [], [], None
    marks = any(getattr(s, "needs_obstacles", False) for s in sinks)
    with contextlib.ExitStack() as stack:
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
                out = CostmapFrame(fused.t_s, g, fused.semantic, fused.classic, r,
                                   tuple(fused.humans), fusion.obstacles() if marks else None)
                for s in sinks:
                    s.add(out)
            log.info("frame %s (t = %.2f s): %d marked, %d cleared, %d decayed, %d people, "
                     "%.1f ms", fused.name, fused.t_s, upd.marked, upd.cleared, upd.decayed,
                     len(fused.humans), fused.seconds * 1e3)
            last = fused
    if last is None:
        raise FusionError("no frames to fuse")
    return FusionSummary(records, TrackingQuality.of(errors) if truth is not None else None,
                         last, fusion)


@dataclass(frozen=True)
class FusedFrame:
    """The fused map after frame ``index``: ``semantic`` and ``classic`` uint8 (H, W) on
    ``grid`` (its origin moves with a rolling window), the robot's pose, ``humans`` (every
    track at ``t_s``, predicted at constant velocity, with ``track_id``), ``observed`` (the
    tracks this frame saw), the :class:`FusionUpdate` and ``seconds``, the wall time of the
    whole update (projection of the frame included)."""

    index: int
    name: str
    t_s: float
    grid: GridSpec
    semantic: np.ndarray
    classic: np.ndarray
    robot: RobotPose
    humans: list[Human]
    observed: list[Human]
    update: FusionUpdate
    seconds: float


def fuse_sequence(frames: Iterable[RgbdFrame], params: CostmapParams, grid: GridSpec, *,
                  rolling: bool = False, max_rays: int = 20000, copy: bool = True,
                  fusion: FusedCostmap | None = None) -> Iterator[FusedFrame]:
    """Fuse ``frames`` (strictly increasing ``t_s``) one by one into a :class:`FusedCostmap`
    on ``grid`` (world-fixed, or with ``rolling`` the window's size and anchor) and yield the
    map after each. ``copy=False`` yields the live arrays (valid until the next frame);
    ``fusion``: continue an existing map instead (``params``, ``grid`` and ``rolling`` are
    then its own)."""
    fusion = FusedCostmap(params, grid, rolling=rolling) if fusion is None else fusion
    for i, fr in enumerate(frames):
        robot = fr.robot or RobotPose(float(fr.camera.position[0]),
                                      float(fr.camera.position[1]), fr.camera.yaw)
        start = time.perf_counter()
        try:
            upd = fusion.update_frame(fr.detections, fr.depth, fr.camera, fr.t_s, robot,
                                      max_rays)
        except FusionError as e:
            raise FusionError(f"frame {fr.name or i}: {e}") from None
        seconds = time.perf_counter() - start
        semantic, classic = ((fusion.semantic.copy(), fusion.classic.copy()) if copy
                             else (fusion.semantic, fusion.classic))
        yield FusedFrame(i, fr.name, float(fr.t_s), fusion.grid, semantic, classic, robot,
                         list(fusion.humans), list(fusion.observed), upd, seconds)



def write_drive_outputs(frames: Iterable[RgbdFrame], params: CostmapParams, grid: GridSpec,
                        out: str | os.PathLike, name: str, *, n: int, fps: float, title: str,
                        map_title: str, header: dict, truth: Truth | None = None,
                        rolling: bool = False, max_rays: int = 20000, rosbag: str | None = None,
                        video: str | None = None, strip: str | None = None,
                        strip_count: int = 4) -> dict:
    """Fuse ``frames`` (``n`` of them, ``fps`` per second) and write the outputs under
    ``out`` named ``name``: the video and strip titled ``title``, the last map's figure
    ``map_title``; ``header`` opens the fusion json. Returns ``{output: path}``."""
    sinks = {}
    if rosbag:
        sinks["rosbag"] = CostmapBagWriter(rosbag)
    if video:
        sinks["video"] = VideoWriter(video, fps=fps, params=params, title=title)
    if strip:
        sinks["strip"] = StripWriter(strip, n, count=strip_count, params=params, title=title)
    summary = fuse_to_sinks(frames, params, grid, list(sinks.values()), truth,
                            rolling=rolling, max_rays=max_rays)
    fusion, last = summary.fusion, summary.last
    result = FrameCostmap(last.grid, last.semantic, last.classic, fusion.obstacles(),
                          list(fusion.humans), last.robot,
                          ~fusion.seen if params.track_unknown else None, params)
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
    return paths



def fuse_drive(params: CostmapParams, out: str | os.PathLike, *, sequence=None, bag=None,
               topics: Topics | None = None, bag_options: dict | None = None,
               make_predictor=None,
               source: str = "ground truth", name: str = "fused", max_frames: int | None = None,
               rolling: bool = False, size: tuple[float, float] = (10.0, 10.0),
               resolution: float = 0.05, origin: tuple[float, float] | None = None,
               max_rays: int = 20000, rosbag: str | None = None, video: str | None = None,
               strip: str | None = None, strip_count: int = 4,
               export_rosbag: str | None = None, depth_encoding: str = "32FC1") -> dict:
    """Fuse a rendered ``sequence`` folder or a recorded ``bag`` (with ``topics`` and
    :func:`~riskmap.costmap.io.bag.read_rgbd_bag`'s ``bag_options``) and write its outputs under
    ``out`` (:func:`write_drive_outputs`). Detections: ``make_predictor()`` (e.g. a
    ``RunPredictor``, named ``source``; called once the drive is read and checked, so a bad
    input fails before the model loads), else the sequence's ground truth (a bag has none).
    ``export_rosbag``: also write the sequence as a camera recording, first, so a frame it
    cannot export fails before the fusion's work. Returns ``{output: path}``."""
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
        seq = read_sequence(sequence)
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
        max_rays=max_rays, rosbag=rosbag, video=video, strip=strip, strip_count=strip_count)
    paths.update(exported)
    return paths
