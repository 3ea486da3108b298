"""Synthetic raw datasets (no Blender) for tests, benchmarks and quick experiments.

Writes exactly the raw format the renderer writes (see ``riskmap.data.coco_builder``):
coloured shapes on a plain background, an object-index EXR, a planar depth EXR and a
camera file. Each individual class has a fixed colour and shape so that a small model
can learn them from a handful of images. Shapes include rings (holes) and split
objects (two disconnected parts); later shapes occlude earlier ones.
"""

from __future__ import annotations

import colorsys
import os
from pathlib import Path

import numpy as np
from PIL import Image

from riskmap.classes import load_class_table
from riskmap.data.exr import write_exr
from riskmap.utils.atomic import atomic_path, write_json

CAMERA_HEIGHT_M = 1.0
FLOOR_DEPTH_M = 6.0
OBJECT_DEPTH_M = 3.0


def class_colour(index: int) -> tuple[int, int, int]:
    """A fixed, well separated RGB colour for the 0-based individual class ``index``."""
    hue = (index * 0.61803398875) % 1.0

    r, g, b = colorsys.hsv_to_rgb(hue, 0.85, 0.95)
    return int(r * 255), int(g * 255), int(b * 255)


def camera_json(width: int, height: int) -> dict:
    """Camera at 1 m height looking along world +y, horizontal (OpenCV camera axes)."""
    f = 0.8 * width
    world_from_camera = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0, CAMERA_HEIGHT_M],
        [0.0, 0.0, 0.0, 1.0],
    ]
    return {
        "width": width,
        "height": height,
        "K": [[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]],
        "world_from_camera": world_from_camera,
    }


def _shape_mask(kind: int, h: int, w: int, box: tuple[int, int, int, int]) -> np.ndarray:
    y0, x0, y1, x1 = box
    yy, xx = np.mgrid[0:h, 0:w]
    inside = (yy >= y0) & (yy < y1) & (xx >= x0) & (xx < x1)
    cy, cx = (y0 + y1 - 1) / 2.0, (x0 + x1 - 1) / 2.0
    ry, rx = max((y1 - y0) / 2.0, 1.0), max((x1 - x0) / 2.0, 1.0)
    ell = ((yy - cy) / ry) ** 2 + ((xx - cx) / rx) ** 2
    if kind == 0:  # rectangle
        return inside
    if kind == 1:  # ellipse
        return ell <= 1.0
    if kind == 2:  # ring: a hole in the middle
        return (ell <= 1.0) & (ell >= 0.3)
    if kind == 3:  # two disconnected bars
        mid = (x0 + x1) // 2
        gap = max((x1 - x0) // 6, 1)
        return inside & ((xx < mid - gap) | (xx >= mid + gap))
    # triangle
    t = (yy - y0) / max(y1 - y0, 1)
    half = t * (x1 - x0) / 2.0
    return inside & (np.abs(xx - cx) <= half + 0.5)


def write_raw_dataset(
    raw_dir: str | os.PathLike,
    num_images: int,
    width: int = 64,
    height: int = 64,
    seed: int = 0,
    instances_per_image: tuple[int, int] = (2, 5),
    categories: list[str] | None = None,
    first_stem: int = 0,
    with_depth: bool = True,
) -> Path:
    """Write ``num_images`` synthetic images in the raw format into ``raw_dir``.

    Stems are ``f"{first_stem + i:06d}"``. Pass indices are unique within the folder.
    Returns ``raw_dir``.
    """
    raw = Path(raw_dir)
    for sub in ("images", "index", "depth", "cameras"):
        (raw / sub).mkdir(parents=True, exist_ok=True)
    table = load_class_table()
    all_classes = list(table.individual_classes)
    cats = categories or all_classes
    rng = np.random.default_rng(seed)
    instances: dict[str, dict] = {}
    next_index = 1
    for i in range(num_images):
        stem = f"{first_stem + i:06d}"
        bg = rng.integers(20, 80, size=3)
        rgb = np.empty((height, width, 3), np.uint8)
        rgb[:] = bg
        index = np.zeros((height, width), np.float32)
        depth = np.full((height, width), FLOOR_DEPTH_M, np.float32)
        lo, hi = instances_per_image
        for _ in range(int(rng.integers(lo, hi + 1))):
            cat = cats[int(rng.integers(len(cats)))]
            cid = all_classes.index(cat)
            bh = int(rng.integers(max(height // 6, 3), max(height // 2, 4) + 1))
            bw = int(rng.integers(max(width // 6, 3), max(width // 2, 4) + 1))
            y0 = int(rng.integers(0, height - bh + 1))
            x0 = int(rng.integers(0, width - bw + 1))
            mask = _shape_mask(cid % 5, height, width, (y0, x0, y0 + bh, x0 + bw))
            if not mask.any():
                continue
            rgb[mask] = class_colour(cid)
            index[mask] = next_index
            depth[mask] = OBJECT_DEPTH_M
            instances[str(next_index)] = {"object": f"{cat}.{next_index:05d}", "category": cat}
            next_index += 1
        with atomic_path(raw / "images" / f"{stem}.png") as tmp:
            Image.fromarray(rgb).save(tmp, format="PNG")
        write_exr(raw / "index" / f"{stem}.exr", {"index": index})
        if with_depth:
            write_exr(raw / "depth" / f"{stem}.exr", {"depth": depth})
            write_json(raw / "cameras" / f"{stem}.json", camera_json(width, height))
    write_json(raw / "scene.json", {"instances": instances, "generator": "synthetic", "seed": seed},
               indent=1)
    return raw
