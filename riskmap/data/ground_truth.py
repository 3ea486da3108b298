"""Ground truth of renders in the raw format: masks, boxes and classes from the index EXR.

A raw folder holds ``images/<stem>.png``, ``index/<stem>.exr`` (instance pass indices, 0 =
no object) and ``scene.json`` (pass index -> object and individual class). Masks are (H, W)
bool arrays; boxes are x0, y0, x1, y1 in pixels (x1/y1 exclusive).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from riskmap.classes import BACKGROUND, INDIVIDUAL, ClassTable, load_class_table
from riskmap.data.coco_builder import DatasetBuildError, find_raw_dirs
from riskmap.data.exr import read_index
from riskmap.data.schemas import SceneFile, validate
from riskmap.utils.image import mask_box


class GroundTruthError(ValueError):
    """A raw folder without renders, or a ``scene.json`` that does not match the class table."""


def render_stems(raw: str | os.PathLike, max_images: int | None = None) -> list[tuple[Path, str]]:
    """(raw folder, stem) of renders that have both ``images/<stem>.png`` and an index EXR."""
    out = []
    try:
        raw_dirs = find_raw_dirs(raw)
    except DatasetBuildError as e:
        raise GroundTruthError(str(e)) from None
    for d in raw_dirs:
        for png in sorted((d / "images").glob("*.png")):
            if (d / "index" / f"{png.stem}.exr").is_file():
                out.append((d, png.stem))
    if not out:
        raise GroundTruthError(f"{raw}: no render with both images/<stem>.png and index/<stem>.exr")
    return out[:max_images] if max_images else out


def load_ground_truth(raw_dir: str | os.PathLike, stem: str,
                      table: ClassTable | None = None) -> dict:
    """Ground truth of one render: ``masks``, ``boxes`` (x0, y0, x1, y1 px), ``labels``
    (individual classes) and ``safety`` (safety class or None), largest instance first.

    Pass indices present in the index EXR but missing from ``scene.json``, and objects of
    category ``background``, are not objects and are skipped.
    """
    table = table or load_class_table()
    raw_dir = Path(raw_dir)
    scene_path = raw_dir / "scene.json"
    try:
        scene = json.loads(scene_path.read_text())
    except (OSError, ValueError) as e:
        raise GroundTruthError(
            f"{scene_path}: unreadable or without an 'instances' object ({e})"
        ) from None
    instances = {k: v.model_dump() for k, v in validate(
        SceneFile, scene, scene_path, GroundTruthError,
        "mend the file or render the layout again (format: docs/schemas.md)").instances.items()}
    index = read_index(raw_dir / "index" / f"{stem}.exr")
    to_safety = table.to_safety(INDIVIDUAL)
    out = {"masks": [], "boxes": [], "labels": [], "safety": []}
    for idx in np.unique(index):
        entry = instances.get(str(int(idx)))
        if idx == 0 or entry is None:
            continue
        category = entry.get("category") if isinstance(entry, dict) else None
        if category == BACKGROUND:
            continue
        try:
            table.check_individual(category, where=f"{scene_path} (instance {int(idx)})")
        except ValueError as e:
            raise GroundTruthError(str(e)) from None
        mask = index == idx
        out["masks"].append(mask)
        out["boxes"].append(mask_box(mask))
        out["labels"].append(category)
        out["safety"].append(to_safety[category])
    order = np.argsort([-m.sum() for m in out["masks"]], kind="stable")
    return {k: [v[i] for i in order] for k, v in out.items()}
