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

from riskmap.atomic import atomic_path

INDEX_NAMES = ("index", "indexob", "object index")
DEPTH_NAMES = ("depth", "z")


class ExrError(ValueError):
    """An EXR file is missing, unreadable or lacks the wanted channel."""


def read_channels(path: str | os.PathLike, threads: int = 1) -> dict[str, np.ndarray]:
    """All channels of an EXR as 2D arrays (H, W), keyed by full channel name."""
    import OpenEXR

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

    Blender writes indices as exact float32 integers (exact up to 2**24).
    """
    arr = _pick(read_channels(path, threads), INDEX_NAMES, "index", path)
    if arr.dtype == np.float16:
        raise ExrError(f"{path}: index channel is half float, which loses indices above 2048; "
                       "write it as full float")
    if arr.size and (arr.min() < 0 or not np.isfinite(arr).all()):
        raise ExrError(f"{path}: index channel holds negative or non-finite values")
    dtype = np.int32 if not arr.size or arr.max() < 2**31 else np.int64
    return (arr + 0.5).astype(dtype)


def read_depth(path: str | os.PathLike, threads: int = 1) -> np.ndarray:
    """Depth (H, W) in metres as float32; non-finite or huge values mean no depth."""
    return np.asarray(_pick(read_channels(path, threads), DEPTH_NAMES, "depth", path), np.float32)


def write_exr(path: str | os.PathLike, channels: dict[str, np.ndarray]) -> None:
    """Write float32 channels to ``path`` atomically (temp file, then rename)."""
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    chans = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in channels.items()}
    with atomic_path(path) as tmp, OpenEXR.File(header, chans) as f:
        f.write(str(tmp))
