"""The augmentation grid (the paper's Fig. 6): one training image plain, then augmented draws.

Each tile is what the training mapper feeds the model (its masks and boxes), drawn by safety
class as in the galleries.
"""

from __future__ import annotations

from pathlib import Path

import imgaug
import numpy as np
from detectron2.data import MetadataCatalog
from PIL import Image

from riskmap.data.datasets import get_dataset_dicts
from riskmap.data.mapper import RiskmapDatasetMapper
from riskmap.utils.atomic import atomic_path
from riskmap.utils.visualizer import draw_safety


def render_augmentation_grid(cfg, out_path, index: int = 0, draws: int = 7, seed: int = 0,
                             columns: int = 4):
    """Fig. 6-style PNG: training image ``index`` plain, then ``draws`` augmented draws.

    Uses cfg's training set (registered by riskmap.data.datasets) and cfg.RISKMAP.AUGMENT; each
    tile shows the mapper's masks and boxes coloured by safety class, as in the galleries.
    """
    dicts = get_dataset_dicts(cfg.DATASETS.TRAIN[0])
    if not 0 <= index < len(dicts):
        raise IndexError(f"--index {index} out of range: {cfg.DATASETS.TRAIN[0]} has "
                         f"{len(dicts)} images")
    plain = RiskmapDatasetMapper(cfg, is_train=True, augment=False)
    aug = RiskmapDatasetMapper(cfg, is_train=True, augment=True)
    imgaug.seed(seed)
    aug._seeded = True
    meta = MetadataCatalog.get(cfg.DATASETS.TRAIN[0])
    tiles = []
    for k in range(draws + 1):
        d = (plain if k == 0 else aug)(dicts[index])
        img = d["image"].numpy().transpose(1, 2, 0)
        img = img[..., ::-1] if cfg.INPUT.FORMAT == "BGR" else img
        inst = d["instances"]
        classes = inst.gt_classes.tolist()
        tiles.append(draw_safety(np.ascontiguousarray(img), list(inst.gt_masks.tensor.numpy()),
                                 inst.gt_boxes.tensor.numpy(),
                                 [meta.thing_classes[c] for c in classes],
                                 [meta.safety_classes[c] for c in classes]))
    th = max(t.shape[0] for t in tiles)
    tw = max(t.shape[1] for t in tiles)
    rows = -(-len(tiles) // columns)
    grid = np.full((rows * (th + 4), columns * (tw + 4), 3), 255, np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, columns)
        grid[r * (th + 4):r * (th + 4) + t.shape[0], c * (tw + 4):c * (tw + 4) + t.shape[1]] = t
    out_path = Path(out_path)
    with atomic_path(out_path) as tmp:
        Image.fromarray(grid).save(tmp, format="PNG")
    return out_path
