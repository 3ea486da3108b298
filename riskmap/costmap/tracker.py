"""The people tracker of the fused map: nearest-neighbour association of the positions a frame
sees with the live tracks, velocities by an exponential average, constant-velocity prediction.
World metres, seconds, m/s."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from riskmap.costmap.types import Human


@dataclass
class _Track:
    track_id: int
    x: float
    y: float
    t: float
    vx: float | None = None
    vy: float | None = None
    missed: int = 0



@dataclass
class HumanTracker:
    """Nearest-neighbour tracker of human positions over frames; estimates velocity.

    ``max_distance``: the farthest (m) a person may move between two frames and keep its
    track; ``max_missed``: frames a track survives unseen (None: no limit); ``max_age_s``:
    seconds a track survives unseen; ``smoothing``: weight of the new velocity in the
    exponential average (1 = no smoothing).
    """

    max_distance: float = 1.0
    max_missed: int | None = 2
    smoothing: float = 0.6
    max_age_s: float = math.inf
    _tracks: list[_Track] = field(default_factory=list)
    _next_id: int = 0

    def update(self, t: float, positions) -> list[Human]:
        """Add the positions (N x 2, world m) seen at time ``t`` (s); the humans, in order."""
        positions = [(float(p[0]), float(p[1])) for p in positions]
        pairs = sorted(
            (math.hypot(px - tr.x, py - tr.y), ti, pi)
            for ti, tr in enumerate(self._tracks)
            for pi, (px, py) in enumerate(positions)
        )
        track_of: dict[int, int] = {}
        used_tracks: set[int] = set()
        for dist, ti, pi in pairs:
            if dist > self.max_distance or ti in used_tracks or pi in track_of:
                continue
            used_tracks.add(ti)
            track_of[pi] = ti
        out = []
        for pi, (px, py) in enumerate(positions):
            if pi in track_of:
                tr = self._tracks[track_of[pi]]
                dt = t - tr.t
                if dt <= 0:
                    raise ValueError(f"tracker times must increase: got {t} after {tr.t}")
                vx, vy = (px - tr.x) / dt, (py - tr.y) / dt
                if tr.vx is not None:
                    a = self.smoothing
                    vx, vy = a * vx + (1 - a) * tr.vx, a * vy + (1 - a) * tr.vy
                tr.x, tr.y, tr.t, tr.vx, tr.vy, tr.missed = px, py, t, vx, vy, 0
            else:
                tr = _Track(self._next_id, px, py, t)
                self._next_id += 1
                self._tracks.append(tr)
                track_of[pi] = len(self._tracks) - 1
                used_tracks.add(len(self._tracks) - 1)
            out.append(Human(px, py, tr.vx, tr.vy, None, tr.track_id))
        for ti, tr in enumerate(self._tracks):
            if ti not in used_tracks:
                tr.missed += 1
        self._tracks = [tr for tr in self._tracks
                        if (self.max_missed is None or tr.missed <= self.max_missed)
                        and t - tr.t <= self.max_age_s]
        return out

    def predict(self, t: float) -> list[Human]:
        """Every live track at time ``t`` (s): seen ones where last seen plus velocity times
        the time since (constant velocity), in track order; no velocity yet: where seen.
        Tracks unseen for longer than ``max_age_s`` at ``t`` are left out."""
        out = []
        for tr in self._tracks:
            dt = t - tr.t
            if dt > self.max_age_s:
                continue
            if tr.vx is None:
                out.append(Human(tr.x, tr.y, None, None, None, tr.track_id))
            else:
                out.append(Human(tr.x + tr.vx * dt, tr.y + tr.vy * dt, tr.vx, tr.vy, None,
                                 tr.track_id))
        return out



def match_motions(humans: list[Human], given: list[Human], max_distance: float = 1.0
                  ) -> list[Human]:
    """Give each detected human the velocity/heading of the nearest given one within reach."""
    out = []
    for h in humans:
        best = min(given, key=lambda g: math.hypot(g.x - h.x, g.y - h.y), default=None)
        if best is not None and math.hypot(best.x - h.x, best.y - h.y) <= max_distance:
            h = replace(h, vx=best.vx, vy=best.vy, heading=best.heading)
        out.append(h)
    return out
