"""The cost values of the costmap_2d / Nav2 convention and the rules on them: 254 lethal
(an obstacle cell), 253 inscribed (the robot's centre there touches an obstacle), 252..1 the
decaying inflation, 0 free, 255 unknown; unknown space that inflation leaves alone
(:func:`apply_unknown`) and the translation into a ``nav_msgs/OccupancyGrid``
(:func:`translate_to_occupancy`)."""

from __future__ import annotations

import numpy as np
from numba import njit

LETHAL = 254

INSCRIBED = 253

MAX_NON_OBSTACLE = 252

UNKNOWN = 255

FREE = 0


@njit(cache=True, nogil=True)
def _finish_unknown(bits, unknown, out):
    h, w = out.shape
    for y in range(h):
        for x in range(w):
            if unknown[y, x] and bits[y, x] == 0 and out[y, x] < INSCRIBED:
                out[y, x] = UNKNOWN



def apply_unknown(bits: np.ndarray, unknown: np.ndarray | None, out: np.ndarray) -> np.ndarray:
    """Unknown cells stay 255 unless they are obstacles or inscribed (253/254).

    That is costmap_2d's inflation with ``inflate_unknown: false``.
    """
    if unknown is not None:
        if unknown.shape != out.shape:
            raise ValueError(f"unknown mask is {unknown.shape}, grid is {out.shape}")
        _finish_unknown(bits, np.ascontiguousarray(unknown, dtype=np.bool_), out)
    return out



def translate_to_occupancy(costs: np.ndarray) -> np.ndarray:
    """Nav2's costmap -> OccupancyGrid translation: 0→0, 1..252→1..98, 253→99, 254→100, 255→−1."""
    table = np.empty(256, np.int8)
    table[0] = 0
    i = np.arange(1, 253)
    table[1:253] = 1 + (97 * (i - 1)) // 251
    table[253] = 99
    table[254] = 100
    table[255] = -1
    return table[np.asarray(costs, dtype=np.uint8)]
