"""Geometry first, classes second: what marks an obstacle, and which points a detection labels.

Every valid depth pixel (finite, > 0) whose world point lies in the height band
``[min_height, max_height]`` above the floor (z = 0) is an obstacle point, whatever the
detector saw: as costmap_2d's obstacle layer does with the same depth image. A detection only
gives its safety class to some of those points (:func:`label_pixels`); obstacle cells that no
detection labels get the ``default`` class. So removing a detection can change a margin,
never remove an obstacle.

Label methods (``params.labels.method``), pixels in the input image (0-based (row, col)):

- ``mask``: the detection's mask pixels;
- ``dilated``: the mask grown by ``dilate_px`` pixels (a disk);
- ``box_depth``: the pixels of the detection's box whose depth lies within
  ``depth_tolerance`` metres of the detection's own depth (the median depth of its mask's
  valid pixels; of the box's, where the mask has none). Robust to poor masks: a lattice rack
  whose mask covers a sixth of its box still labels its bars, not the wall behind them.

Outside its mask a detection may only widen margins: ``dilated`` and ``box_depth`` grow the
labels of classes whose margin is at least ``default``'s (inflation radius); a class with a
narrower margin (static) labels its mask pixels only, so a loose box never shrinks the margin
of a neighbouring obstacle that the detector missed (``labels.narrow_from_box`` lifts that
rule: racks with empty masks then get their static margin from their box).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from riskmap.costmap.geometry import Camera, check_sizes
from riskmap.costmap.params import DEFAULT_CLASS, LabelParams


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(x0, y0, x1, y1) pixel box of a bool mask, half-open; None for an empty mask."""
    rows = np.flatnonzero(mask.any(axis=1))
    if not len(rows):
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    return int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1


def _pixel_box(box, shape) -> tuple[int, int, int, int]:
    """A detectron2 XYXY box (pixels, float) as whole pixels covering it, clipped."""
    h, w = shape
    x0, y0, x1, y1 = (float(v) for v in box)
    return (max(0, int(np.floor(x0))), max(0, int(np.floor(y0))),
            min(w, int(np.ceil(x1))), min(h, int(np.ceil(y1))))


def label_pixels(mask: np.ndarray, box, depth: np.ndarray, labels: LabelParams,
                 grow: bool = True) -> np.ndarray:
    """Bool (H, W): the pixels a detection (``mask`` (H, W) bool, ``box`` XYXY pixels or None
    for the mask's own box) labels with its class under ``labels``; ``grow`` False: the mask
    only, whatever the method."""
    if labels.method == "mask" or not grow:
        return mask
    if labels.method == "dilated":
        if labels.dilate_px == 0 or not mask.any():
            return mask
        d = 2 * labels.dilate_px + 1
        disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (d, d))
        return cv2.dilate(mask.astype(np.uint8), disk).astype(bool)
    box = mask_box(mask) if box is None else _pixel_box(box, mask.shape)
    out = np.zeros(mask.shape, bool)
    if box is None or box[0] >= box[2] or box[1] >= box[3]:
        return out
    x0, y0, x1, y1 = box
    z = depth[y0:y1, x0:x1]
    valid = np.isfinite(z) & (z > 0)
    own = valid & mask[y0:y1, x0:x1]
    ref = z[own] if own.any() else z[valid]
    if not len(ref):
        return out
    out[y0:y1, x0:x1] = valid & (np.abs(z - np.median(ref)) <= labels.depth_tolerance)
    return out


@njit(cache=True, nogil=True)
def _project_band(depth, K, T, zmin, zmax, xyz, band):
    """xyz[v, u] = world point (m) of each valid-depth pixel; band = in [zmin, zmax]."""
    for v in range(depth.shape[0]):
        for u in range(depth.shape[1]):
            z = np.float64(depth[v, u])
            if not (z > 0.0 and z < np.inf):  # NaN fails both
                continue
            xc = (u - K[0, 2]) / K[0, 0] * z
            yc = (v - K[1, 2]) / K[1, 1] * z
            for a in range(3):
                xyz[v, u, a] = T[a, 0] * xc + T[a, 1] * yc + T[a, 2] * z + T[a, 3]
            band[v, u] = zmin <= xyz[v, u, 2] <= zmax


@dataclass(frozen=True)
class FramePoints:
    """A frame's obstacle points and their labels (world m, (N, 3)).

    ``obstacles``: every valid depth point in the height band; ``labelled``: per detection
    (in order) its safety class (None: none) and the obstacle points it labels.
    """

    obstacles: np.ndarray
    labelled: list[tuple[str | None, np.ndarray]]


def frame_points(detections, depth: np.ndarray, camera: Camera, params) -> FramePoints:
    """Obstacle points of one frame and the points each of ``detections`` labels.

    ``depth`` (H, W) planar metres as float32, checked; ``params``: CostmapParams (height
    band and ``labels``). Points are in row-major pixel order, as :func:`backproject`'s.
    """
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    check_sizes(camera, depth)
    h, w = depth.shape
    xyz = np.empty((h, w, 3), np.float64)
    band = np.zeros((h, w), np.bool_)
    _project_band(depth, camera.K, camera.world_from_camera, float(params.min_height),
                  float(params.max_height), xyz, band)
    labelled = []
    floor = params.classes[DEFAULT_CLASS].inflation_radius
    for det in detections:
        grow = (det.safety is None or params.labels.narrow_from_box
                or params.inflation(det.safety).inflation_radius >= floor)
        sel = label_pixels(det.mask, det.box, depth, params.labels, grow) & band
        labelled.append((det.safety, xyz[sel]))
    return FramePoints(xyz[band], labelled)
