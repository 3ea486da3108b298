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

:func:`observe` is the one preprocessing of a frame, for single-frame costmaps and the fused
map alike: checks, the projection of every pixel (one numba pass), the labels, the people and,
for the fused map, the depth rays.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from riskmap.costmap.geometry import Camera, check_depth, project_image, ray_points
from riskmap.costmap.params import DEFAULT_CLASS, CostmapParams, LabelParams
from riskmap.costmap.types import Detection, Human, check_detections, people_of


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


@dataclass(frozen=True)
class Observation:
    """One RGB-D frame's input to a costmap (world metres): what :func:`observe` makes of it.

    ``obstacles`` (K, 3): every valid-depth point in the height band; ``labelled``: per
    detection (in order) its safety class (None: none) and the obstacle points (N, 3) it
    labels; ``humans``: one person (no motion) at the centroid of each human instance's
    labelled points; ``sensor_xy``: the camera's floor position; ``ray_ends_xy`` (M, 2): the
    depth rays' endpoints, None when no rays were asked for.
    """

    obstacles: np.ndarray
    labelled: list[tuple[str | None, np.ndarray]]
    humans: list[Human]
    sensor_xy: tuple[float, float]
    ray_ends_xy: np.ndarray | None = None

    @property
    def points(self) -> dict[str | None, np.ndarray]:
        """The labelled points (N, 2) per safety class (None: no class), the fused map's
        ``points``."""
        out: dict[str | None, list[np.ndarray]] = {}
        for safety, pts in self.labelled:
            out.setdefault(safety, []).append(pts[:, :2])
        return {k: np.concatenate(v) for k, v in out.items()}


def observe(detections: list[Detection], depth: np.ndarray, camera: Camera,
            params: CostmapParams, max_rays: int | None = None) -> Observation:
    """The one preprocessing of an RGB-D frame, for single-frame costmaps and the fused map.

    ``depth`` (H, W) planar metres (checked: 2D, some valid pixel, the camera's size, the
    detections' masks' size and classes). Obstacle points: every valid-depth pixel in the
    height band; labelled points: those each detection labels (``params.labels``); points in
    row-major pixel order, as :func:`~riskmap.costmap.geometry.backproject`'s. Rays (with
    ``max_rays``, e.g. :data:`~riskmap.costmap.params.MAX_RAYS`): at most ``max_rays``
    valid-depth pixels, evenly spread, floor points included (they are the evidence of free
    floor), points above ``max_height`` left out (projected to the floor, a ray to the ceiling
    would clear the cells under it).
    """
    depth = np.ascontiguousarray(check_depth(depth))
    check_detections(detections, depth)
    # One numba pass over the pixels (and one over the rays): every point projected once,
    # labels pick theirs by pixel.
    xyz, band = project_image(camera, depth, params.min_height, params.max_height)
    labelled = []
    floor = params.classes[DEFAULT_CLASS].inflation_radius
    for det in detections:
        grow = (det.safety is None or params.labels.narrow_from_box
                or params.inflation(det.safety).inflation_radius >= floor)
        sel = label_pixels(det.mask, det.box, depth, params.labels, grow) & band
        labelled.append((det.safety, xyz[sel]))
    rays = (None if max_rays is None
            else ray_points(camera, depth, max_rays, params.max_height)[:, :2])
    sensor = (float(camera.position[0]), float(camera.position[1]))
    return Observation(xyz[band], labelled, people_of(labelled, params), sensor, rays)
