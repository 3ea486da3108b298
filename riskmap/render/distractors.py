"""A hall of procedural distractor objects: the built-in hall with no object of the class table.

A bpy module (it imports bpy at its top): import it only where Blender work starts.
The renders of this hall train the distractor base weights
(:mod:`riskmap.experiments.base_weights`): a detector that has learnt what an object is from
shapes that are none of Table 1's classes, so that it favours none of the three groupings.
Every annotated object is category :data:`riskmap.classes.DISTRACTOR`.

Units and frames as in :mod:`riskmap.render.layout` (metres, radians, z up, floor at z = 0).
Shapes are boxes, drums, balls, towers, gates and slabs stacked with small blocks (at the
CPU presets' input size most instances are a few pixels to a few tens of pixels), each with
a random material kind of the factory's palette. Everything draws from one generator in a
fixed order, so a seed gives the same hall.
"""

from __future__ import annotations

import math

import bpy
import numpy as np

from riskmap.classes import DISTRACTOR
from riskmap.render.layout import Footprint, HallLayout, finish_hall, new_hall
from riskmap.render.mesh import MeshBuilder

# Material kinds of the distractors (riskmap.render.assets.MATERIAL_KINDS).
DISTRACTOR_MATERIALS = ("paint", "plastic", "steel", "wood", "dark", "cloth", "door", "screen")
# Floor-standing shapes; slabs of small blocks are placed besides them.
SHAPES = ("box", "drum", "ball", "tower", "gate")
# (MIN, MAX) floor-standing distractors per layout (fewer where the floor is full).
DISTRACTORS_PER_LAYOUT = (60, 100)


def _kind(rng: np.random.Generator) -> str:
    return str(DISTRACTOR_MATERIALS[int(rng.integers(len(DISTRACTOR_MATERIALS)))])


def _shape(rng: np.random.Generator, shape: str) -> tuple[MeshBuilder, tuple[float, float]]:
    """One shape in its local frame (origin at its footprint's centre, resting on z = 0).

    Returns the builder and the floor size (sx, sy) in metres.
    """
    b = MeshBuilder()
    k = _kind(rng)
    if shape == "box":
        sx, sy, sz = rng.uniform(0.2, 2.0), rng.uniform(0.2, 2.0), rng.uniform(0.15, 2.2)
        b.box((0, 0, sz / 2), (sx, sy, sz), k)
        return b, (sx, sy)
    if shape == "drum":
        r, h = rng.uniform(0.12, 0.8), rng.uniform(0.2, 2.0)
        axis = "z" if rng.random() < 0.7 else "x"
        if axis == "z":
            b.cylinder((0, 0, h / 2), r, h, k, axis="z", segments=16)
            return b, (2 * r, 2 * r)
        b.cylinder((0, 0, r), r, h, k, axis="x", segments=16)
        return b, (h, 2 * r)
    if shape == "ball":
        r = rng.uniform(0.12, 0.7)
        b.sphere((0, 0, r), r, k)
        return b, (2 * r, 2 * r)
    if shape == "tower":
        z, s = 0.0, rng.uniform(0.5, 1.4)
        for _ in range(int(rng.integers(2, 5))):
            h = rng.uniform(0.2, 0.8)
            if rng.random() < 0.5:
                b.box((0, 0, z + h / 2), (s, s * rng.uniform(0.6, 1.0), h), _kind(rng))
            else:
                b.cylinder((0, 0, z + h / 2), s / 2, h, _kind(rng), axis="z", segments=16)
            z += h
            s *= rng.uniform(0.55, 0.9)
        return b, (1.4, 1.4)
    if shape == "gate":
        w, h, t = rng.uniform(0.8, 2.5), rng.uniform(0.8, 2.5), rng.uniform(0.06, 0.2)
        for x in (-w / 2 + t / 2, w / 2 - t / 2):
            b.box((x, 0, h / 2), (t, t, h), k)
        b.box((0, 0, h - t / 2), (w, t, t), k)
        return b, (w, t)
    raise ValueError(f"unknown distractor shape {shape!r}")


def _place_slab(hall: HallLayout, region: Footprint) -> None:
    """A background slab (a low platform) with a grid of small distractor blocks on it."""
    rng = hall.rng
    lx, ly, lz = rng.uniform(0.8, 2.0), rng.uniform(0.6, 1.4), rng.uniform(0.1, 0.9)
    spot = hall.free_spot(region, (lx, ly))
    if spot is None:
        return
    x, y, yaw = spot
    b = MeshBuilder()
    b.box((0, 0, lz / 2), (lx, ly, lz), _kind(rng))
    hall.add(hall.assets.mesh(b, "slab"), None, (x, y, 0.0), yaw, name="slab")
    bx, by, bz = rng.uniform(0.15, 0.5), rng.uniform(0.15, 0.5), rng.uniform(0.1, 0.45)
    nx, ny = max(1, int(lx // bx)), max(1, int(ly // by))
    layers = int(rng.integers(1, 4))
    block = MeshBuilder()
    block.box((0, 0, bz / 2), (bx * 0.96, by * 0.96, bz), _kind(rng))
    mesh = hall.assets.mesh(block, "block")
    c, s = math.cos(yaw), math.sin(yaw)
    for layer in range(layers):
        for i in range(nx):
            for j in range(ny):
                if rng.random() < 0.2:
                    continue
                px, py = (i + 0.5) * bx - nx * bx / 2, (j + 0.5) * by - ny * by / 2
                hall.add(mesh, DISTRACTOR, (x + c * px - s * py, y + s * px + c * py,
                                            lz + layer * bz), yaw, name="block")


def build_distractor_hall(rng: np.random.Generator, camera_group: str = "camera",
                          count: tuple[int, int] = DISTRACTORS_PER_LAYOUT):
    """Build a hall of distractors from ``rng`` into the current (empty) Blender file.

    ``count`` = (MIN, MAX) floor-standing shapes drawn uniformly, plus one slab of small
    blocks per 5 of them. Returns (scene, camera mesh object, info dict) like
    :func:`riskmap.render.layout.build_factory`.
    """
    scene, hall, (X, Y, _) = new_hall(rng, "distractors")
    floor = Footprint(0.5, 0.5, X - 0.5, Y - 0.5)
    n = int(rng.integers(count[0], count[1] + 1))
    for k in range(n):
        if k % 5 == 0:
            _place_slab(hall, floor)
        shape = str(SHAPES[int(rng.integers(len(SHAPES)))])
        b, size = _shape(rng, shape)
        spot = hall.free_spot(floor, size)
        if spot is None:
            mesh, _ = b.finish("unused")
            bpy.data.meshes.remove(mesh)
            continue
        x, y, yaw = spot
        hall.add(hall.assets.mesh(b, shape), DISTRACTOR, (x, y, 0.0), yaw, name=shape)
    return (scene, *finish_hall(hall, camera_group))
