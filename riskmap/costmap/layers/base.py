"""The layer interface of the costmap (Nav2's ``nav2_costmap_2d::Layer``) and the one rule that
combines layers into a master costmap.

A layer keeps its own state and costs. Per update, in the order of the ``plugins`` list:

1. :meth:`Layer.update_bounds` brings the layer up to date with the update's
   :class:`LayerUpdate` (new readings, the time, a rolling window's shift; None for a map
   built once, as a single frame's) and returns the windows whose costs it changed since its
   last call (Nav2's ``updateBounds``);
2. :func:`combine` recomputes the master in the union of every layer's windows: the master is
   reset to free there, then each layer writes its costs into it (``updateCosts``), in order.

The single-frame map, the fused map and the fused map's full recompute all go through
:func:`combine`. Windows (boxes) are cells ``(row0, row1, col0, col1)``, half-open, of the
current grid. A layer class registers its name with :func:`register_layer`; the parameter
file's ``plugins`` list names the layers, their order and, under each name, their parameters
(:mod:`riskmap.costmap.layers`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from riskmap.costmap.geometry import Box, GridSpec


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
    (the state the others read), ``spec`` (the layer's own section of the parameter file, a
    mapping; empty when absent), the inflation ``method`` of a map built once, and the people:
    a ``tracker`` (fused map) or the ``humans`` of a single frame."""

    params: object
    grid: GridSpec
    obstacle: object
    spec: dict
    method: str = "fast"
    tracker: object = None
    humans: tuple = ()


class Layer:
    """One cost source of a master costmap.

    ``name``: its name in the ``plugins`` list. Subclasses implement :meth:`from_build`,
    :meth:`update_bounds` and :meth:`update_costs` (which may only change ``master`` inside
    ``box``), and :meth:`check_spec` when they take parameters of their own.
    """

    name = ""

    @classmethod
    def from_build(cls, build: LayerBuild) -> Layer:
        raise NotImplementedError

    @classmethod
    def check_spec(cls, spec: dict, where: str) -> None:
        """Raise ValueError unless ``spec`` (the layer's YAML section) is valid."""
        if spec:
            raise ValueError(f"{where}: layer {cls.name!r} takes no parameters of its own, got "
                             f"{', '.join(spec)}")

    def update_bounds(self, update: LayerUpdate | None) -> list[Box]:
        """Bring the layer's state and costs up to date; the windows whose costs changed."""
        return []

    def update_costs(self, master: np.ndarray, box: Box) -> None:
        """Write the layer's costs into ``master[box]`` (uint8, costmap_2d values)."""


LAYERS: dict[str, type[Layer]] = {}


def register_layer(name: str):
    """Class decorator: the layer class that ``name`` in a ``plugins`` list picks."""
    def deco(cls):
        if name in LAYERS and LAYERS[name] is not cls:
            raise ValueError(f"a costmap layer named {name!r} is already registered")
        cls.name = name
        LAYERS[name] = cls
        return cls
    return deco


def max_into(master: np.ndarray, costs: np.ndarray, box: Box) -> None:
    """Nav2's ``updateWithMax``: ``master = max(master, costs)`` in ``box``."""
    sl = np.s_[box[0]:box[1], box[2]:box[3]]
    np.maximum(master[sl], costs[sl], out=master[sl])


