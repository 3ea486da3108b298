"""Scenario drives (``--sequence --scenario``): the robot drives straight along a rack aisle
and the scenario's people are placed relative to its path and to time, so that a costmap and
a planner must react (pure numpy; no bpy).

Frames: world = Blender's (metres, z up, floor z = 0, the hall's inner corner at the
origin), yaw in radians about +z (0 = +x). A drive's path frame: ``u`` = arc length along the
robot's path from its start (m), ``w`` = lateral offset (m, positive to the robot's left).
The robot is at u = speed * t, w = 0 at time t = k / fps of frame k; its path runs along the
aisle's centre line (along +x or -x) and reaches PATH_BEYOND_M past the last frame.

How a drive is made: the hall is the built-in factory built with the robot's aisle and the
cross aisle kept clear (:class:`DriveRequest`; ``riskmap.render.layout.build_factory``), no
random people, and the scenario's figures; then :func:`plan_scenario` draws the scenario's
values (start, side, speeds, distances) up to DRAWS times from its own generator, keeps the
first draw whose people stay on free floor (PERSON_FREE_M clear of every object footprint,
WALL_MARGIN_M inside the walls) and never come within CLEARANCE_M of the robot at the same
time (until the robot reaches the path's end), and that shows a person in view within
VIEW_DISTANCE_M in at least VIEW_SHARE of the frames; failing that share, the draw with the
most frames in view. A layout where no draw fits is a RenderError (try another --seed).
Generators: ``(seed, layout, 4, 0)`` the cast (how many people), ``(seed, layout, 4, 1)``
the robot's aisle, ``(seed, layout, 4, 2)`` the scenario's values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from riskmap.data.sequence import people_in_view as _sequence_in_view
from riskmap.render.sequence import (
    VIEW_DISTANCE_M,
    WALL_MARGIN_M,
    RobotPath,
    SequencePlan,
)
from riskmap.render.settings import SCENARIOS, RenderError

# Racks of the built-in hall (riskmap.render.layout._build_racks): 1.1 m deep frames, 5.4 m
# long (2 bays), rows along x from x = 1.5 m to 1.5 m short of the far wall, footprints
# 0.65 m either side of the row's centre. RACK_FACE_M: the outer face of the loads, EUR
# pallets 1.2 m across set crosswise (the frame's uprights end 0.585 m out).
RACK_DEPTH_M = 1.1
RACK_LENGTH_M = 5.4
RACK_FOOTPRINT_M = 0.65
RACK_FACE_M = 0.6
AISLE_M = (2.8, 3.6)  # aisle between the rack frames (m): the built-in hall's range
# narrow_aisle: faces at (aisle - 0.1) / 2 = 0.81-0.93 m from the centre line (frames up to
# 0.945 m), inside the classic costmap's 1.0 m margin and outside the static 0.5 m one.
NARROW_AISLE_M = (1.72, 1.96)
# narrow_aisle: the cross aisle 1/6-1/4 of the hall past its middle, so that the racks run
# unbroken for at least two racks (10.9 m) from the near end.
NARROW_CROSS = (1 / 6, 1 / 4)
CORRIDOR_END_M = 1.0  # the robot's run keeps this far from the end walls (m)
PATH_BEYOND_M = 6.0  # path beyond the last frame (m): navigation goals lie >= 5 m ahead
PATH_EXTRA_M = 4.0  # and up to this much more where the aisle allows (m)
CLEARANCE_M = 0.7  # nobody nearer the robot (m) at the same time
PERSON_FREE_M = 0.15  # people's feet keep this far (m) from every object footprint
VIEW_SHARE = 0.6  # wanted share of frames with a person in view within VIEW_DISTANCE_M
DRAWS = 64  # draws per drive before the best is taken (or the layout refused)
CHECK_DT_S = 0.05  # time step (s) of the free-floor and clearance checks
_VIEW_IN_M = VIEW_DISTANCE_M - 0.1  # start people this near (m): in view from frame 0

# What the scenarios draw (m, m/s, deg). Lateral offsets are from the robot's line.
LATERAL_M = (0.8, 1.2)  # head_on, overtaking, standing
CROSSING_AHEAD_M = (2.0, 5.0)  # crossing point ahead of the robot when the person is on it
CROSSING_MPS = (0.8, 1.4)
CROSSING_TILT_DEG = 10.0  # off perpendicular, either way
CROSSING_WAIT_M = (1.5, 2.2)  # lateral offset where the crossing person starts (waits)
CROSSING_STOP_M = (1.0, 1.3)  # and where it stops on the far side
# head_on walkers are slow: at a closing speed of 1.25-1.45 m/s a person stays within 6 m
# and in view for 3.3-3.9 s, >= 60 % of a 30-frame drive at 5 fps; a 1 m/s walker would
# close at 2 m/s and be in view for under 2.5 s.
HEAD_ON_MPS = (0.25, 0.45)
OVERTAKE_MPS = (0.3, 0.6)
GROUP_SIZE = (2, 3)
GROUP_SPACING_M = (0.6, 0.8)
NARROW_LATERAL_M = (0.9, 1.3)  # the person beyond the narrow aisle's far end
NARROW_BEYOND_M = (0.3, 1.2)  # how far past the racks' footprints it stands


def rack_rows(y_start: float, Y: float, aisle: float) -> list[float]:
    """Centre y (m) of the rack rows from ``y_start`` m in a hall ``Y`` m deep, ``aisle`` m
    between the racks' frames (the built-in hall's rule)."""
    rows, y = [], y_start
    while y + RACK_DEPTH_M + 1.5 <= Y:
        rows.append(y + RACK_DEPTH_M / 2)
        y += RACK_DEPTH_M + aisle
    return rows


def rack_spans(X: float, cross: float) -> list[tuple[float, float]]:
    """(x0, x1) m of the racks of every row in a hall ``X`` m long, leaving a cross aisle
    at x = ``cross`` m (the built-in hall's rule: the rack that would hold it is left out)."""
    spans, x = [], 1.5
    while x + RACK_LENGTH_M <= X - 1.5:
        if x < cross < x + RACK_LENGTH_M + 1.0:
            x = cross + 1.25
            continue
        spans.append((x, x + RACK_LENGTH_M))
        x += RACK_LENGTH_M + 0.1
    return spans


def rack_footprints(rows: list[float], spans) -> list[tuple[float, float, float, float]]:
    """The racks' floor footprints (x0, y0, x1, y1) m, as the built-in hall reserves them."""
    return [(x0 - 0.1, ry - RACK_FOOTPRINT_M, x1 + 0.1, ry + RACK_FOOTPRINT_M)
            for ry in rows for x0, x1 in spans]


@dataclass
class DriveRequest:
    """What a scenario layout needs of the hall builder: the rack aisle range (m), the cross
    aisle's offset from the hall's middle as fractions of its length (None: the usual
    -1/6..1/6), one figure pose per person ("walk" or "stand") and the generator that picks
    the robot's aisle."""

    scenario: str
    aisle_m: tuple[float, float]
    cross: tuple[float, float] | None
    poses: list[str]
    rng: np.random.Generator


def scenario_request(scenario: str, seed: int, layout: int) -> DriveRequest:
    """The :class:`DriveRequest` of ``scenario`` in ``layout`` (the cast from
    ``(seed, layout, 4, 0)``, the aisle from ``(seed, layout, 4, 1)``)."""
    if scenario not in SCENARIOS:
        raise RenderError(f"unknown scenario {scenario!r}; valid scenarios: "
                          f"{', '.join(SCENARIOS)}")
    cast = np.random.default_rng([seed, layout, 4, 0])
    n = int(cast.integers(GROUP_SIZE[0], GROUP_SIZE[1] + 1)) if scenario == "group" else 1
    pose = "stand" if scenario in ("standing", "narrow_aisle") else "walk"
    narrow = scenario == "narrow_aisle"
    return DriveRequest(scenario, NARROW_AISLE_M if narrow else AISLE_M,
                        NARROW_CROSS if narrow else None, [pose] * n,
                        np.random.default_rng([seed, layout, 4, 1]))


@dataclass
class DriveFloor:
    """The floor of a scenario layout: hall (X, Y) m, object footprints (K, 4) = x0, y0, x1,
    y1 m (the people's free floor is outside them), the rack rows' centre y (m), the aisle
    between the rack frames (m), the racks' (x0, x1) m in every row, the x (m) the cross
    aisle was left at, and the robot's aisle: between rows ``aisle`` and ``aisle + 1``, its
    centre line along x."""

    hall_xy: tuple[float, float]
    footprints: np.ndarray
    rows_y: list[float]
    aisle_m: float
    spans: list[tuple[float, float]]
    cross: float
    aisle: int

    @classmethod
    def from_racks(cls, hall_xy, y_start: float, aisle_m: float, cross: float, aisle: int,
                   extra=()) -> DriveFloor:
        """A floor of rack rows as the built-in hall builds them, plus ``extra`` footprints
        (x0, y0, x1, y1) m (for synthetic floors)."""
        rows = rack_rows(y_start, hall_xy[1], aisle_m)
        spans = rack_spans(hall_xy[0], cross)
        fps = np.array(rack_footprints(rows, spans) + [tuple(e) for e in extra], float)
        return cls((float(hall_xy[0]), float(hall_xy[1])), fps.reshape(-1, 4), rows, aisle_m,
                   spans, cross, aisle)

    @property
    def line_y(self) -> float:
        """y (m) of the robot's line: the middle of its aisle."""
        return (self.rows_y[self.aisle] + self.rows_y[self.aisle + 1]) / 2

    @property
    def x_range(self) -> tuple[float, float]:
        return CORRIDOR_END_M, self.hall_xy[0] - CORRIDOR_END_M

    def faces(self) -> tuple[float, float]:
        """Distances (m) from the robot's line to the rack faces below and above it."""
        return (self.line_y - self.rows_y[self.aisle] - RACK_FACE_M,
                self.rows_y[self.aisle + 1] - RACK_FACE_M - self.line_y)

    def stretches(self) -> list[tuple[float, float]]:
        """(x0, x1) m of the unbroken runs of racks (footprints touching)."""
        runs: list[list[float]] = []
        for x0, x1 in sorted(self.spans):
            if runs and x0 - 0.1 <= runs[-1][1] + 0.1:
                runs[-1][1] = x1
            else:
                runs.append([x0, x1])
        return [(a, b) for a, b in runs]

    def cross_gap(self) -> tuple[float, float]:
        """(x0, x1) m of the cross aisle between the rack footprints (the hall's end wall
        where no rack stands beyond it)."""
        before = [b + 0.1 for _, b in self.spans if b < self.cross]
        after = [a - 0.1 for a, _ in self.spans if a > self.cross]
        return (max(before, default=0.0), min(after, default=self.hall_xy[0]))

    def corridor(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) m of the robot's aisle between the racks' footprints."""
        lo, hi = self.x_range
        return (lo, self.rows_y[self.aisle] + RACK_FOOTPRINT_M, hi,
                self.rows_y[self.aisle + 1] - RACK_FOOTPRINT_M)

    def free(self, xy) -> np.ndarray:
        """(P,) bool: points (P, 2) m on the people's free floor."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        X, Y = self.hall_xy
        ok = ((xy[:, 0] >= WALL_MARGIN_M) & (xy[:, 0] <= X - WALL_MARGIN_M)
              & (xy[:, 1] >= WALL_MARGIN_M) & (xy[:, 1] <= Y - WALL_MARGIN_M))
        f, c = self.footprints, PERSON_FREE_M
        if len(f):
            hit = ((xy[:, None, 0] >= f[None, :, 0] - c) & (xy[:, None, 0] <= f[None, :, 2] + c)
                   & (xy[:, None, 1] >= f[None, :, 1] - c) & (xy[:, None, 1] <= f[None, :, 3] + c))
            ok &= ~hit.any(axis=1)
        return ok


@dataclass
class Trajectory:
    """A person's walk, piecewise linear in time: keyframe times ``t`` (K,) s from 0,
    non-decreasing, and floor positions ``xy`` (K, 2) m (world); before the first and after
    the last keyframe the person stands. Yaw is the heading of the motion; a standing
    person keeps the heading of its last motion, or ``facing`` (rad) before any."""

    t: np.ndarray
    xy: np.ndarray
    facing: float
    _yaw: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, float)
        self.xy = np.asarray(self.xy, float).reshape(-1, 2)
        yaw, last = [], self.facing
        for d in np.diff(self.xy, axis=0):
            if np.hypot(*d) > 1e-9:
                last = math.atan2(d[1], d[0])
            yaw.append(last)
        self._yaw = np.array(yaw + [last])  # per segment; the last: standing at the end

    def _segment(self, t: float) -> int:
        """Index i of the segment t[i] <= t < t[i + 1]; -1 before, K - 1 at and after the end."""
        if t < self.t[0]:
            return -1
        return int(min(np.searchsorted(self.t, t, side="right") - 1, len(self.t) - 1))

    def positions(self, times) -> np.ndarray:
        """(n, 2) m at ``times`` (n,) s."""
        times = np.asarray(times, float)
        return np.stack([np.interp(times, self.t, self.xy[:, 0]),
                         np.interp(times, self.t, self.xy[:, 1])], axis=-1)

    def state(self, t: float) -> tuple[np.ndarray, float, np.ndarray]:
        """(position (3,) m, yaw rad, velocity (3,) m/s) at ``t`` s."""
        x, y = self.positions([t])[0]
        i = self._segment(t)
        if i < 0:
            return np.array([x, y, 0.0]), self.facing, np.zeros(3)
        v = np.zeros(3)
        if i < len(self.t) - 1 and self.t[i + 1] > self.t[i]:
            v[:2] = (self.xy[i + 1] - self.xy[i]) / (self.t[i + 1] - self.t[i])
        return np.array([x, y, 0.0]), float(self._yaw[i]), v


@dataclass
class ScenarioPerson:
    """One of a scenario's people: pass index, Blender object, ``role`` (the scenario's
    name) and keyframed trajectory."""

    index: int
    object: str
    role: str
    trajectory: Trajectory

    def state(self, t: float) -> tuple[np.ndarray, float, np.ndarray]:
        return self.trajectory.state(t)

    def record(self, stems: list[str], times: list[float]) -> dict:
        """``scene.json``'s entry: role, keyframes and the state per frame."""
        tr = self.trajectory
        frames = {}
        for stem, t in zip(stems, times):
            pos, yaw, vel = self.state(t)
            frames[stem] = {"t": t, "position": [float(c) for c in pos], "yaw": yaw,
                            "velocity": [float(c) for c in vel]}
        return {"object": self.object, "role": self.role, "facing_rad": tr.facing,
                "trajectory": {"t": [round(float(t), 6) for t in tr.t],
                               "xy": [[round(float(x), 6), round(float(y), 6)]
                                      for x, y in tr.xy]},
                "frames": frames}


# -- drawing one drive -----------------------------------------------------------------------

@dataclass
class _Drive:
    """One draw: the robot's start x (m) and direction (+1: +x, -1: -x), people as keyframes
    (t s, u m, w m) and facings (rad in the path frame, 0 = the robot's heading)."""

    x0: float
    d: int
    people: list[tuple[list[tuple[float, float, float]], float]]
    params: dict


@dataclass
class _Context:
    floor: DriveFloor
    num_frames: int
    fps: float
    speed: float

    @property
    def duration(self) -> float:
        return (self.num_frames - 1) / self.fps

    @property
    def run(self) -> float:
        """The drive's length (m)."""
        return self.speed * self.duration

    def starts(self, d: int, need: float) -> tuple[float, float] | None:
        """The robot's start x range (m) with ``need`` m of aisle ahead in direction d."""
        lo, hi = self.floor.x_range
        a, b = (lo, hi - need) if d > 0 else (lo + need, hi)
        return (a, b) if a <= b else None

    def path_length(self, x0: float, d: int) -> float:
        """The path's length (m) from x0 in direction d: PATH_BEYOND_M past the last frame
        and up to PATH_EXTRA_M more where the aisle allows."""
        lo, hi = self.floor.x_range
        room = (hi - x0) if d > 0 else (x0 - lo)
        return min(room, self.run + PATH_BEYOND_M + PATH_EXTRA_M)

    def end_time(self, x0: float, d: int) -> float:
        """When the robot reaches the path's end (s): the plan's horizon."""
        return self.path_length(x0, d) / self.speed


def _view_in(w: float) -> float:
    """How far ahead (m, along the path) a person ``w`` m off the line enters the view range."""
    return math.sqrt(max(_VIEW_IN_M ** 2 - w ** 2, 0.0))


def _walk(u: float, w: float, du: float, dw: float, speed: float,
          t1: float) -> list[tuple[float, float, float]]:
    """Keyframes of a straight walk from (u, w) at t = 0 along unit (du, dw) at ``speed``
    m/s until ``t1`` s (path frame)."""
    return [(0.0, u, w), (t1, u + du * speed * t1, w + dw * speed * t1)]


def _side(rng) -> int:
    return 1 if rng.random() < 0.5 else -1


def _standing(ctx: _Context, rng, n: int) -> _Drive | None:
    d, side = _side(rng), _side(rng)
    w = side * float(rng.uniform(*LATERAL_M))
    corner = bool(rng.random() < 0.5)
    t_pass = float(rng.uniform(0.7, 0.97)) * ctx.duration
    u = min(_view_in(w), ctx.speed * t_pass)
    facing = math.atan2(-side, 0.0) + math.radians(float(rng.uniform(-60, 60)))
    starts = ctx.starts(d, ctx.run + PATH_BEYOND_M)
    if starts is None or u <= 0:
        return None
    if corner:  # at the corner of the cross aisle on the robot's side of it
        g0, g1 = ctx.floor.cross_gap()
        xp = g0 + float(rng.uniform(0.3, 0.6)) if d > 0 else g1 - float(rng.uniform(0.3, 0.6))
        x0 = xp - d * u
    else:
        x0 = float(rng.uniform(*starts))
    if not starts[0] <= x0 <= starts[1]:
        return None
    return _Drive(x0, d, [([(0.0, u, w)], facing)],
                  {"variant": "corner" if corner else "aisle side", "lateral_m": abs(w),
                   "side": side, "pass_time_s": u / ctx.speed})


def _head_on(ctx: _Context, rng, n: int, spacing: float = 0.0,
             formation: str = "single") -> _Drive | None:
    d, side = _side(rng), _side(rng)
    w = side * float(rng.uniform(*LATERAL_M))
    v = float(rng.uniform(*HEAD_ON_MPS))
    f = float(rng.uniform(0.6, 0.8))
    # in view from the first frame, or (long drives) meeting the robot at f * duration
    u = max(_view_in(w), (ctx.speed + v) * f * ctx.duration)
    starts = ctx.starts(d, max(ctx.run + PATH_BEYOND_M, u + spacing * n))
    if starts is None:
        return None
    x0 = float(rng.uniform(*starts))
    end = ctx.end_time(x0, d)
    people = []
    for k in range(n):
        du, dw = (k * spacing, 0.0) if formation == "in line" else (0.0, side * k * spacing)
        people.append((_walk(u + du, w + dw, -1.0, 0.0, v, end), math.pi))
    return _Drive(x0, d, people, {"lateral_m": abs(w), "side": side, "speed_mps": v,
                                  "start_ahead_m": u, "pass_time_s": u / (ctx.speed + v)})


def _overtaking(ctx: _Context, rng, n: int) -> _Drive | None:
    d, side = _side(rng), _side(rng)
    w = side * float(rng.uniform(*LATERAL_M))
    v = float(rng.uniform(*OVERTAKE_MPS))
    t_pass = float(rng.uniform(0.8, 0.97)) * ctx.duration
    if v >= 0.9 * ctx.speed or t_pass <= 0:
        return None
    u = (ctx.speed - v) * t_pass
    starts = ctx.starts(d, ctx.run + PATH_BEYOND_M)
    if starts is None:
        return None
    x0 = float(rng.uniform(*starts))
    return _Drive(x0, d, [(_walk(u, w, 1.0, 0.0, v, ctx.end_time(x0, d)), 0.0)],
                  {"lateral_m": abs(w), "side": side, "speed_mps": v, "start_ahead_m": u,
                   "pass_time_s": t_pass})


def _crossing(ctx: _Context, rng, n: int, spacing: float = 0.0,
              formation: str = "single") -> _Drive | None:
    d, side = _side(rng), _side(rng)  # side: the person walks from w < 0 to w > 0 when +1
    a = float(rng.uniform(*CROSSING_AHEAD_M))
    v = float(rng.uniform(*CROSSING_MPS))
    w0, w1 = float(rng.uniform(*CROSSING_WAIT_M)), float(rng.uniform(*CROSSING_STOP_M))
    tilt = math.radians(float(rng.uniform(-CROSSING_TILT_DEG, CROSSING_TILT_DEG)))
    g0, g1 = ctx.floor.cross_gap()
    if g1 - g0 < 1.0:
        return None
    xc = float(rng.uniform(g0 + 0.5, g1 - 0.5))
    e = (math.sin(tilt), side * math.cos(tilt))  # walking direction (u, w)
    # the last of a line of people reaches the path line when the robot is ``a`` m short of
    # it; the others (ahead of it along the walk) before
    lag = (n - 1) * spacing / v if formation == "in line" else 0.0
    # waiting in view from the first frame where the drive allows
    t_c = min(max((_view_in(w0) - a) / ctx.speed - lag, 0.0), max(ctx.duration - lag, 0.0))
    u_c = a + ctx.speed * (t_c + lag)
    x0 = xc - d * u_c
    starts = ctx.starts(d, ctx.run + PATH_BEYOND_M)
    if starts is None or not starts[0] <= x0 <= starts[1]:
        return None
    along = 1.0 / math.cos(tilt)  # walked metres per metre of lateral offset
    stop = w1 + ((n - 1) * spacing if formation == "in line" else 0.0)
    keys = [(t_c - w0 * along / v, -w0 * along), (t_c, 0.0), (t_c + stop * along / v, stop * along)]
    people = []
    for k in range(n):
        if formation == "in line":  # one behind the other along the walk
            off = (-k * spacing * e[0], -k * spacing * e[1])
        else:  # side by side, the others farther from the robot
            off = (k * spacing * abs(e[1]), -k * spacing * e[0] * np.sign(e[1]))
        pts = [(t, u_c + lam * e[0] + off[0], lam * e[1] + off[1]) for t, lam in keys]
        people.append((pts, math.atan2(e[1], e[0])))
    return _Drive(x0, d, people,
                  {"ahead_m": a, "speed_mps": v, "crossing_time_s": t_c + lag,
                   "wait_lateral_m": w0, "stop_lateral_m": w1, "tilt_deg": math.degrees(tilt),
                   "to_side": side, "crossing_u_m": u_c})


def _group(ctx: _Context, rng, n: int) -> _Drive | None:
    motion = "crossing" if rng.random() < 0.5 else "head_on"
    formation = "side by side" if rng.random() < 0.5 else "in line"
    spacing = float(rng.uniform(*GROUP_SPACING_M))
    draw = (_crossing if motion == "crossing" else _head_on)(ctx, rng, n, spacing, formation)
    if draw is not None:
        draw.params.update(motion=motion, formation=formation, spacing_m=spacing, size=n)
    return draw


def _narrow_aisle(ctx: _Context, rng, n: int) -> _Drive | None:
    d, side = _side(rng), _side(rng)
    w = side * float(rng.uniform(*NARROW_LATERAL_M))
    beyond = float(rng.uniform(*NARROW_BEYOND_M))
    facing = math.pi + math.radians(float(rng.uniform(-30, 30)))
    runs = [r for r in ctx.floor.stretches() if r[1] - r[0] >= ctx.run]
    starts = ctx.starts(d, ctx.run + PATH_BEYOND_M)
    if not runs or starts is None:
        return None
    x_a, x_b = runs[int(rng.integers(len(runs)))]
    # every frame between the racks, the last near the run's far end
    end = (x_b if d > 0 else x_a) - d * float(rng.uniform(0.0, 0.3))
    x0 = end - d * ctx.run
    if not (starts[0] <= x0 <= starts[1] and x_a - 1e-9 <= min(x0, end)
            and max(x0, end) <= x_b + 1e-9):
        return None
    u = ctx.run + d * ((x_b if d > 0 else x_a) - end) + 0.1 + PERSON_FREE_M + beyond
    return _Drive(x0, d, [([(0.0, u, w)], facing)],
                  {"lateral_m": abs(w), "side": side, "person_ahead_of_last_frame_m":
                   u - ctx.run, "rack_run_x_m": [x_a, x_b]})


_DRAWERS = {"crossing": _crossing, "head_on": _head_on, "overtaking": _overtaking,
            "standing": _standing, "group": _group, "narrow_aisle": _narrow_aisle}


def _to_plan(ctx: _Context, name: str, draw: _Drive, people, focal_mm, sensor_mm):
    """The SequencePlan of a draw: the straight path, and keyframes clipped to [0, end]."""
    f = ctx.floor
    length = ctx.path_length(draw.x0, draw.d)
    y = f.line_y
    a, b = np.array([draw.x0, y]), np.array([draw.x0 + draw.d * length, y])
    heading = 0.0 if draw.d > 0 else math.pi
    s = np.array([0.0, length])
    path = RobotPath(np.stack([a, b]), np.stack([a, b]), np.array([heading, heading]), s)
    end = length / ctx.speed  # the robot reaches the path's end
    out = []
    for (index, obj), (keys, facing) in zip(people, draw.people, strict=True):
        t = np.array([k[0] for k in keys])
        uw = np.array([[k[1], k[2]] for k in keys])
        if t[0] < 0:  # walking already at the first frame: start there
            first = np.array([np.interp(0.0, t, uw[:, 0]), np.interp(0.0, t, uw[:, 1])])
            keep = t > 0
            t, uw = np.concatenate([[0.0], t[keep]]), np.vstack([first, uw[keep]])
        if t[0] > 0:  # standing (waiting) from the first frame
            t, uw = np.concatenate([[0.0], t]), np.vstack([uw[:1], uw])
        if t[-1] < end:  # standing after the last keyframe until the path's end
            t, uw = np.append(t, end), np.vstack([uw, uw[-1]])
        xy = np.stack([draw.x0 + draw.d * uw[:, 0], y + draw.d * uw[:, 1]], axis=1)
        yaw = facing if draw.d > 0 else facing + math.pi
        tr = _stop_at_floor_end(Trajectory(t, xy, math.atan2(math.sin(yaw), math.cos(yaw))),
                                f, ctx.duration, end)
        out.append(ScenarioPerson(index, obj, name, tr))
    faces = f.faces()
    drive = {"aisle_m": f.aisle_m, "line_y_m": y, "direction": "+x" if draw.d > 0 else "-x",
             "rack_faces_m": [faces[0], faces[1]], "rows_y_m": list(f.rows_y),
             "cross_aisle_x_m": list(f.cross_gap())}
    return SequencePlan(ctx.fps, ctx.speed, ctx.num_frames, path, out, scenario=name,
                        scenario_params=_jsonable(draw.params), drive=_jsonable(drive),
                        focal_mm=focal_mm, sensor_mm=sensor_mm)


def _stop_at_floor_end(tr: Trajectory, floor: DriveFloor, duration: float,
                       end: float) -> Trajectory:
    """``tr``, or where it would leave the free floor after the last frame (``duration`` s),
    stopping there (the walk runs on past the drive, where nobody checks a scenario)."""
    times = np.arange(0.0, end + CHECK_DT_S / 2, CHECK_DT_S)
    ok = floor.free(tr.positions(times))
    if ok.all() or times[int(np.argmin(ok))] <= duration + CHECK_DT_S:
        return tr
    cut = float(times[int(np.argmin(ok))] - CHECK_DT_S)
    keep = tr.t < cut
    stop = tr.positions([cut])
    return Trajectory(np.concatenate([tr.t[keep], [cut, end]]),
                      np.vstack([tr.xy[keep], stop, stop]), tr.facing)


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, (list, tuple)):
            out[k] = [float(x) for x in v]
        elif isinstance(v, (bool, str)):
            out[k] = v
        elif isinstance(v, (int, np.integer)):
            out[k] = int(v)
        else:
            out[k] = float(v)
    return out


def check_plan(plan: SequencePlan, floor: DriveFloor) -> str | None:
    """Why a scenario plan breaks its rules, or None: people off the free floor, or within
    CLEARANCE_M of the robot at the same time (checked every CHECK_DT_S until the robot
    reaches the path's end)."""
    end = plan.path.length / plan.speed
    times = np.arange(0.0, end + CHECK_DT_S / 2, CHECK_DT_S)
    s = np.minimum(plan.speed * times, plan.path.length)
    robot = np.stack([np.interp(s, plan.path.s, plan.path.xy[:, 0]),
                      np.interp(s, plan.path.s, plan.path.xy[:, 1])], axis=1)
    for p in plan.people:
        xy = p.trajectory.positions(times)
        if not floor.free(xy).all():
            return f"person {p.object} leaves the free floor"
        if np.min(np.linalg.norm(xy - robot, axis=1)) < CLEARANCE_M:
            return f"person {p.object} comes within {CLEARANCE_M} m of the robot"
    return None


def plan_scenario(scenario: str, floor: DriveFloor, num_frames: int, fps: float,
                  speed: float, rng: np.random.Generator, people: list[tuple[int, str]],
                  focal_mm: float = 24.0, sensor_mm: float = 36.0,
                  where: str = "this layout") -> SequencePlan:
    """The plan of a ``scenario`` drive of ``num_frames`` frames at ``fps`` and ``speed`` m/s
    on ``floor``, its ``people`` = (pass index, object name) in order; deterministic for
    ``rng``'s state (see the module's docstring for the rules a draw must meet)."""
    if scenario not in _DRAWERS:
        raise RenderError(f"unknown scenario {scenario!r}; valid scenarios: "
                          f"{', '.join(SCENARIOS)}")
    ctx = _Context(floor, num_frames, fps, speed)
    best, best_share, why = None, -1.0, "no draw fits the aisle"
    for _ in range(DRAWS):
        draw = _DRAWERS[scenario](ctx, rng, len(people))
        if draw is None:
            continue
        plan = _to_plan(ctx, scenario, draw, people, focal_mm, sensor_mm)
        problem = check_plan(plan, floor)
        if problem is not None:
            why = problem
            continue
        share = float(np.mean(plan.people_in_view(VIEW_DISTANCE_M)))
        if share > best_share:
            best, best_share = plan, share
        if share >= VIEW_SHARE:
            break
    if best is None:
        raise RenderError(f"--scenario {scenario}: cannot be placed in {where} ({why} in "
                          f"{DRAWS} draws, {ctx.run:.1f} m drive); try another --seed, or "
                          "fewer --num-images or a lower --speed")
    return best


def people_in_view(source, max_distance_m: float = VIEW_DISTANCE_M) -> np.ndarray:
    """(N,) bool per frame: a person inside the camera's horizontal field of view within
    ``max_distance_m`` m (floor distance) of the camera. ``source``: a
    :class:`~riskmap.render.sequence.SequencePlan` or a read
    :class:`~riskmap.data.sequence.Sequence`."""
    if isinstance(source, SequencePlan):
        return source.people_in_view(max_distance_m)
    return _sequence_in_view(source, max_distance_m)
