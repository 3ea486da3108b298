"""Sequences of the built-in hall: one smooth robot path at constant speed, people walking at
constant velocities, and the per-frame records of both (pure numpy; no bpy).

Frames: Blender world (z up, metres, floor z = 0, the hall's inner corner at the origin),
yaw in radians about +z (0 = along +x). Frame k is at t_k = k / fps seconds; the robot is at
arc length ``speed * t_k`` along its path and person p at ``start_p + velocity_p * t_k``.
Scenario drives (:mod:`riskmap.render.scenarios`) plan their own straight path and
keyframed people into the same :class:`SequencePlan`.

Free floor: the built-in hall's camera mesh has a vertex every ``grid`` m of floor, free
(weight 1) when it keeps :data:`riskmap.render.cameras.CAMERA_CLEARANCE_M` from every object
footprint. The path only crosses the edges between two neighbouring free vertices and the
grid squares whose four corners are free: footprints at least 0.1 m wide (all of the hall's)
grown by the 0.45 m clearance are at least 1 m wide, so any footprint reaching into such an
edge or square would contain one of its free corners.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from riskmap.data.sequence import in_view
from riskmap.render.cameras import CAMERA_GRID_M, world_from_camera
from riskmap.render.settings import RenderError, RenderSettings

# The camera on the robot: height above the floor (m, inside the built-in camera heights of
# 0.3-1.5 m, high enough to see people whole), pitch (deg, a little down: the floor ahead).
CAMERA_HEIGHT_M = 1.2
CAMERA_PITCH_DEG = -5.0
# Corners of the path are rounded over up to this far (m) before and after the corner; the
# rounded corner stays within PATH_SLACK_M (m, L-infinity) of the free edges and squares.
FILLET_M = 1.0
PATH_SLACK_M = 0.2
# Walking people: speed range (m/s) and the distance (m) they keep from the hall's walls.
WALK_SPEED_MPS = (0.5, 1.5)
WALL_MARGIN_M = 0.5
# Headings drawn per person before the longest one inside the hall is taken.
HEADING_TRIES = 16
MAX_LEGS = 1000
_STEP_M = 0.05  # spacing of the samples of line-of-sight tests and of the dense path
TURN_COST_M = 0.25  # path cost (m) per 45 degrees of turn: straighter routes are cheaper
# Headings 0..7 of the robot's grid moves, 45 degrees apart counter-clockwise from +x.
_DIRECTIONS = [(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)]
# sequence.json's dense path: a sample every PATH_SPACING_M (m) of arc length.
PATH_SPACING_M = 0.1
# people_in_view_6m of sequence.json: a person within this floor distance (m) and in the
# camera's horizontal field of view.
VIEW_DISTANCE_M = 6.0


def frame_times(num_frames: int, fps: float) -> np.ndarray:
    """t_k = k / fps seconds of frames k = 0 .. num_frames - 1."""
    return np.arange(num_frames) / float(fps)


@dataclass
class FloorGrid:
    """Free floor vertices: ``free[i, j]`` is the vertex at world
    (x0 + i * grid, y0 + j * grid) metres."""

    x0: float
    y0: float
    grid: float
    free: np.ndarray  # (nx, ny) bool

    @classmethod
    def from_positions(cls, positions: np.ndarray, grid: float = 1.0) -> FloorGrid:
        """The grid of camera positions (N, 3) m that lie on a ``grid`` m lattice."""
        xy = np.asarray(positions, float)[:, :2]
        lo = xy.min(axis=0)
        ij = (xy - lo) / grid
        if not np.allclose(ij, np.round(ij), atol=1e-4):
            raise RenderError("--sequence needs camera positions on a regular floor grid (the "
                              "built-in hall's camera mesh); this scene's are not")
        ij = np.round(ij).astype(int)
        free = np.zeros(ij.max(axis=0) + 1, bool)
        free[ij[:, 0], ij[:, 1]] = True
        return cls(float(lo[0]), float(lo[1]), grid, free)

    def world(self, cell) -> np.ndarray:
        return np.array([self.x0 + cell[0] * self.grid, self.y0 + cell[1] * self.grid])

    def _is_free(self, i: int, j: int) -> bool:
        nx, ny = self.free.shape
        return 0 <= i < nx and 0 <= j < ny and bool(self.free[i, j])

    def move(self, cell, h: int):
        """The vertex one step from ``cell`` in direction ``h`` (0..7, 45 degrees apart from
        +x), or None unless it is free; a diagonal step also needs both vertices beside it
        free (it crosses a square with four free corners)."""
        di, dj = _DIRECTIONS[h % 8]
        i, j = cell
        if not self._is_free(i + di, j + dj):
            return None
        if di and dj and not (self._is_free(i + di, j) and self._is_free(i, j + dj)):
            return None
        return (i + di, j + dj)

    def point_free(self, xy, slack: float = 1e-6) -> bool:
        """Whether world (x, y) m lies within ``slack`` m (L-infinity) of an edge between two
        free vertices or of a square with four free corners."""
        u, v = (xy[0] - self.x0) / self.grid, (xy[1] - self.y0) / self.grid
        r = slack / self.grid
        iu, iv = math.floor(u), math.floor(v)
        for i in range(iu - 1, iu + 2):
            du = max(i - u, u - i - 1, 0.0)  # to the interval [i, i + 1]
            for j in range(iv - 1, iv + 2):
                dv = max(j - v, v - j - 1, 0.0)
                if not self._is_free(i, j):
                    continue
                right, up = self._is_free(i + 1, j), self._is_free(i, j + 1)
                if right and max(du, abs(v - j)) <= r:  # the edge along x
                    return True
                if up and max(abs(u - i), dv) <= r:  # the edge along y
                    return True
                if right and up and self._is_free(i + 1, j + 1) and max(du, dv) <= r:
                    return True
        return False

    def segment_free(self, a, b) -> bool:
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(2, int(math.ceil(np.linalg.norm(b - a) / _STEP_M)) + 1)
        return all(self.point_free(a + (b - a) * f) for f in np.linspace(0.0, 1.0, n))



# A robot state: (vertex, heading 0..7). A move turns by at most 90 degrees (two headings)
# and steps to a neighbour in the new heading, so no corner of the path is sharper than that.
State = tuple[tuple[int, int], int]


def _moves(grid: FloorGrid, state: State):
    """(next state, cost) pairs: cost = step length (m) + TURN_COST_M per 45 degrees."""
    cell, h = state
    for turn in (0, -1, 1, -2, 2):
        nxt = grid.move(cell, h + turn)
        if nxt is not None:
            di, dj = _DIRECTIONS[(h + turn) % 8]
            yield (nxt, (h + turn) % 8), grid.grid * math.hypot(di, dj) + TURN_COST_M * abs(turn)


def _largest_loop(grid: FloorGrid) -> list[State]:
    """The largest strongly connected set of states (sorted): from each of them the robot
    can reach every other one, so a path inside it never ends in a dead end (Kosaraju)."""
    states = [((int(i), int(j)), h) for i, j in np.argwhere(grid.free) for h in range(8)]
    succ = {s: [n for n, _ in _moves(grid, s)] for s in states}
    pred: dict[State, list[State]] = {s: [] for s in states}
    for s, ns in succ.items():
        for n in ns:
            pred[n].append(s)
    order, seen = [], set()
    for root in states:  # post-order of an iterative depth-first search
        if root in seen:
            continue
        seen.add(root)
        stack = [(root, iter(succ[root]))]
        while stack:
            node, it = stack[-1]
            nxt = next((n for n in it if n not in seen), None)
            if nxt is None:
                order.append(node)
                stack.pop()
            else:
                seen.add(nxt)
                stack.append((nxt, iter(succ[nxt])))
    best: list[State] = []
    assigned: set = set()
    for root in reversed(order):
        if root in assigned:
            continue
        comp, todo = [], [root]
        assigned.add(root)
        while todo:
            node = todo.pop()
            comp.append(node)
            for n in pred[node]:
                if n not in assigned:
                    assigned.add(n)
                    todo.append(n)
        if len(comp) > len(best):
            best = comp
    return sorted(best)


def _shortest(grid: FloorGrid, start: State) -> tuple[dict, dict]:
    """Dijkstra over states from ``start``: (cost, predecessor) per reachable state."""
    dist, prev = {start: 0.0}, {start: None}
    heap = [(0.0, start)]
    while heap:
        d, s = heapq.heappop(heap)
        if d > dist[s]:
            continue
        for n, w in _moves(grid, s):
            if d + w < dist.get(n, math.inf) - 1e-9:
                dist[n], prev[n] = d + w, s
                heapq.heappush(heap, (d + w, n))
    return dist, prev


def _chain(prev: dict, goal: State) -> list[State]:
    states = [goal]
    while prev[states[-1]] is not None:
        states.append(prev[states[-1]])
    return states[::-1]


def _turn_ok(a, b) -> bool:
    """Whether direction ``b`` turns from ``a`` by at most 90 degrees."""
    return float(np.dot(a, b)) >= -1e-9


def _pull_string(grid: FloorGrid, points: list[np.ndarray], heading) -> list[np.ndarray]:
    """Drop the vertices of a polyline that a free straight segment can skip, keeping every
    corner at most 90 degrees (greedy; ``heading``: the direction of arrival at the first
    point). The polyline's own corners are at most 90 degrees, so one step always fits."""
    out, i = [points[0]], 0
    while i < len(points) - 1:
        j = i + 1
        while j + 1 < len(points):
            seg = points[j + 1] - points[i]
            after = points[j + 2] - points[j + 1] if j + 2 < len(points) else seg
            if not (grid.segment_free(points[i], points[j + 1]) and _turn_ok(heading, seg)
                    and _turn_ok(seg, after)):
                break
            j += 1
        heading = points[j] - points[i]
        out.append(points[j])
        i = j
    return out


@dataclass
class RobotPath:
    """A C1 path over the floor: a polyline of waypoints with rounded corners, sampled
    densely; ``xy`` (M, 2) m, unwrapped tangent yaw (M,) rad, arc length ``s`` (M,) m."""

    waypoints: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    s: np.ndarray

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def pose(self, distance: float) -> tuple[float, float, float]:
        """(x m, y m, yaw rad in (-pi, pi]) at arc length ``distance`` m."""
        x = float(np.interp(distance, self.s, self.xy[:, 0]))
        y = float(np.interp(distance, self.s, self.xy[:, 1]))
        yaw = float(np.interp(distance, self.s, self.yaw))
        return x, y, math.atan2(math.sin(yaw), math.cos(yaw))

    def samples(self, spacing: float = PATH_SPACING_M) -> np.ndarray:
        """(M, 2) m: the points at arc length k * ``spacing`` (k = 0, 1, ...) and the end."""
        s = np.arange(int(math.floor(self.length / spacing + 1e-9)) + 1) * spacing
        if self.length - s[-1] > 1e-6:
            s = np.append(s, self.length)
        return np.stack([np.interp(s, self.s, self.xy[:, 0]),
                         np.interp(s, self.s, self.xy[:, 1])], axis=1)


def _fillet(grid: FloorGrid, a, w, b):
    """Quadratic Bezier control points rounding the corner ``w`` between segments from ``a``
    and to ``b``, as large as the free floor allows (it lies in the triangle of its control
    points); None for a straight pass."""
    u_in, u_out = w - a, b - w
    l_in, l_out = np.linalg.norm(u_in), np.linalg.norm(u_out)
    if abs(float(np.cross(u_in, u_out))) < 1e-9 * l_in * l_out and np.dot(u_in, u_out) > 0:
        return None
    d = min(0.45 * l_in, 0.45 * l_out, FILLET_M)
    while True:
        p0, p2 = w - u_in / l_in * d, w + u_out / l_out * d
        curve = _bezier(p0, w, p2, 15)[0]
        if d < 0.02 or all(grid.point_free(p, PATH_SLACK_M) for p in curve):
            return p0, w, p2
        d /= 2


def _bezier(p0, p1, p2, n: int):
    """``n`` + 1 points of a quadratic Bezier and their tangent yaw (rad)."""
    t = np.linspace(0.0, 1.0, n + 1)[:, None]
    pts = (1 - t) ** 2 * p0 + 2 * t * (1 - t) * p1 + t ** 2 * p2
    tan = 2 * (1 - t) * (p1 - p0) + 2 * t * (p2 - p1)
    return pts, np.arctan2(tan[:, 1], tan[:, 0])


def smooth_path(grid: FloorGrid, waypoints: list[np.ndarray]) -> RobotPath:
    """Straight runs between the waypoints (m), each corner rounded by a quadratic Bezier."""
    n = len(waypoints)
    corners = [_fillet(grid, waypoints[k - 1], waypoints[k], waypoints[k + 1])
               for k in range(1, n - 1)] + [None]
    pts, yaws = [waypoints[0][None]], []
    for k, corner in enumerate(corners, 1):
        heading = math.atan2(*(waypoints[k] - waypoints[k - 1])[::-1])
        if k == 1:
            yaws.append(np.array([heading]))
        pts.append((waypoints[k] if corner is None else corner[0])[None])
        yaws.append(np.array([heading]))
        if corner is not None:
            curve, tan = _bezier(*corner, 15)
            pts.append(curve[1:])
            yaws.append(tan[1:])
    xy, yaw = np.concatenate(pts), np.unwrap(np.concatenate(yaws))
    # a fillet's first point is its run's end point: drop repeated points
    keep = np.concatenate([[True], np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-9])
    xy, yaw = xy[keep], yaw[keep]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    return RobotPath(np.array(waypoints), xy, yaw, s)


def plan_path(positions: np.ndarray, length: float, rng: np.random.Generator,
              grid_m: float = 1.0) -> RobotPath:
    """A smooth path of at least ``length`` m over the free floor of camera ``positions``.

    It starts in a random state of :func:`_largest_loop` and runs through legs, each to a
    random goal state of it in the farther half by path cost; a leg is a shortest path over
    states with its vertices pulled straight where the floor is free, and
    :func:`smooth_path` rounds the corners. Deterministic for ``rng``'s state.
    """
    grid = FloorGrid.from_positions(positions, grid_m)
    loop = _largest_loop(grid)
    if len({cell for cell, _ in loop}) < 3:
        raise RenderError("--sequence: the layout's free floor has no room for the robot to "
                          "drive on without a dead end; try another --seed")
    here = loop[int(rng.integers(len(loop)))]
    route = [here]  # consecutive states: every corner of it is at most 90 degrees
    inside = set(loop)
    for _ in range(MAX_LEGS):
        dist, prev = _shortest(grid, here)
        top = max(dist[s] for s in inside)
        goals = [s for s in loop if dist[s] >= top / 2 and s[0] != here[0]]
        route += _chain(prev, goals[int(rng.integers(len(goals)))])[1:]
        here = route[-1]
        if len(route) - 1 < length / grid.grid:  # the pulled path is no longer than this
            continue
        points = [grid.world(c) for c, _ in route]
        path = smooth_path(grid, _pull_string(grid, points, np.array(_DIRECTIONS[route[0][1]])))
        if path.length >= length:
            return path
    raise RenderError(f"--sequence: no robot path of {length:.1f} m after {MAX_LEGS} legs; "
                      "lower --num-images or --speed, or raise --fps")


@dataclass
class Walk:
    """A person walking in a straight line: ``start`` (x, y, z) m, ``speed`` m/s, ``heading``
    rad (the direction of travel and the figure's yaw)."""

    start: np.ndarray
    speed: float
    heading: float

    @property
    def velocity(self) -> np.ndarray:
        """(vx, vy, vz) m/s; people stay on the floor, vz = 0."""
        return np.array([self.speed * math.cos(self.heading),
                         self.speed * math.sin(self.heading), 0.0])

    def position(self, t: float) -> np.ndarray:
        return self.start + self.velocity * t

    def state(self, t: float) -> tuple[np.ndarray, float, np.ndarray]:
        """(position (3,) m, yaw rad, velocity (3,) m/s) at ``t`` s."""
        return self.position(t), self.heading, self.velocity


def _room(start, heading: float, hall_xy) -> float:
    """Distance (m) from ``start`` along ``heading`` to WALL_MARGIN_M short of a wall."""
    reach = math.inf
    for axis, c in ((0, math.cos(heading)), (1, math.sin(heading))):
        if abs(c) < 1e-12:
            continue
        wall = hall_xy[axis] - WALL_MARGIN_M if c > 0 else WALL_MARGIN_M
        reach = min(reach, max(0.0, (wall - start[axis]) / c))
    return reach


def plan_walks(starts: np.ndarray, hall_xy, duration: float,
               rng: np.random.Generator) -> list[Walk]:
    """One constant-velocity walk per start (N, 3) m that stays inside the hall floor
    (``hall_xy`` = (X, Y) m, WALL_MARGIN_M from the walls) for ``duration`` s.

    Per person: a speed from WALK_SPEED_MPS and HEADING_TRIES headings (always all drawn, so
    the draws do not depend on the hall); the first heading with room for the whole walk, else
    the roomiest one at the speed that just reaches its wall margin at the end. People pass
    through objects (and the robot): only the hall's walls bound them.
    """
    walks = []
    for start in np.asarray(starts, float):
        speed = float(rng.uniform(*WALK_SPEED_MPS))
        headings = rng.uniform(0.0, 2 * math.pi, HEADING_TRIES)
        room = [_room(start, float(h), hall_xy) for h in headings]
        fits = [k for k, r in enumerate(room) if r >= speed * duration]
        k = fits[0] if fits else int(np.argmax(room))
        if not fits:
            speed = room[k] / duration
        walks.append(Walk(start.copy(), speed, float(headings[k])))
    return walks


@dataclass
class Person:
    """One walking person: pass index, Blender object name and walk."""

    index: int
    object: str
    walk: Walk

    def state(self, t: float) -> tuple[np.ndarray, float, np.ndarray]:
        """(position (3,) m, yaw rad, velocity (3,) m/s) at ``t`` s."""
        return self.walk.state(t)


@dataclass
class SequencePlan:
    """Robot path and people of one sequence of ``num_frames`` frames at ``fps``; the robot
    drives at ``speed`` m/s from the path's start.

    ``people``: :class:`Person` (constant walks) or, in scenario drives,
    :class:`riskmap.render.scenarios.ScenarioPerson` (keyframed trajectories); both give
    ``state(t)``. ``scenario`` names a scenario drive (None otherwise), ``scenario_params``
    holds its drawn values and ``drive`` its aisle (both JSON-ready). ``focal_mm`` on a
    ``sensor_mm`` wide sensor gives the camera's horizontal field of view.
    """

    fps: float
    speed: float
    num_frames: int
    path: RobotPath
    people: list
    scenario: str | None = None
    scenario_params: dict = field(default_factory=dict)
    drive: dict = field(default_factory=dict)
    focal_mm: float = 24.0
    sensor_mm: float = 36.0

    def time(self, frame: int) -> float:
        """t = frame / fps seconds."""
        return frame / self.fps

    def robot(self, frame: int) -> tuple[float, float, float]:
        """Robot (x m, y m, yaw rad) at ``frame``: arc length speed * t along the path."""
        return self.path.pose(self.speed * self.time(frame))

    def camera_pose(self, frame: int) -> np.ndarray:
        """World-from-camera (4x4, OpenCV axes) of the robot's camera at ``frame``: at
        CAMERA_HEIGHT_M above the robot, looking along its heading, CAMERA_PITCH_DEG, no roll."""
        x, y, yaw = self.robot(frame)
        return world_from_camera((x, y, CAMERA_HEIGHT_M), math.degrees(yaw), CAMERA_PITCH_DEG,
                                 0.0)

    def people_in_view(self, max_distance_m: float = VIEW_DISTANCE_M) -> np.ndarray:
        """(num_frames,) bool: a person in the camera's horizontal field of view within
        ``max_distance_m`` m (floor distance) at each frame
        (:func:`riskmap.data.sequence.in_view`)."""
        poses = np.stack([self.camera_pose(k) for k in range(self.num_frames)])
        fx = self.focal_mm / self.sensor_mm  # on an image 1 unit wide
        K = np.array([[fx, 0.0, 0.5], [0.0, fx, 0.5], [0.0, 0.0, 1.0]])
        pos = np.array([[p.state(self.time(k))[0] for k in range(self.num_frames)]
                        for p in self.people]).reshape(-1, self.num_frames, 3)
        return in_view(poses, K, 1, pos, max_distance_m)

    def sequence_record(self, stems: list[str], layout: int, seed: int) -> dict:
        """The content of ``sequence.json``: every frame of the sequence (all shards)."""
        frames = []
        for k, stem in enumerate(stems):
            x, y, yaw = self.robot(k)
            frames.append({
                "stem": stem, "frame": k, "t": self.time(k),
                "distance_m": self.speed * self.time(k),
                "robot": {"x": x, "y": y, "yaw": yaw},
                "camera_file": f"cameras/{stem}.json",
                "world_from_camera": self.camera_pose(k).tolist(),
            })
        record = {
            "layout": layout, "seed": seed, "fps": self.fps, "robot_speed_mps": self.speed,
            "num_frames": self.num_frames, "duration_s": self.time(self.num_frames - 1),
            "camera": {"height_m": CAMERA_HEIGHT_M, "pitch_deg": CAMERA_PITCH_DEG,
                       "roll_deg": 0.0},
            "path": {"length_m": self.path.length,
                     "waypoints": [[float(x), float(y)] for x, y in self.path.waypoints],
                     "spacing_m": PATH_SPACING_M,
                     "samples_xy": [[round(float(x), 6), round(float(y), 6)]
                                    for x, y in self.path.samples()]},
            "frames": frames,
            "people_in_view_6m": float(np.mean(self.people_in_view(VIEW_DISTANCE_M))),
        }
        if self.scenario is not None:
            record.update(scenario=self.scenario, scenario_params=self.scenario_params,
                          drive=self.drive)
        return record

    def people_record(self, stems: list[str]) -> dict:
        """``scene.json``'s ``people``: pass index -> object, walk and per-frame state."""
        out = {}
        for p in self.people:
            if not isinstance(p, Person):  # a scenario's person: its keyframed trajectory
                out[str(p.index)] = p.record(stems, [self.time(k) for k in range(len(stems))])
                continue
            v = [float(c) for c in p.walk.velocity]
            out[str(p.index)] = {
                "object": p.object, "speed_mps": p.walk.speed, "heading_rad": p.walk.heading,
                "frames": {stem: {"t": self.time(k),
                                  "position": [float(c) for c in p.walk.position(self.time(k))],
                                  "yaw": p.walk.heading, "velocity": v}
                           for k, stem in enumerate(stems)},
            }
        return out


def plan_sequence(settings: RenderSettings, layout: int, positions: np.ndarray, hall_xy,
                  people: list[tuple[int, str, np.ndarray]]) -> SequencePlan:
    """The plan of a ``settings.sequence`` render of ``layout``: a robot path over the free
    camera ``positions`` (N, 3) m long enough for ``num_images`` frames, and a walk per
    person (pass index, object name, start (x, y, z) m) inside the hall (X, Y) m.

    Path and walks draw from their own generators ``(seed, layout, 3, 1)`` and
    ``(seed, layout, 3, 2)``, so the layout's other draws stay those of normal renders.
    """
    s = settings
    duration = (s.num_images - 1) / s.fps
    path = plan_path(positions, s.robot_speed * duration,
                     np.random.default_rng([s.seed, layout, 3, 1]), CAMERA_GRID_M)
    people = sorted(people, key=lambda p: p[0])
    walks = plan_walks(np.array([p[2] for p in people]).reshape(-1, 3), hall_xy, duration,
                       np.random.default_rng([s.seed, layout, 3, 2]))
    return SequencePlan(s.fps, s.robot_speed, s.num_images, path,
                        [Person(i, name, w) for (i, name, _), w in zip(people, walks, strict=True)])
