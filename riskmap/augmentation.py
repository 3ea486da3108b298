"""Training-time data mapper with the paper's live imgaug augmentation.

The five augmenters (horizontal flip, motion blur, dropout + noise, hue/saturation shift,
perspective transform) form an imgaug ``SomeOf``: for each image a random subset of them is
applied. Instance masks travel through the geometric ones as one bit-packed integer map
(bit ``i`` of a pixel = instance ``i`` covers it) that imgaug warps with nearest-neighbour
interpolation, so every mask moves exactly as the image does; boxes are then recomputed
tightly from the augmented masks and instances whose mask vanished are dropped.

Images are resized with detectron2's ResizeShortestEdge (the packed map with nearest
neighbour). Output: detectron2's dataset dict with ``image`` (CHW uint8 in cfg.INPUT.FORMAT)
and ``instances`` (gt_boxes XYXY pixels, gt_classes 0-based, gt_masks as BitMasks).
"""

from __future__ import annotations

import copy

import cv2
import imgaug
import imgaug.augmenters as iaa
import numpy as np
import pycocotools.mask as mask_util
import torch
from detectron2.data import detection_utils as utils
from detectron2.data import transforms as T
from detectron2.structures import BitMasks, Boxes, BoxMode, Instances
from imgaug.augmentables.segmaps import SegmentationMapsOnImage

# Bits per channel of the packed instance map (int32, sign bit unused).
_BITS = 31


def build_augmenter(aug_cfg) -> iaa.SomeOf:
    """The paper's five augmenters as one imgaug SomeOf, parameters from cfg.RISKMAP.AUGMENT."""
    k_lo, k_hi = aug_cfg.MOTION_BLUR_KERNEL
    return iaa.SomeOf(
        tuple(aug_cfg.SOME_OF),
        [
            iaa.Fliplr(1.0, name="flip"),
            iaa.MotionBlur(k=(max(int(k_lo), 3), max(int(k_hi), 3)), name="motion_blur"),
            iaa.Sequential(
                [
                    iaa.Dropout(tuple(aug_cfg.DROPOUT), per_channel=False),
                    iaa.AdditiveGaussianNoise(scale=tuple(aug_cfg.NOISE_STD), per_channel=False),
                ],
                name="dropout_noise",
            ),
            iaa.AddToHueAndSaturation(
                value_hue=tuple(aug_cfg.HUE_SHIFT),
                value_saturation=tuple(aug_cfg.SATURATION_SHIFT),
                name="hue_saturation",
            ),
            # keep_size=False: imgaug would resize image (cubic) and maps (nearest) back
            # separately, shifting masks by up to a pixel; the mapper's resize follows.
            iaa.PerspectiveTransform(scale=tuple(aug_cfg.PERSPECTIVE_SCALE), keep_size=False,
                                     name="perspective"),
        ],
        random_order=True,
    )


def annotation_mask(segmentation, height: int, width: int) -> np.ndarray:
    """HxW bool mask of one COCO ``segmentation`` (polygons, RLE or uncompressed RLE)."""
    if isinstance(segmentation, list):
        if not segmentation:
            return np.zeros((height, width), bool)
        rle = mask_util.merge(mask_util.frPyObjects(segmentation, height, width))
    elif isinstance(segmentation.get("counts"), list):
        rle = mask_util.frPyObjects(segmentation, height, width)
    else:
        rle = segmentation
    return mask_util.decode(rle).astype(bool)


def pack_masks(masks: list[np.ndarray], height: int, width: int) -> np.ndarray:
    """HxWxC int32 map: bit ``i % 31`` of channel ``i // 31`` = pixel in mask ``i``."""
    channels = max(1, -(-len(masks) // _BITS))
    packed = np.zeros((height, width, channels), np.int32)
    for i, m in enumerate(masks):
        c, b = divmod(i, _BITS)
        packed[..., c] |= m.astype(np.int32) << b
    return packed


def unpack_boxes_and_masks(packed: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(keep, boxes XYXY px float32 [k,4], masks bool [k,H,W]) of ``n`` packed instances.

    Boxes are tight: x1/y1 are one past the last covered pixel column/row. ``keep`` is the
    index of each instance whose mask is not empty.
    """
    h, w = packed.shape[:2]
    rows = np.bitwise_or.reduce(packed, axis=1)  # [H, C]: instances present in each row
    cols = np.bitwise_or.reduce(packed, axis=0)  # [W, C]
    keep, boxes, crops = [], [], []
    for i in range(n):
        c, b = divmod(i, _BITS)
        ys = np.flatnonzero((rows[:, c] >> b) & 1)
        if ys.size == 0:
            continue
        xs = np.flatnonzero((cols[:, c] >> b) & 1)
        y0, y1, x0, x1 = ys[0], ys[-1] + 1, xs[0], xs[-1] + 1
        keep.append(i)
        boxes.append((x0, y0, x1, y1))
        crops.append(((packed[y0:y1, x0:x1, c] >> b) & 1).astype(bool))
    masks = np.zeros((len(keep), h, w), bool)
    for j, (x0, y0, x1, y1) in enumerate(boxes):
        masks[j, y0:y1, x0:x1] = crops[j]
    return (np.asarray(keep, np.int64), np.asarray(boxes, np.float32).reshape(-1, 4), masks)


class RiskmapDatasetMapper:
    """Dataset dict -> model input, with optional imgaug augmentation (training only).

    ``augment=None`` takes cfg.RISKMAP.AUGMENT.ENABLED when training and never augments
    at test time. Crowd annotations are ignored.
    """

    def __init__(self, cfg, is_train: bool = True, augment: bool | None = None):
        self.is_train = is_train
        self.image_format = cfg.INPUT.FORMAT
        self.augment = bool(cfg.RISKMAP.AUGMENT.ENABLED if augment is None else augment)
        self.augment = self.augment and is_train
        self.augmenter = build_augmenter(cfg.RISKMAP.AUGMENT) if self.augment else None
        if is_train:
            self.resize = T.ResizeShortestEdge(cfg.INPUT.MIN_SIZE_TRAIN, cfg.INPUT.MAX_SIZE_TRAIN,
                                               cfg.INPUT.MIN_SIZE_TRAIN_SAMPLING)
        else:
            self.resize = T.ResizeShortestEdge(cfg.INPUT.MIN_SIZE_TEST, cfg.INPUT.MAX_SIZE_TEST,
                                               "choice")
        self._seeded = False

    def _seed_worker(self) -> None:
        # imgaug has its own global RNG; seed it from torch's per-worker seed so that
        # data-loader workers draw different augmentations.
        if not self._seeded:
            imgaug.seed(int(torch.initial_seed() % (2**31)))
            self._seeded = True

    def __call__(self, dataset_dict: dict) -> dict:
        d = copy.deepcopy(dataset_dict)
        image_rgb = utils.read_image(d["file_name"], format="RGB")
        utils.check_image_size(d, image_rgb)
        h, w = image_rgb.shape[:2]
        anns = [a for a in d.pop("annotations", []) if not a.get("iscrowd", 0)]
        masks = [annotation_mask(a["segmentation"], h, w) for a in anns]
        packed = pack_masks(masks, h, w)
        if self.augment:
            self._seed_worker()
            seg = SegmentationMapsOnImage(packed, shape=image_rgb.shape)
            image_rgb, seg = self.augmenter(image=image_rgb, segmentation_maps=seg)
            packed = seg.get_arr()
        tf = self.resize.get_transform(image_rgb)
        nh, nw = int(tf.new_h), int(tf.new_w)
        if (nh, nw) != image_rgb.shape[:2]:
            image_rgb = tf.apply_image(image_rgb)
            # NEAREST_EXACT samples pixel centres like PIL, which resizes the image.
            packed = cv2.resize(packed, (nw, nh), interpolation=cv2.INTER_NEAREST_EXACT)
            if packed.ndim == 2:
                packed = packed[..., None]
        image = image_rgb[..., ::-1] if self.image_format == "BGR" else image_rgb
        d["image"] = torch.as_tensor(np.ascontiguousarray(image.transpose(2, 0, 1)))
        if not self.is_train:
            return d
        keep, boxes, bitmasks = unpack_boxes_and_masks(packed, len(anns))
        inst = Instances(image.shape[:2])
        inst.gt_boxes = Boxes(torch.as_tensor(boxes))
        inst.gt_classes = torch.as_tensor([int(anns[i]["category_id"]) for i in keep],
                                          dtype=torch.int64)
        inst.gt_masks = BitMasks(torch.from_numpy(bitmasks))
        d["instances"] = inst
        return d


def boxes_xyxy(annotations: list[dict]) -> np.ndarray:
    """XYXY pixel boxes of detectron2 dataset-dict annotations (for tools and tests)."""
    return np.asarray([BoxMode.convert(a["bbox"], a["bbox_mode"], BoxMode.XYXY_ABS)
                       for a in annotations], np.float32).reshape(-1, 4)


def render_augmentation_grid(cfg, out_path, index: int = 0, draws: int = 7, seed: int = 0,
                             columns: int = 4):
    """Fig. 6-style PNG: training image ``index`` plain, then ``draws`` augmented draws.

    Uses cfg's training set (registered by riskmap.datasets) and cfg.RISKMAP.AUGMENT; each
    tile shows the mapper's masks and boxes coloured by safety class, as in the galleries.
    """
    from pathlib import Path

    from detectron2.data import MetadataCatalog
    from PIL import Image

    from riskmap.atomic import atomic_path
    from riskmap.datasets import get_dataset_dicts
    from riskmap.gallery import draw_safety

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
