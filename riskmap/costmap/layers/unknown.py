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
from riskmap.costmap.layers.base import Layer, Nav2Export
from riskmap.costmap.layers.obstacle import ObstacleLayer
from riskmap.costmap.params import RESOLUTION_M
from riskmap.costmap.registry import register_layer


@register_layer("unknown")
class UnknownLayer(Layer):
    """Unknown space: cells no ray saw stay 255 unless inscribed or lethal (costmap_2d's
    ``track_unknown_space`` with ``inflate_unknown: false``)."""

    order = "last"  # it overrides what the layers before it wrote

    def __init__(self, obstacle: ObstacleLayer):
        self.obstacle = obstacle

    @classmethod
    def from_build(cls, build) -> UnknownLayer:
        return cls(build.obstacle)

    @classmethod
    def nav2(cls, params, section, *, map: str = "semantic", resolution: float = RESOLUTION_M
             ) -> Nav2Export:
        """Nav2 keeps unknown space with the node's ``track_unknown_space``."""
        return Nav2Export()

    def update_costs(self, master: np.ndarray, box: Box) -> None:
        seen = self.obstacle.seen
        if seen is None:
            return
        sl = np.s_[box[0]:box[1], box[2]:box[3]]
        apply_unknown(self.obstacle.geometry[sl], ~seen[sl], master[sl])
