"""Frames fused over time into one semantic and one classic costmap, updated incrementally:
Nav2's layered costmap over the layers of ``params.plugins`` (:mod:`riskmap.costmap.layers`).

Per update (:meth:`FusedCostmap.update`): a rolling window first moves (optional; the grid
re-centres on the robot, its origin snapped to whole cells of a fixed anchor, so world-fixed
cells keep their world coordinates exactly; the masters shift, each layer shifts its own state);
then every layer's :meth:`~riskmap.costmap.layers.base.Layer.update_bounds` runs once, in order, the
shared :class:`~riskmap.costmap.layers.obstacle.ObstacleLayer` first (decay, ray-trace clearing,
marking, labels: see that module), the per-class inflation layers re-inflate the windows whose
cells changed, the social layer moves its people to the tracker's prediction for the update's
time (a person unseen for longer than the human class's ``persistence_s`` is dropped); last,
each master is recomputed by :func:`~riskmap.costmap.master.combine` in the union of its layers'
windows. The semantic master's layers are ``params.plugins``; the classic master's are the same
obstacle layer, one inflation with ``classic``, and unknown space. The result equals
:meth:`FusedCostmap.full_recompute` (the single-frame path over the fused state) cell for cell.

Cells ever crossed by a ray or holding a reading are known; the others are unknown (255)
with ``track_unknown``. Distances and positions are world metres; boxes are cells
``(row0, row1, col0, col1)``, half-open, of the current grid.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from riskmap.costmap.costs import UNKNOWN
from riskmap.costmap.errors import CostmapError
from riskmap.costmap.geometry import (
    Box,
    Camera,
    GridSpec,
    merge,
    shift_array,
    union,
)
from riskmap.costmap.labels import Observation, observe
from riskmap.costmap.layers import build_layers, layer_of
from riskmap.costmap.layers.base import LayerUpdate
from riskmap.costmap.layers.obstacle import ObstacleGrid, ObstacleLayer
from riskmap.costmap.layers.social import SocialLayer
from riskmap.costmap.master import classic_costmap, combine, semantic_costmap
from riskmap.costmap.params import (
    DEFAULT_CLASS,
    MAX_RAYS,
    CostmapParamError,
    CostmapParams,
    check_class_name,
    valid_class_names,
)
from riskmap.costmap.tracker import HumanTracker
from riskmap.costmap.types import Detection, Human


class FusionError(CostmapError):
    """Bad input to the fused costmap: a field's shape or values, or a time going back."""


@dataclass(frozen=True)
class FusionUpdate:
    """What one update changed.

    ``windows``: boxes (cells of the grid after the update) where the semantic or classic
    master was recomputed, as Nav2's updateBounds; ``shift``: (rows, cols) the rolling window
    moved (the cell [r, c] of before is [r - rows, c - cols] now); ``marked``: obstacle cells
    marked where there were none; ``cleared``, ``decayed``: class marks (cell, class) removed
    by rays and by decay; ``track_labelled``: obstacle points labelled human by a tracked
    person whom the frame's detections missed (``social.track_label_radius``), and
    ``track_points`` those points ((N, 2) world m).
    """

    windows: tuple[Box, ...]
    shift: tuple[int, int]
    marked: int
    cleared: int
    decayed: int
    track_labelled: int = 0
    track_points: np.ndarray | None = None

    @property
    def bounds(self) -> Box | None:
        """The union of the windows, or None when nothing was recomputed."""
        return union(self.windows) if self.windows else None


def _xy_array(value, where: str) -> np.ndarray:
    """(N, 2) float64 finite world points from (N, >=2) input; FusionError otherwise."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 0:
        return np.empty((0, 2), np.float64)
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise FusionError(f"{where}: expected N x 2 world points (x, y in metres), got shape "
                          f"{arr.shape}")
    arr = arr[:, :2]
    if not np.isfinite(arr).all():
        raise FusionError(f"{where}: points must be finite (drop no-depth readings before)")
    return arr




class FusedCostmap:
    """Semantic and classic costmaps fused over RGB-D frames, updated incrementally.

    ``grid``: the map grid (world-fixed), or with ``rolling`` the size, resolution and the
    anchor origin of a window that re-centres on the robot every update (Nav2's
    rolling_window). ``tracker``: the people tracker (default: one that drops a person unseen
    for longer than the human class's ``persistence_s``). ``layers`` are the semantic map's
    layers (``params.plugins``), ``classic_layers`` the classic map's; they share one
    :class:`~riskmap.costmap.layers.obstacle.ObstacleLayer` (``obstacle``). ``semantic`` and
    ``classic`` are the current uint8 costmaps (H, W), ``grid`` the current grid, ``humans``
    the people as predicted for the last update's time, ``observed`` the tracks the last
    update saw (their positions then, velocities as estimated), ``social`` their proxemic
    costs (uint8 layer), ``seen`` the known cells (bool), ``observation`` the last
    :meth:`update_frame`'s :class:`~riskmap.costmap.labels.Observation` (the frame's points;
    None after a plain :meth:`update`, replaced by the next frame's); treat them as read-only.
    """

    def __init__(self, params: CostmapParams, grid: GridSpec, *, rolling: bool = False,
                 tracker: HumanTracker | None = None):
        self.params = params
        self.rolling = rolling
        self.grid = grid
        self._anchor = (grid.origin_x, grid.origin_y)
        self._offset = (0, 0)  # (rows, cols) of the window's cell (0, 0) from the anchor
        self.names = valid_class_names()  # at most MAX_CLASSES: CostmapParams checks
        human = params.classes[params.social.human_class].persistence_s
        self.tracker = (HumanTracker(max_missed=None, max_age_s=human) if tracker is None
                        else tracker)
        self.obstacle = ObstacleLayer(params, grid, track_unknown=params.track_unknown)
        self.layers = build_layers(params, self.obstacle, grid, tracker=self.tracker)
        self.classic_layers = build_layers(params, self.obstacle, grid, map="classic")
        self._social = layer_of(self.layers, SocialLayer)
        # Each layer updates once per update, the shared obstacle layer first.
        self._updating = list({id(la): la for la in [*self.layers, *self.classic_layers]
                               }.values())
        fill = UNKNOWN if params.track_unknown else 0
        self.semantic = np.full(grid.shape, fill, np.uint8)
        self.classic = np.full(grid.shape, fill, np.uint8)
        self.t_s: float | None = None
        self._t0: float | None = None
        self._res = grid.resolution
        self.observation: Observation | None = None

    @property
    def bits(self) -> np.ndarray:
        return self.obstacle.bits

    @property
    def classic_bits(self) -> np.ndarray:
        return self.obstacle.geometry

    @property
    def seen(self) -> np.ndarray:
        return self.obstacle.known

    @property
    def social(self) -> np.ndarray:
        return (self._social.costs if self._social is not None
                else np.zeros(self.grid.shape, np.uint8))

    @property
    def humans(self) -> list[Human]:
        return self._social.humans if self._social is not None else []

    @property
    def observed(self) -> list[Human]:
        return self._social.observed if self._social is not None else []

    # ------------------------------------------------------------------------ update

    def update(self, points: Mapping[str | None, np.ndarray] | None, sensor_xy,
               ray_ends_xy, t_s: float, robot_pose=None, humans=(), obstacles=None
               ) -> FusionUpdate:
        """Fuse one frame observed at ``t_s`` seconds (strictly increasing).

        ``points``: class name (a safety class, ``default``, or None = no class) -> labelled
        points (N, >=2, world m), obstacles too; ``obstacles``: the frame's other obstacle
        points (K, >=2, m; they get a class only where a label meets them);
        ``sensor_xy``: the sensor's floor position (m), where every
        ray starts; ``ray_ends_xy``: (M, >=2) endpoints of the frame's depth rays (m);
        ``robot_pose``: (x, y[, yaw]) or an object with ``.x``/``.y``, the rolling window's
        centre (default: the sensor); ``humans``: the positions (x, y) m, or
        :class:`~riskmap.costmap.types.Human` s, of the people seen (their velocities come
        from the tracker).
        """
        self.observation = None  # update_frame sets its frame's once this update is done
        t_s = float(t_s)
        if not math.isfinite(t_s):
            raise FusionError(f"t_s must be a finite time in seconds, got {t_s}")
        if self.t_s is not None and not t_s > self.t_s:
            raise FusionError(f"t_s must increase from update to update: got {t_s} after "
                              f"{self.t_s}; pass each frame's own timestamp")
        sensor = _xy_array(np.reshape(np.asarray(sensor_xy, np.float64), (1, -1)), "sensor_xy")
        if len(sensor) != 1:
            raise FusionError("sensor_xy: expected one world position (x, y in metres)")
        sensor = sensor[0]
        ends = _xy_array(ray_ends_xy, "ray_ends_xy")
        pts = {}
        for name, p in (points or {}).items():
            key = DEFAULT_CLASS if name is None else name
            try:
                check_class_name(key, "points")
            except CostmapParamError as e:
                raise FusionError(str(e)) from None
            pts[key] = _xy_array(p, f"points[{name!r}]")
        geometry = _xy_array(obstacles if obstacles is not None else [], "obstacles")
        people = _xy_array([(h.x, h.y) if isinstance(h, Human) else h for h in humans],
                           "humans")
        track_pts = self._track_label_points(t_s, people, geometry)
        if len(track_pts):
            human = self.params.social.human_class
            pts[human] = np.concatenate([pts[human], track_pts]) if human in pts else track_pts
        shift = (0, 0)
        if self.rolling:
            centre = sensor if robot_pose is None else _pose_xy(robot_pose)
            shift = self._recentre(*centre)
        if self._t0 is None:
            self._t0 = t_s
        t = t_s - self._t0
        self.t_s = t_s
        upd = LayerUpdate(t, t_s, self.grid, shift, sensor, ends, pts, geometry, people)
        bounds = {id(la): la.update_bounds(upd) for la in self._updating}
        windows = []
        for layers, master in ((self.layers, self.semantic),
                               (self.classic_layers, self.classic)):
            boxes = merge([b for la in layers for b in bounds[id(la)]])
            for b in boxes:
                combine(layers, master, b)
            windows += boxes
        ob = self.obstacle
        return FusionUpdate(tuple(merge(windows)), shift, ob.marked, ob.cleared, ob.decayed,
                            len(track_pts), track_pts)

    def _track_label_points(self, t_s: float, people: np.ndarray, geometry: np.ndarray
                            ) -> np.ndarray:
        """The frame's obstacle points (K, 2, m) within ``social.track_label_radius`` of a
        live track's predicted position at ``t_s`` that no person seen now is within the
        tracker's reach of: where the detector missed a person the tracker still follows."""
        radius = self.params.social.track_label_radius
        if radius <= 0 or not len(geometry):
            return np.empty((0, 2), np.float64)
        reach = getattr(self.tracker, "max_distance", 1.0)
        near = np.zeros(len(geometry), bool)
        for h in self.tracker.predict(t_s):
            if len(people) and np.min(np.hypot(people[:, 0] - h.x, people[:, 1] - h.y)) <= reach:
                continue  # seen in this frame: its detection labels it
            near |= np.hypot(geometry[:, 0] - h.x, geometry[:, 1] - h.y) <= radius
        return geometry[near]

    def update_frame(self, detections: list[Detection], depth: np.ndarray, camera: Camera,
                     t_s: float, robot_pose=None, max_rays: int = MAX_RAYS) -> FusionUpdate:
        """:meth:`update` with one RGB-D frame's detections: the frame's points and at most
        ``max_rays`` depth rays (:func:`~riskmap.costmap.labels.observe`)."""
        obs = observe(detections, depth, camera, self.params, max_rays)
        upd = self.update(obs.points, obs.sensor_xy, obs.ray_ends_xy, t_s, robot_pose,
                          obs.humans, obs.obstacles)
        self.observation = obs
        return upd

    def _recentre(self, x: float, y: float) -> tuple[int, int]:
        """Move the window so that world (x, y) lies in its centre cell; the shift in cells.
        The masters shift here, each layer in its next :meth:`update_bounds`."""
        g, res = self.grid, self._res
        row = int(math.floor((y - self._anchor[1]) / res)) - g.height // 2
        col = int(math.floor((x - self._anchor[0]) / res)) - g.width // 2
        dr, dc = row - self._offset[0], col - self._offset[1]
        if dr == 0 and dc == 0:
            return (0, 0)
        self._offset = (row, col)
        # Origins from the anchor and whole cells: no drift, world-fixed cells stay aligned.
        self.grid = GridSpec(g.width, g.height, res, self._anchor[0] + col * res,
                             self._anchor[1] + row * res)
        fill = UNKNOWN if self.params.track_unknown else 0
        shift_array(self.semantic, dr, dc, fill)
        shift_array(self.classic, dr, dc, fill)
        return (dr, dc)

    # ------------------------------------------------------------------------ state

    def obstacles(self) -> ObstacleGrid:
        """The class marks of the current grid (a copy), as a single frame's obstacle grid."""
        return self.obstacle.obstacles()

    def _age(self) -> float:
        return 0.0 if self._t0 is None else self.t_s - self._t0

    def class_bits(self) -> tuple[np.ndarray, np.ndarray]:
        """The class bits and classic (obstacle) bits derived from the state at the last
        update: a finite-persistence mark counts while its age is within ``persistence_s``,
        labels on obstacle cells only, ``default`` on the others."""
        return self.obstacle.class_bits(self._age())

    def full_recompute(self) -> tuple[np.ndarray, np.ndarray]:
        """(semantic, classic) costmaps recomputed from scratch over the whole grid from the
        fused state (class marks and times, known cells, predicted people) by the
        single-frame path (the same layers and combine rule); new arrays."""
        bits, _ = self.class_bits()
        unknown = ~self.obstacle.known if self.params.track_unknown else None
        obstacles = ObstacleGrid(self.grid, bits, self.names)
        return (semantic_costmap(obstacles, self.params, self.humans, unknown),
                classic_costmap(obstacles, self.params, unknown))


def _pose_xy(pose) -> tuple[float, float]:
    if hasattr(pose, "x") and hasattr(pose, "y"):
        return float(pose.x), float(pose.y)
    try:
        x, y = (float(v) for v in list(pose)[:2])
    except (TypeError, ValueError):
        raise FusionError(f"robot_pose: expected (x, y[, yaw]) in metres or an object with "
                          f".x and .y, got {pose!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise FusionError(f"robot_pose: position must be finite, got ({x}, {y})")
    return x, y
