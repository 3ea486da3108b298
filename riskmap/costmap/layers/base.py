"""The layer interface of the costmap (Nav2's ``nav2_costmap_2d::Layer``): what a layer is
built from, what it is given per update, what it declares, and Nav2's ``updateWithMax``.

A layer keeps its own state and costs. Per update, in the order of the ``plugins`` list:

1. :meth:`Layer.update_bounds` brings the layer up to date with the update's
   :class:`LayerUpdate` (new readings, the time, a rolling window's shift; None for a map
   built once, as a single frame's) and returns the windows whose costs it changed since its
   last call (Nav2's ``updateBounds``);
2. :func:`~riskmap.costmap.master.combine` recomputes the master in the union of every layer's
   windows: the master is reset to free there, then each layer writes its costs into it
   (:meth:`Layer.update_costs`, Nav2's ``updateCosts``), in order.

The single-frame map, the fused map and the fused map's full recompute all go through that
one combine. Windows (boxes) are cells ``(row0, row1, col0, col1)``, half-open, of the current
grid (:mod:`riskmap.costmap.geometry`). The parameter file's ``plugins`` list names the layers,
their order and, under each name, their own parameters (:mod:`riskmap.costmap.registry`,
:mod:`riskmap.costmap.layers`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from riskmap.costmap.geometry import Box, GridSpec
from riskmap.costmap.params import RESOLUTION_M, CostmapParams
from riskmap.costmap.tracker import HumanTracker
from riskmap.costmap.types import Human


@dataclass(frozen=True)
class LayerUpdate:
    """What one update of the fused map gives its layers: ``t`` (s since the first update),
    ``t_s`` (the update's own time, s), the grid after a rolling window moved, ``shift``
    (rows, cols) it moved (cell [r, c] of before is [r - rows, c - cols] now), ``sensor``
    (x, y) m, ``ray_ends`` (M, 2) m, ``points`` (class name -> labelled points (N, 2) m),
    ``obstacles`` (K, 2) m and ``people`` (P, 2) m seen."""

    t: float
    t_s: float
    grid: GridSpec
    shift: tuple[int, int]
    sensor: np.ndarray
    ray_ends: np.ndarray
    points: dict[str, np.ndarray]
    obstacles: np.ndarray
    people: np.ndarray


@dataclass(frozen=True)
class LayerBuild:
    """What a layer is built from: the costmap parameters, the grid, the map's obstacle layer
    (the state the others read), ``section`` (the layer's own parameter section as its
    :attr:`Layer.Params` parsed it; None for a layer without one), the inflation ``method`` of
    a map built once, the people (a ``tracker`` for the fused map, or the ``humans`` of a single
    frame) and ``map``: ``"semantic"`` or ``"classic"`` (the classic map inflates every obstacle
    alike with ``params.classic``)."""

    params: CostmapParams
    grid: GridSpec
    obstacle: Layer  # the map's ObstacleLayer
    section: object = None  # the layer's own Params object
    method: str = "fast"
    tracker: HumanTracker | None = None
    humans: tuple[Human, ...] = ()
    map: str = "semantic"


@dataclass
class Nav2Export:
    """A layer's part of a Nav2 parameter file (:mod:`riskmap.costmap.io.nav2`): ``plugins``
    (layer name -> entry, in order, for the costmap node's ``plugins``), ``filters`` (name ->
    entry, Nav2's costmap filters), ``nodes`` (further nodes: name -> ``ros__parameters``),
    ``masks`` (file-name suffix -> (int8 occupancy (H, W), GridSpec): map_server files written
    beside the parameter file; a node's ``yaml_filename`` of ``"{suffix}"`` becomes that file's
    name) and ``left_out`` (what Nav2's layers cannot express, for the docs)."""

    plugins: dict = field(default_factory=dict)
    filters: dict = field(default_factory=dict)
    nodes: dict = field(default_factory=dict)
    masks: dict = field(default_factory=dict)
    left_out: str = ""


class Layer:
    """One cost source of a master costmap, all of it declared in its own file.

    ``name``: its name in a ``plugins`` list (given by
    :func:`~riskmap.costmap.registry.register_layer`, or the name a ``plugins`` list gives a
    layer from outside). ``order``: ``"first"`` or ``"last"`` when the layer must stand there
    in every ``plugins`` list (the obstacle layer is read by the others; the unknown layer
    overrides what came before), else None. ``Params``: the frozen dataclass of the layer's own
    parameter section (the YAML mapping under its name), parsed strictly by
    :func:`~riskmap.costmap.params.parse_section` (or by ``Params.parse(spec, where)`` when it
    defines one); None: the layer takes none. Subclasses implement :meth:`from_build`,
    :meth:`update_bounds` and :meth:`update_costs` (which may only change ``master`` inside
    ``box``), and :meth:`nav2` when Nav2's layers can express them.
    """

    name = ""
    order: str | None = None
    Params: type | None = None

    @classmethod
    def from_build(cls, build: LayerBuild) -> Layer:
        raise NotImplementedError

    @classmethod
    def nav2(cls, params, section, *, map: str = "semantic", resolution: float = RESOLUTION_M
             ) -> Nav2Export:
        """The layer's part of the Nav2 parameter file of ``map``; default: nothing (Nav2 has
        no such layer)."""
        return Nav2Export(left_out="the whole layer (no Nav2 layer computes it)")

    def update_bounds(self, update: LayerUpdate | None) -> list[Box]:
        """Bring the layer's state and costs up to date; the windows whose costs changed."""
        return []

    def update_costs(self, master: np.ndarray, box: Box) -> None:
        """Write the layer's costs into ``master[box]`` (uint8, costmap_2d values)."""


def max_into(master: np.ndarray, costs: np.ndarray, box: Box) -> None:
    """Nav2's ``updateWithMax``: ``master = max(master, costs)`` in ``box``."""
    sl = np.s_[box[0]:box[1], box[2]:box[3]]
    np.maximum(master[sl], costs[sl], out=master[sl])


