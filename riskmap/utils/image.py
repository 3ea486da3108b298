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
    try:
        bgr = None if _truncated_jpeg(path) else cv2.imread(str(path), cv2.IMREAD_COLOR)
    except cv2.error:  # a header beyond OpenCV's pixel limit: PIL's decides (its bomb check)
        bgr = None
    if bgr is not None:
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    try:
        with Image.open(path) as im:
            return np.asarray(ImageOps.exif_transpose(im).convert("RGB"))
    except Exception as e:
        raise ImageReadError(
            f"{path}: cannot decode the image ({' '.join(str(e).split())}); the file is "
            "missing, truncated or corrupt (or too large to decode): re-render it and rebuild "
            "the dataset (tools/build_coco.py checks every PNG)"
        ) from e


def worker_message(e: BaseException) -> str:
    """The one-line message of an error raised in a data-loader worker: PyTorch re-raises it
    in the main process with the worker's whole traceback as its text, whose last line is
    ``<module>.<Type>: <message>``; other errors' text as it is."""
    text = str(e).strip()
    if "Traceback (most recent call last)" not in text:
        return text
    last = text.splitlines()[-1]
    head, sep, rest = last.partition(": ")
    return rest if sep and head.endswith(type(e).__name__) else last


def _truncated_jpeg(path: str | os.PathLike) -> bool:
    """A JPEG without its end-of-image marker: OpenCV would decode what is there and fill
    the rest with grey (only a libjpeg warning says so); PIL raises for it instead.

    FF D9 appears nowhere in the entropy-coded data (an FF there is followed by 00 or a
    restart marker), so its absence from the file's last bytes means the file was cut.
    """
    if os.fspath(path).lower().rsplit(".", 1)[-1] not in ("jpg", "jpeg"):
        return False
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(f.tell() - _JPEG_TAIL, 0))
            return b"\xff\xd9" not in f.read()
    except OSError:
        return True


_JPEG_TAIL = 4096  # bytes at a JPEG's end searched for its end marker (padding may follow)


def check_image_file(path: str | os.PathLike) -> None:
    """ImageReadError naming ``path`` if it is missing or a cut JPEG/PNG, without decoding
    it (a gallery checks every input before it loads its models)."""
    p = os.fspath(path)
    if not os.path.isfile(p):
        raise ImageReadError(f"{p}: image file not found")
    cut = _truncated_jpeg(p)
    if p.lower().endswith(".png"):
        with open(p, "rb") as f:
            f.seek(max(os.path.getsize(p) - 12, 0))
            cut = b"IEND" not in f.read()  # a PNG ends with its IEND chunk
    if cut:
        raise ImageReadError(f"{p}: the image file is truncated (its end is missing); copy or "
                             "export it again, or leave it out")


def mask_box(mask: np.ndarray) -> list[int]:
    """Bounding box x0, y0, x1, y1 (pixels, x1/y1 exclusive) of a non-empty (H, W) mask."""
    ys, xs = np.nonzero(mask)
    return [int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1]
