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
from numba import njit
from scipy.special import ndtri

# Bits per channel of the packed instance map (int32, sign bit unused).
_BITS = 31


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
        _or_mask(packed, m, *divmod(i, _BITS))
    return packed


def _or_mask(packed: np.ndarray, mask: np.ndarray, channel: int, bit: int) -> None:
    """OR ``1 << bit`` into ``packed[:, :, channel]`` where the HxW bool ``mask`` is set."""
    ys, xs = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
    if ys.size:  # only the mask's bounding box: most instances are small
        y0, y1, x0, x1 = ys[0], ys[-1] + 1, xs[0], xs[-1] + 1
        packed[y0:y1, x0:x1, channel] |= mask[y0:y1, x0:x1].astype(np.int32) << bit


@njit(cache=True, nogil=True)
def _paint_rle(counts: np.ndarray, packed: np.ndarray, channel: int, bit: int) -> None:
    """OR ``1 << bit`` into ``packed[:, :, channel]`` where a compressed COCO RLE is set.

    ``counts``: the RLE's ``counts`` string as uint8 (pycocotools' 6-bit code, run lengths
    alternating background/foreground over the column-major pixel order).
    """
    h = packed.shape[0]
    value = np.int32(1) << bit
    pos, run, p, n = 0, 0, 0, counts.shape[0]
    prev2, prev1 = 0, 0
    while p < n:
        x, k, more = 0, 0, True
        while more:
            c = np.int64(counts[p]) - 48
            x |= (c & 0x1F) << (5 * k)
            more = (c & 0x20) != 0
            p += 1
            k += 1
            if not more and (c & 0x10) != 0:
                x |= np.int64(-1) << (5 * k)
        if run > 2:
            x += prev2
        prev2, prev1 = prev1, x
        if run % 2 == 1:
            for idx in range(pos, pos + x):
                packed[idx % h, idx // h, channel] |= value
        pos += x
        run += 1


def pack_annotations(segmentations: list, height: int, width: int) -> np.ndarray:
    """:func:`pack_masks` of COCO ``segmentation`` fields, without a full mask per instance.

    Compressed RLE (what tools/build_coco.py writes) is decoded straight into the packed
    map; polygons and uncompressed RLE go through :func:`annotation_mask`.
    """
    channels = max(1, -(-len(segmentations) // _BITS))
    packed = np.zeros((height, width, channels), np.int32)
    for i, seg in enumerate(segmentations):
        c, b = divmod(i, _BITS)
        counts = seg.get("counts") if isinstance(seg, dict) else None
        if isinstance(counts, (str, bytes)) and tuple(seg["size"]) == (height, width):
            raw = counts.encode() if isinstance(counts, str) else counts
            _paint_rle(np.frombuffer(raw, np.uint8), packed, c, b)
        else:
            _or_mask(packed, annotation_mask(seg, height, width), c, b)
    return packed


# De Bruijn table: index of the single set bit of a 32-bit value (lsb * constant >> 27).
_DEBRUIJN = np.array([0, 1, 28, 2, 29, 14, 24, 3, 30, 22, 20, 15, 25, 17, 4, 8, 31, 27, 13,
                      23, 21, 19, 16, 7, 26, 12, 18, 6, 11, 5, 10, 9], np.int64)


@njit(cache=True, nogil=True)
def _packed_boxes(packed: np.ndarray, n: int, table: np.ndarray) -> np.ndarray:
    """[n, 4] y0, x0, y1, x1 (y1/x1 one past the end) of each packed instance; y0 = -1: empty."""
    h, w, channels = packed.shape
    boxes = np.full((n, 4), -1, np.int64)
    for y in range(h):
        for x in range(w):
            for c in range(channels):
                v = np.int64(packed[y, x, c])
                while v != 0:
                    lsb = v & -v
                    i = c * _BITS + table[((lsb * 0x077CB531) & 0xFFFFFFFF) >> 27]
                    v ^= lsb
                    if i >= n:
                        continue
                    if boxes[i, 0] < 0:
                        boxes[i, 0], boxes[i, 1], boxes[i, 2], boxes[i, 3] = y, x, y + 1, x + 1
                    else:
                        boxes[i, 1] = min(boxes[i, 1], x)
                        boxes[i, 2] = y + 1
                        boxes[i, 3] = max(boxes[i, 3], x + 1)
    return boxes


@njit(cache=True, nogil=True)
def _fill_masks(packed: np.ndarray, keep: np.ndarray, boxes: np.ndarray, masks: np.ndarray):
    for j in range(keep.shape[0]):
        c, b = keep[j] // _BITS, keep[j] % _BITS
        y0, x0, y1, x1 = boxes[keep[j], 0], boxes[keep[j], 1], boxes[keep[j], 2], boxes[keep[j], 3]
        for y in range(y0, y1):
            for x in range(x0, x1):
                masks[j, y, x] = (packed[y, x, c] >> b) & 1


def unpack_boxes_and_masks(packed: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(keep, boxes XYXY px float32 [k,4], masks bool [k,H,W]) of ``n`` packed instances.

    Boxes are tight: x1/y1 are one past the last covered pixel column/row. ``keep`` is the
    index of each instance whose mask is not empty.
    """
    h, w = packed.shape[:2]
    packed = np.ascontiguousarray(packed, dtype=np.int32)
    yx = _packed_boxes(packed, n, _DEBRUIJN)
    keep = np.flatnonzero(yx[:, 0] >= 0)
    masks = np.zeros((len(keep), h, w), bool)
    _fill_masks(packed, keep, yx, masks.view(np.uint8))
    boxes = yx[keep][:, [1, 0, 3, 2]].astype(np.float32).reshape(-1, 4)
    return keep.astype(np.int64), boxes, masks


class ImageReadError(OSError):
    """An image file of a dataset is missing, truncated or corrupt; the message names it."""


def read_rgb(path: str) -> np.ndarray:
    """HxWx3 uint8 RGB of an image file (EXIF orientation applied).

    OpenCV decodes PNG/JPEG faster than PIL; files it cannot read go through detectron2's
    reader (PIL). Any failure raises ``ImageReadError`` naming the file: inside a data-loader
    worker the decoder's own message ("image file is truncated") names none.
    """
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is not None:
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    try:
        return utils.read_image(str(path), format="RGB")
    except Exception as e:
        raise ImageReadError(
            f"{path}: cannot decode the image ({type(e).__name__}: {e}); the file is missing, "
            "truncated or corrupt: re-render it and rebuild the dataset (tools/build_coco.py "
            "checks every PNG)"
        ) from e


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


def render_augmentation_grid(cfg, out_path, index: int = 0, draws: int = 7, seed: int = 0,
                             columns: int = 4):
    """Fig. 6-style PNG: training image ``index`` plain, then ``draws`` augmented draws.

    Uses cfg's training set (registered by riskmap.data.datasets) and cfg.RISKMAP.AUGMENT; each
    tile shows the mapper's masks and boxes coloured by safety class, as in the galleries.
    """
    from pathlib import Path

    from detectron2.data import MetadataCatalog
    from PIL import Image

    from riskmap.data.datasets import get_dataset_dicts
    from riskmap.experiments.gallery import draw_safety
    from riskmap.utils.atomic import atomic_path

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
