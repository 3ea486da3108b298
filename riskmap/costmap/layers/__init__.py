"""The layers a parameter file's ``plugins`` list names (Nav2's ``plugins:``), checked and
built in its order.

Layers (each module registers its class with :func:`~riskmap.costmap.layers.base.register_layer`):
``obstacle`` (:mod:`~riskmap.costmap.layers.obstacle`), ``inflation`` (one per safety class,
:mod:`~riskmap.costmap.layers.inflation`), ``social`` (:mod:`~riskmap.costmap.layers.social`),
``keepout`` (:mod:`~riskmap.costmap.layers.keepout`), ``unknown``
(:mod:`~riskmap.costmap.layers.unknown`). The default is ``[obstacle, inflation, social,
unknown]``. ``obstacle`` must come first (the other layers read it) and ``unknown``, when
listed, last (it overrides what came before). A layer's own parameters sit under its name.

The classic baseline map is always ``obstacle``, one inflation with ``classic``, ``unknown``.
"""

from __future__ import annotations

from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.layers import inflation, keepout, social, unknown  # noqa: F401
from riskmap.costmap.layers.base import LAYERS, Layer, LayerBuild
from riskmap.costmap.layers.inflation import InflationLayer
from riskmap.costmap.layers.obstacle import ObstacleLayer
from riskmap.costmap.layers.unknown import UnknownLayer
from riskmap.costmap.params import CostmapParamError, CostmapParams


def check_plugins(params: CostmapParams) -> None:
    """Raise :class:`CostmapParamError` unless ``params.plugins`` names registered layers,
    once each, ``obstacle`` first and ``unknown`` last, with valid parameter sections."""
    names = params.plugins
    valid = ", ".join(sorted(LAYERS))
    bad = [n for n in names if n not in LAYERS]
    if bad:
        raise CostmapParamError(f"plugins: unknown layer(s) {', '.join(bad)}; valid: {valid}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise CostmapParamError(f"plugins: {', '.join(dup)} listed more than once")
    if names[0] != "obstacle":
        raise CostmapParamError(f"plugins: the list must start with obstacle (every other "
                                f"layer reads its cells), got {', '.join(names)}")
    if "unknown" in names and names[-1] != "unknown":
        raise CostmapParamError(f"plugins: unknown must come last (it overrides the layers "
                                f"before it), got {', '.join(names)}")
    for n in names:
        try:
            LAYERS[n].check_spec(params.plugin_params.get(n, {}), n)
        except ValueError as e:
            raise CostmapParamError(str(e)) from None


def semantic_layers(params: CostmapParams, obstacle: ObstacleLayer, grid: GridSpec, *,
                    method: str = "fast", tracker=None, humans=()) -> list[Layer]:
    """The semantic map's layers in ``plugins`` order, around ``obstacle``."""
    check_plugins(params)
    return [LAYERS[n].from_build(LayerBuild(params, grid, obstacle,
                                            params.plugin_params.get(n, {}), method, tracker,
                                            tuple(humans)))
            for n in params.plugins]


def classic_layers(params: CostmapParams, obstacle: ObstacleLayer, method: str = "fast"
                   ) -> list[Layer]:
    """The classic map's layers: the obstacles, every one inflated alike, unknown space."""
    return [obstacle, InflationLayer.classic(obstacle, params, method), UnknownLayer(obstacle)]


def layer_of(layers: list[Layer], cls: type) -> Layer | None:
    """The first layer of class ``cls`` in ``layers``, or None."""
    return next((la for la in layers if isinstance(la, cls)), None)
