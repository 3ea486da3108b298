"""Humans: asymmetric proxemic cost (ROS social_navigation_layers style) and a tracker.

Positions are world metres, velocities m/s, headings radians in the world frame (x axis = 0,
counter-clockwise). A walking person's Gaussian is stretched ahead by 1 + |v|·factor, so cells
ahead of it cost more than cells at the same distance behind it, and a planner passes behind.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from riskmap.costmap.geometry import GridSpec, area, grow, merge
from riskmap.costmap.layers.base import Layer, Nav2Export, max_into
from riskmap.costmap.params import RESOLUTION_M, SocialParams
from riskmap.costmap.registry import register_layer
from riskmap.costmap.tracker import HumanTracker
from riskmap.costmap.types import Human


@njit(cache=True, nogil=True)
def _add_gaussian(out, r0, r1, c0, c1, ox, oy, res, hx, hy, ch, sh, var_front, var_side,
                  amplitude, cutoff):
    inv_front = 1.0 / (2.0 * var_front)
    inv_side = 1.0 / (2.0 * var_side)
    limit = math.log(amplitude / cutoff)  # exponent beyond which the cost is below cutoff
    for r in range(r0, r1):
        dy = oy + (r + 0.5) * res - hy
        orow = out[r]
        for c in range(c0, c1):
            dx = ox + (c + 0.5) * res - hx
            ahead = dx * ch + dy * sh
            side = -dx * sh + dy * ch
            e = ahead * ahead * (inv_front if ahead >= 0 else inv_side) + side * side * inv_side
            if e <= limit:
                cost = math.floor(amplitude * math.exp(-e))
                if cost >= cutoff and cost > orow[c]:
                    orow[c] = np.uint8(cost)


def _reach(human: Human, params: SocialParams) -> tuple[float, float, float] | None:
    """(speed m/s, heading rad, reach m beyond which the cost is below cutoff), or None."""
    motion = human.motion(params.assumed_speed)
    if motion is None or not params.enabled or params.amplitude <= params.cutoff:
        return None
    speed, heading = motion
    var_front = params.covariance * (1.0 + speed * params.velocity_factor)
    reach = math.sqrt(2.0 * max(var_front, params.covariance)
                      * math.log(params.amplitude / params.cutoff))
    return speed, heading, reach


def proxemic_box(grid: GridSpec, human: Human, params: SocialParams
                 ) -> tuple[int, int, int, int] | None:
    """Cells (row0, row1, col0, col1, half-open, clipped to the grid) that a person's proxemic
    cost may touch; None for a person without motion or outside the grid."""
    motion = _reach(human, params)
    if motion is None:
        return None
    reach = motion[2]
    box = grid.window(human.x - reach, human.y - reach, human.x + reach, human.y + reach)
    return box if area(box) else None


def add_proxemic_cost(grid: GridSpec, human: Human, params: SocialParams,
                      out: np.ndarray, window: tuple[int, int, int, int] | None = None
                      ) -> np.ndarray:
    """Max one person's proxemic Gaussian (uint8, at cell centres) into ``out``.

    Nothing happens for a person without known motion; costs below ``params.cutoff`` are 0.
    ``window``: only cells (row0, row1, col0, col1, half-open) of it are written; each cell's
    cost is the same as without a window.
    """
    box = proxemic_box(grid, human, params)
    if box is None:
        return out
    speed, heading, _ = _reach(human, params)
    var_front = params.covariance * (1.0 + speed * params.velocity_factor)
    var_side = params.covariance
    res = grid.resolution
    r0, r1, c0, c1 = box
    if window is not None:
        r0, r1 = max(r0, window[0]), min(r1, window[1])
        c0, c1 = max(c0, window[2]), min(c1, window[3])
    if c0 < c1 and r0 < r1:
        _add_gaussian(out, r0, r1, c0, c1, grid.origin_x, grid.origin_y, res, human.x, human.y,
                      math.cos(heading), math.sin(heading), var_front, var_side,
                      float(params.amplitude), float(params.cutoff))
    return out


def add_social_costs(grid: GridSpec, humans, params: SocialParams, out: np.ndarray,
                     window: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """Max the proxemic cost of every human with known motion into the uint8 grid ``out``
    (only within ``window``, cells (row0, row1, col0, col1), when given)."""
    for h in humans:
        add_proxemic_cost(grid, h, params, out, window)
    return out


@register_layer("social")
class SocialLayer(Layer):
    """The proxemic layer: each person's Gaussian (:func:`add_social_costs`) max-combined into
    the master. In the fused map the people seen feed ``tracker``; each Gaussian sits at the
    tracker's constant-velocity prediction for the update's time (``humans``), and
    ``observed`` holds the tracks the last update saw. A map built once takes its ``humans``
    as given. Its bounds: the boxes of the people before and after the update."""

    def __init__(self, grid: GridSpec, params: SocialParams, tracker: HumanTracker | None = None,
                 humans=()):
        self.grid = grid
        self.params = params
        self.tracker = tracker
        self.humans: list[Human] = list(humans)
        self.observed: list[Human] = []
        self.costs = np.zeros(grid.shape, np.uint8)
        self._built = False

    @classmethod
    def from_build(cls, build) -> SocialLayer:
        return cls(build.grid, build.params.social, build.tracker, build.humans)

    @classmethod
    def nav2(cls, params, section, *, map: str = "semantic", resolution: float = RESOLUTION_M
             ) -> Nav2Export:
        return Nav2Export(left_out="the proxemic costs around people (social; no Nav2 layer)")

    def update_bounds(self, update) -> list[tuple[int, int, int, int]]:
        if update is None:
            if self._built:
                return []
            self._built = True
            add_social_costs(self.grid, self.humans, self.params, self.costs)
            return [(0, self.grid.height, 0, self.grid.width)]
        if update.shift != (0, 0):
            # Recomputed at the new origin (its cell centres differ in rounding from the
            # shifted ones) in the old and new people's boxes.
            self.costs.fill(0)
        self.grid = update.grid
        old = self.humans
        self.observed = self.tracker.update(update.t_s, update.people)
        self.humans = self.tracker.predict(update.t_s)
        # One cell more: after a shift an old person's box, now computed from the new
        # origin, may round one cell short of where its costs were.
        boxes = [proxemic_box(self.grid, h, self.params) for h in [*old, *self.humans]]
        boxes = merge([grow(b, 1, self.grid.shape) for b in boxes if b is not None])
        for b in boxes:
            self.costs[b[0]:b[1], b[2]:b[3]] = 0
        for b in boxes:
            add_social_costs(self.grid, self.humans, self.params, self.costs, b)
        return boxes

    def update_costs(self, master: np.ndarray, box) -> None:
        max_into(master, self.costs, box)
