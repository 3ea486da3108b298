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
import torch
from detectron2.data import detection_utils as utils
from detectron2.data import transforms as T
from detectron2.structures import BitMasks, Boxes, BoxMode, Instances
from imgaug.augmentables.segmaps import SegmentationMapsOnImage
from scipy.special import ndtri

from riskmap.data.mask_packing import pack_annotations, unpack_boxes_and_masks
from riskmap.utils.image import read_rgb

# Standard normal quantiles at (k + 0.5) / 2**16: a uniform 16-bit index into them is a
# normal sample, exact once scaled by a std of a few intensity units and rounded.
_NORMAL_QUANTILES = ndtri((np.arange(2**16) + 0.5) / 2**16).astype(np.float32)


class DropoutAndNoise(iaa.meta.Augmenter):
    """imgaug augmenter: pixel dropout, then additive Gaussian noise (photometric only).

    Per image: ``p ~ U(dropout)`` and ``std ~ U(noise_std)`` (8-bit intensity units); each
    pixel is set to black with probability ``p`` (all channels alike), then every pixel gets
    one N(0, std) value (rounded to an integer) added to all its channels, clipped to 0..255:
    the distributions of ``Sequential([Dropout(dropout, per_channel=False),
    AdditiveGaussianNoise(scale=noise_std, per_channel=False)])``. Integer arithmetic and a
    quantile table make it about 1.5x faster at 1280x720 than that pair (20 vs 31 ms here;
    imgaug's binomial and float64 sampling dominate it).
    """

    def __init__(self, dropout=(0.0, 0.03), noise_std=(0.0, 10.0), seed=None, name=None):
        super().__init__(seed=seed, name=name)
        self.dropout = tuple(float(v) for v in dropout)
        self.noise_std = tuple(float(v) for v in noise_std)

    def _augment_batch_(self, batch, random_state, parents, hooks):
        if batch.images is None:
            return batch
        for i, image in enumerate(batch.images):
            h, w = image.shape[:2]
            p = random_state.uniform(*self.dropout)
            std = random_state.uniform(*self.noise_std)
            out = image.astype(np.int16)
            if p > 0:
                out *= random_state.random((h, w, 1)) >= p
            if std > 0:
                table = np.rint(_NORMAL_QUANTILES * np.float32(std)).astype(np.int16)
                out += table[random_state.integers(0, 2**16, (h, w, 1), dtype=np.uint16)]
            batch.images[i] = np.clip(out, 0, 255, out=out).astype(image.dtype)
        return batch

    def get_parameters(self):
        return [self.dropout, self.noise_std]


def build_augmenter(aug_cfg) -> iaa.SomeOf:
    """The paper's five augmenters as one imgaug SomeOf, parameters from cfg.RISKMAP.AUGMENT."""
    k_lo, k_hi = aug_cfg.MOTION_BLUR_KERNEL
    return iaa.SomeOf(
        tuple(aug_cfg.SOME_OF),
        [
            iaa.Fliplr(1.0, name="flip"),
            iaa.MotionBlur(k=(max(int(k_lo), 3), max(int(k_hi), 3)), name="motion_blur"),
            DropoutAndNoise(tuple(aug_cfg.DROPOUT), tuple(aug_cfg.NOISE_STD),
                            name="dropout_noise"),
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
        image_rgb = read_rgb(d["file_name"])
        utils.check_image_size(d, image_rgb)
        h, w = image_rgb.shape[:2]
        anns = [a for a in d.pop("annotations", []) if not a.get("iscrowd", 0)]
        packed = pack_annotations([a["segmentation"] for a in anns], h, w)
        if self.augment:
            self._seed_worker()
            seg = SegmentationMapsOnImage(packed, shape=image_rgb.shape)
            image_rgb, seg = self.augmenter(image=image_rgb, segmentation_maps=seg)
            packed = seg.get_arr()
        tf = self.resize.get_transform(image_rgb)
        nh, nw = int(tf.new_h), int(tf.new_w)
        if (nh, nw) != image_rgb.shape[:2]:
            if image_rgb.shape[:2] != (h, w):
                # Resized by the perspective augmenter, so already resampled once: cv2 is
                # about 10x faster than detectron2's PIL resize (kept for every other image).
                shrink = nh < image_rgb.shape[0]
                image_rgb = cv2.resize(image_rgb, (nw, nh), interpolation=cv2.INTER_AREA
                                       if shrink else cv2.INTER_LINEAR)
            else:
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
