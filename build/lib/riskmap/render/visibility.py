"""Cheap view checks before the full render: a grid of camera rays cast into the scene."""

from __future__ import annotations

import numpy as np


def grid_pixels(width: int, height: int, nx: int, ny: int) -> np.ndarray:
    """Pixel centres (N, 2) of an ``nx`` x ``ny`` grid spread over the image (pixels)."""
    u = (np.arange(nx) + 0.5) * width / nx
    v = (np.arange(ny) + 0.5) * height / ny
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu.ravel(), vv.ravel()], axis=1)


def _visible_hit(scene, depsgraph, origin, direction, max_skips=8):
    """First hit of a ray that the renderer sees: objects hidden from render are passed."""
    from mathutils import Vector

    o, d = Vector(origin), Vector(direction)
    for _ in range(max_skips):
        hit, loc, _n, _i, obj, _m = scene.ray_cast(depsgraph, o, d)
        if not hit:
            return None
        orig = obj.original if obj is not None else None
        if orig is not None and (orig.hide_render or not orig.visible_camera):
            o = loc + d * 1e-4
            continue
        return orig
    return None


def ray_grid_stats(scene, depsgraph, pose_cv: np.ndarray, K: np.ndarray, width: int,
                   height: int, grid: tuple[int, int]) -> tuple[int, float]:
    """(number of annotated objects hit, fraction of rays hitting an annotated object).

    ``pose_cv``: world-from-camera (OpenCV axes); rays through a grid of pixel centres.
    Annotated means ``pass_index > 0``.
    """
    pix = grid_pixels(width, height, min(grid[0], width), min(grid[1], height))
    rays = np.linalg.solve(K, np.c_[pix, np.ones(len(pix))].T).T
    dirs = rays @ pose_cv[:3, :3].T
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    origin = pose_cv[:3, 3]
    hit_ids: set[int] = set()
    covered = 0
    for d in dirs:
        obj = _visible_hit(scene, depsgraph, origin, d)
        if obj is not None and obj.pass_index > 0:
            covered += 1
            hit_ids.add(obj.pass_index)
    return len(hit_ids), covered / len(dirs)


def index_stats(index: np.ndarray) -> tuple[int, float]:
    """(number of distinct annotated indices, fraction of annotated pixels) of an index image."""
    nz = index > 0
    return int(len(np.unique(index[nz]))), float(nz.mean())
