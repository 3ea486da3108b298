"""Images and masks: the one ``read_rgb`` of the project and a mask's bounding box.

Pixels are (H, W, 3) uint8 in RGB order (OpenCV applies a JPEG's EXIF orientation); masks
are (H, W) bool arrays; boxes are x0, y0, x1, y1 in pixels.
"""

from __future__ import annotations

import os

import cv2
import numpy as np
from PIL import Image, ImageOps


class ImageReadError(OSError):
    """An image file is missing, truncated or corrupt; the message names it."""


def read_rgb(path: str | os.PathLike) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a PNG/JPEG file (EXIF orientation applied).

    OpenCV decodes PNG/JPEG faster than PIL; files it cannot read go through PIL. Any failure
    raises :class:`ImageReadError` naming the file: inside a data-loader worker the decoder's
    own message ("image file is truncated") names none.
    """
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is not None:
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    try:
        with Image.open(path) as im:
            return np.asarray(ImageOps.exif_transpose(im).convert("RGB"))
    except Exception as e:
        raise ImageReadError(
            f"{path}: cannot decode the image ({type(e).__name__}: {e}); the file is missing, "
            "truncated or corrupt: re-render it and rebuild the dataset (tools/build_coco.py "
            "checks every PNG)"
        ) from e


def mask_box(mask: np.ndarray) -> list[int]:
    """Bounding box x0, y0, x1, y1 (pixels, x1/y1 exclusive) of a non-empty (H, W) mask."""
    ys, xs = np.nonzero(mask)
    return [int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1]
