"""Instance masks packed into one integer map, so that imgaug warps all of them at once.

Bit ``i % 31`` of channel ``i // 31`` of an (H, W, C) int32 map is set where instance ``i``
(0-based, annotation order) covers the pixel; the sign bit stays unused. Nearest-neighbour
warps and resizes of the map move every mask exactly as the image; the kernels (numba, one
thread) turn it back into tight XYXY pixel boxes and (N, H, W) bool masks.
"""

from __future__ import annotations

import numpy as np
import pycocotools.mask as mask_util
from numba import njit

# Bits per channel of the packed instance map (int32, sign bit unused).
_BITS = 31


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
