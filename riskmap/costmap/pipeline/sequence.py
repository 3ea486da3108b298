"""A rendered sequence (``tools/render_dataset.py --sequence``) fused over time, and the people
tracker's velocity error against the renderer's ground truth.

The raw files are read by :func:`riskmap.data.sequence.read_sequence` (times, robot and camera
poses, one camera, people's ground truth); this module turns its frames into
:class:`~riskmap.costmap.types.RgbdFrame` s with detections from the ground truth or from a
trained run. Positions are world metres (z up, floor z = 0), velocities m/s, times seconds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from riskmap.costmap.geometry import Camera, GridSpec
from riskmap.costmap.params import CostmapParams
from riskmap.costmap.pipeline.frame import (
    detections_from_ground_truth,
    detections_from_run,
    read_depth_file,
    read_image,
)
from riskmap.costmap.types import Detection, FrameError, Human, RgbdFrame, RobotPose
from riskmap.data.sequence import Sequence

# The farthest (m) a track may be from a ground-truth person to count as that person.
MATCH_DISTANCE_M = 1.0

# detections of one frame from its files (``Sequence.paths(k)``)
Detector = Callable[[dict], list[Detection]]


def ground_truth_detector(seq: Sequence) -> Detector:
    """Detections of a sequence frame from its index EXR and the layout's ``scene.json``."""
    scene = seq.raw / "scene.json"
    return lambda paths: detections_from_ground_truth(paths["index"], scene,
                                                      (seq.height, seq.width))


def run_detector(predictor) -> Detector:
    """Detections of a sequence frame by a trained run (``RunPredictor``) on its image."""
    return lambda paths: detections_from_run(predictor, read_image(paths["images"]))


def sequence_frames(seq: Sequence, detect: Detector, frames: range | None = None
                    ) -> Iterator[RgbdFrame]:
    """The frames ``frames`` (default all) of ``seq`` as fusion input: time, detections,
    depth, the sequence's camera with the frame's pose, and the robot's pose.

    A depth image whose size is not the camera's is a :class:`FrameError` naming both files.
    """
    for k in range(len(seq)) if frames is None else frames:
        paths = seq.paths(k)
        depth = read_depth_file(paths["depth"])
        if depth.shape != (seq.height, seq.width):
            raise FrameError(f"{paths['depth']}: depth is {depth.shape[1]}x{depth.shape[0]} px "
                             f"but the camera {paths['cameras']} is {seq.width}x{seq.height} "
                             "px; depth and camera must come from the same render")
        try:
            dets = detect(paths)
        except FrameError as e:
            raise FrameError(f"frame {seq.stems[k]} ({paths['index']}): {e}") from None
        camera = Camera(seq.width, seq.height, seq.K, seq.world_from_camera[k])
        x, y, yaw = (float(v) for v in seq.robot[k])
        yield RgbdFrame(float(seq.times[k]), dets, depth, camera, RobotPose(x, y, yaw),
                          seq.stems[k])


def path_grid(xy: np.ndarray, params: CostmapParams, resolution: float) -> GridSpec:
    """A world-fixed grid over the robot's positions ``xy`` (N, 2, m) grown by what a frame
    can reach: the farther of the two ranges plus the widest inflation radius, on whole
    cells of ``resolution`` m from the world origin."""
    margin = (max(params.obstacle_max_range, params.raytrace_max_range)
              + max(c.inflation_radius for c in (*params.classes.values(), params.classic)))
    lo = np.floor((np.min(xy, axis=0) - margin) / resolution).astype(int)
    hi = np.ceil((np.max(xy, axis=0) + margin) / resolution).astype(int)
    w, h = (int(v) for v in hi - lo)
    return GridSpec(w, h, resolution, float(lo[0] * resolution), float(lo[1] * resolution))


def truth_at(seq: Sequence, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Ground truth of frame ``k``: people's floor positions (P, 2, m) and velocities (P, 2,
    m/s), in pass-index order."""
    people = [seq.people[i] for i in sorted(seq.people)]
    xy = np.array([p.positions[k, :2] for p in people], np.float64).reshape(-1, 2)
    v = np.array([p.velocities[k, :2] for p in people], np.float64).reshape(-1, 2)
    return xy, v


def velocity_errors(tracks: list[Human], truth_xy: np.ndarray, truth_v: np.ndarray,
                    max_distance: float = MATCH_DISTANCE_M) -> np.ndarray:
    """|v_track − v_true| (m/s) of each track with a velocity, matched one to one to the
    nearest ground-truth person within ``max_distance`` m (closest pairs first); tracks
    without a match within it are left out."""
    moving = [h for h in tracks if h.vx is not None and h.vy is not None]
    pairs = sorted((math.hypot(h.x - gx, h.y - gy), i, j)
                   for i, h in enumerate(moving) for j, (gx, gy) in enumerate(truth_xy))
    used_t, used_g, out = set(), set(), []
    for d, i, j in pairs:
        if d > max_distance or i in used_t or j in used_g:
            continue
        used_t.add(i)
        used_g.add(j)
        out.append(math.hypot(moving[i].vx - truth_v[j, 0], moving[i].vy - truth_v[j, 1]))
    return np.array(out, np.float64)


@dataclass(frozen=True)
class TrackingQuality:
    """The tracker's velocity error (m/s) over a sequence: ``mean_mps``, ``p95_mps`` (95th
    percentile), ``samples`` (track-frames matched to a ground-truth person) and ``frames``
    (frames with at least one); means are NaN without samples."""

    mean_mps: float
    p95_mps: float
    samples: int
    frames: int

    @classmethod
    def of(cls, per_frame: list[np.ndarray]) -> TrackingQuality:
        errors = np.concatenate([np.empty(0), *per_frame])
        if not len(errors):
            return cls(math.nan, math.nan, 0, 0)
        return cls(float(errors.mean()), float(np.percentile(errors, 95)), len(errors),
                   sum(len(e) > 0 for e in per_frame))

    def as_dict(self) -> dict:
        """JSON-ready (NaN as None)."""
        nan = math.isnan(self.mean_mps)
        return {"mean_mps": None if nan else self.mean_mps,
                "p95_mps": None if nan else self.p95_mps,
                "samples": self.samples, "frames": self.frames,
                "match_distance_m": MATCH_DISTANCE_M}

    def describe(self) -> str:
        if not self.samples:
            return (f"no track with a velocity came within {MATCH_DISTANCE_M:g} m of a "
                    "ground-truth person")
        return (f"mean {self.mean_mps:.3f} m/s, 95th percentile {self.p95_mps:.3f} m/s over "
                f"{self.samples} track-frames in {self.frames} frames")
