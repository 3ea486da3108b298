"""Unknown space (costmap_2d's ``track_unknown_space`` with ``inflate_unknown: false``): cells
no depth ray saw stay 255 (unknown) unless they are obstacles or inscribed (253/254).

It reads the obstacle layer's known cells and obstacle bit, so it comes last in ``plugins``:
it overrides what the layers before it wrote. The obstacle layer's bounds already hold the
cells that became known, so it reports none of its own. Without unknown tracking (the obstacle
layer's ``seen`` is None) it changes nothing.
"""

from __future__ import annotations

import numpy as np

from riskmap.costmap.costs import apply_unknown
from riskmap.costmap.geometry import Box
from riskmap.costmap.layers.base import Layer, register_layer
from riskmap.costmap.layers.obstacle import ObstacleLayer


@register_layer("unknown")
class UnknownLayer(Layer):
    def __init__(self, obstacle: ObstacleLayer):
        self.obstacle = obstacle

    @classmethod
    def from_build(cls, build) -> UnknownLayer:
        return cls(build.obstacle)

    def update_costs(self, master: np.ndarray, box: Box) -> None:
        seen = self.obstacle.seen
        if seen is None:
            return
        sl = np.s_[box[0]:box[1], box[2]:box[3]]
        apply_unknown(self.obstacle.geometry[sl], ~seen[sl], master[sl])
