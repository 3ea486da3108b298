"""The layers of a master costmap (Nav2's ``plugins:``), one file each, and their build.

A layer is one class in one file: the interface is :class:`~riskmap.costmap.layers.base.Layer`
(what it declares: its ``name``, its ``order`` rule, its own parameter section ``Params`` and
its Nav2 export). :mod:`riskmap.costmap.registry` finds it: a module of this package
(``obstacle``, ``inflation`` (one channel per safety class; every obstacle alike in the classic
map), ``social``, ``keepout``, ``unknown``), an entry point, or a ``plugin:
package.module:Class`` path in its section. The parameter file's ``plugins`` list names the
semantic map's layers in order (default ``[obstacle, inflation, social, unknown]``),
``classic_plugins`` the classic map's (``[obstacle, inflation, unknown]``);
:class:`~riskmap.costmap.params.CostmapParams` checks both when it is built.
"""

from __future__ import annotations

from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.layers.base import Layer, LayerBuild
from riskmap.costmap.layers.obstacle import ObstacleLayer
from riskmap.costmap.params import CostmapParams

MAPS = ("semantic", "classic")


def build_layers(params: CostmapParams, obstacle: ObstacleLayer, grid: GridSpec, *,
                 map: str = "semantic", method: str = "fast", tracker=None, humans=()
                 ) -> list[Layer]:
    """The layers of ``map`` (``params.plugins``, or ``params.classic_plugins`` for the classic
    map) in order, around the map's one ``obstacle`` layer."""
    if map not in MAPS:
        raise ValueError(f"map must be one of {', '.join(MAPS)}, got {map!r}")
    names = params.plugins if map == "semantic" else params.classic_plugins
    return [params.layer(n).from_build(LayerBuild(params, grid, obstacle, params.section(n),
                                                  method, tracker, tuple(humans), map))
            for n in names]


def layer_of(layers: list[Layer], cls: type) -> Layer | None:
    """The first layer of class ``cls`` in ``layers``, or None."""
    return next((la for la in layers if isinstance(la, cls)), None)
