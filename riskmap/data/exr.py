"""OpenEXR reading and writing for the raw dataset format.

Index EXRs hold one float32 channel of object pass indices (0 = background);
depth EXRs hold distance along the camera's optical axis in metres. Channels are
found by name, so both plain files (``index``, ``depth``) and Blender multilayer
files (``ViewLayer.IndexOB.X``, ``...Depth.Z``) work.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import OpenEXR

from riskmap.utils.atomic import atomic_path

INDEX_NAMES = ("index", "indexob", "object index")
DEPTH_NAMES = ("depth", "z")
# float32 holds every integer exactly up to 2**24 (24-bit significand), not beyond
FLOAT32_EXACT_MAX = 2**24


class ExrError(ValueError):
    """An EXR file is missing, unreadable or lacks the wanted channel."""


def read_channels(path: str | os.PathLike, threads: int = 1) -> dict[str, np.ndarray]:
    """All channels of an EXR as 2D arrays (H, W), keyed by full channel name."""
    path = Path(path)
    if not path.is_file():
        raise ExrError(f"{path}: EXR file not found (re-render it or remove its PNG)")
    try:
        with OpenEXR.File(str(path), separate_channels=True, num_threads=threads) as f:
            out = {}
            for part in f.parts:
                for name, ch in part.channels.items():
                    out[name] = ch.pixels
            return out
    except Exception as e:  # OpenEXR raises plain RuntimeError for corrupt files
        raise ExrError(f"{path}: cannot read EXR ({e}); the file is corrupt, re-render it") from e


def _pick(channels: dict[str, np.ndarray], names: tuple[str, ...], what: str, path) -> np.ndarray:
    def matches(full: str) -> bool:
        parts = [p.lower() for p in full.split(".")]
        low = full.lower()
        return any(n in parts or low == n or (" " in n and n in low) for n in names)

    hits = [k for k in channels if matches(k)]
    if not hits:
        raise ExrError(
            f"{path}: no {what} channel (looked for {', '.join(names)}; found "
            f"{', '.join(channels) or 'none'}); render with the object-index pass enabled"
            if what == "index"
            else f"{path}: no {what} channel (found {', '.join(channels) or 'none'})"
        )
    # Multilayer files carry X/Y/Z or R/G/B copies: any one holds the value.
    return channels[sorted(hits)[0]]


def read_index(path: str | os.PathLike, threads: int = 1) -> np.ndarray:
    """Object pass indices (H, W) as int32 (int64 past 2**31); 0 = background.

    A float channel must hold whole numbers from 0 to 2**24 = 16,777,216: float32 has a
    24-bit significand, so that is the range in which every integer is exact (above it
    only every second one is). Blender writes its object-index pass this way. A value
    with a fraction (a filtered, resampled or anti-aliased index pass) names no object and
    is an error, as is a value above 2**24. Unsigned-integer channels are taken as they are.
    """
    arr = _pick(read_channels(path, threads), INDEX_NAMES, "index", path)
    if arr.dtype.kind in "ui":
        dtype = np.int32 if not arr.size or arr.max() < 2**31 else np.int64
        return arr.astype(dtype)
    if arr.dtype == np.float16:
        raise ExrError(f"{path}: index channel is half float, which loses indices above 2048; "
                       "write it as full float")
    if not arr.size:
        return arr.astype(np.int32)
    if arr.min() < 0 or not np.isfinite(arr).all():
        raise ExrError(f"{path}: index channel holds negative or non-finite values")
    if arr.max() > FLOAT32_EXACT_MAX:
        n = int(np.count_nonzero(arr > FLOAT32_EXACT_MAX))
        raise ExrError(
            f"{path}: {n} pixels of the index channel are above 2**24 = {FLOAT32_EXACT_MAX}, "
            "where float32 cannot hold every integer; use smaller pass indices"
        )
    index = arr.astype(np.int32)
    frac = index != arr
    if frac.any():
        n = int(np.count_nonzero(frac))
        example = float(arr[frac][0])
        raise ExrError(
            f"{path}: {n} pixels of the index channel are not whole numbers (e.g. {example:g}); "
            "pass indices must be exact integers: write the object-index pass as rendered, "
            "never filtered, resampled or anti-aliased"
        )
    return index


def read_depth(path: str | os.PathLike, threads: int = 1) -> np.ndarray:
    """Depth (H, W) in metres as float32; non-finite or huge values mean no depth."""
    return np.asarray(_pick(read_channels(path, threads), DEPTH_NAMES, "depth", path), np.float32)


def write_exr(path: str | os.PathLike, channels: dict[str, np.ndarray]) -> None:
    """Write float32 channels to ``path`` atomically (temp file, then rename)."""
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    chans = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in channels.items()}
    with atomic_path(path) as tmp, OpenEXR.File(header, chans) as f:
        f.write(str(tmp))
