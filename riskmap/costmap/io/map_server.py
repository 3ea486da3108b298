"""Costmap files: map_server PGM + YAML, raw cost ``.npy``, OccupancyGrid-style int8 ``.npy``.

map_server convention: the PGM's top row is the map's highest y (the grid's last row), so the
array is flipped on writing and reading; the YAML's ``origin`` is [x, y, yaw] of the lower-left
corner (m, rad). The PGM is written in Nav2 map_saver's ``mode: raw``: each pixel holds the
OccupancyGrid value (0..100) and unknown (−1) is 255, which map_server loads back exactly.
Every file is written atomically (:mod:`riskmap.utils.atomic`), so no half-written file is left.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import yaml

from riskmap.costmap.errors import CostmapError
from riskmap.costmap.geometry import GridSpec
from riskmap.utils.atomic import write_bytes

OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.25


class MapFileError(CostmapError):
    """A map_server YAML or PGM file is missing or malformed."""


def save_npy(path: str | os.PathLike, array: np.ndarray) -> Path:
    """``np.save`` to ``path`` atomically."""
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array))
    return write_bytes(path, buf.getvalue())


def occupancy_to_pgm(occ: np.ndarray) -> np.ndarray:
    """OccupancyGrid int8 (row 0 = lowest y) -> PGM pixels uint8 (top row = highest y)."""
    occ = np.asarray(occ, dtype=np.int8)
    pix = np.where(occ < 0, 255, occ).astype(np.uint8)
    return np.flipud(pix)


def write_pgm(path: str | os.PathLike, pixels: np.ndarray) -> Path:
    """Binary PGM (P5, maxval 255) of a uint8 image, top row first."""
    pixels = np.ascontiguousarray(pixels, dtype=np.uint8)
    h, w = pixels.shape
    return write_bytes(path, f"P5\n{w} {h}\n255\n".encode() + pixels.tobytes())


def read_pgm(path: str | os.PathLike) -> np.ndarray:
    """A binary (P5, 8-bit) PGM as uint8 (H, W), top row first; comments allowed."""
    path = Path(path)
    if not path.is_file():
        raise MapFileError(f"PGM file {path} not found")
    data = path.read_bytes()
    fields: list[bytes] = []
    pos = 0
    while len(fields) < 4:
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            pos = data.index(b"\n", pos) + 1
            continue
        end = pos
        while end < len(data) and not data[end:end + 1].isspace():
            end += 1
        fields.append(data[pos:end])
        pos = end
    pos += 1  # one whitespace byte ends the header
    if fields[0] != b"P5" or int(fields[3]) != 255:
        raise MapFileError(f"{path}: expected an 8-bit binary PGM (P5, maxval 255)")
    w, h = int(fields[1]), int(fields[2])
    pix = np.frombuffer(data, np.uint8, count=w * h, offset=pos)
    return pix.reshape(h, w).copy()


def write_map_server(yaml_path: str | os.PathLike, occ: np.ndarray, grid: GridSpec) -> Path:
    """Write ``<name>.pgm`` + ``<name>.yaml`` (map_server, ``mode: raw``) of an int8 grid."""
    yaml_path = Path(yaml_path)
    if occ.shape != grid.shape:
        raise ValueError(f"occupancy grid is {occ.shape}, grid spec is {grid.shape}")
    pgm = yaml_path.with_suffix(".pgm")
    write_pgm(pgm, occupancy_to_pgm(occ))
    text = (
        f"image: {pgm.name}\n"
        f"mode: raw\n"
        f"resolution: {grid.resolution!r}\n"
        f"origin: [{grid.origin_x!r}, {grid.origin_y!r}, 0.0]\n"
        f"negate: 0\n"
        f"occupied_thresh: {OCCUPIED_THRESH}\n"
        f"free_thresh: {FREE_THRESH}\n"
    )
    write_bytes(yaml_path, text.encode())  # bytes: LF line ends on every platform
    return yaml_path


def read_map_server(yaml_path: str | os.PathLike) -> tuple[np.ndarray, GridSpec]:
    """(OccupancyGrid int8 with row 0 = lowest y, grid) of a map_server YAML + image.

    Reads ``mode: raw`` as map_server does: pixel 0..100 is the occupancy value, anything
    else unknown (−1); ``negate: 1`` inverts pixels first. ``trinary``/``scale`` are not the
    format this package writes and are refused.
    """
    yaml_path = Path(yaml_path)
    if not yaml_path.is_file():
        raise MapFileError(f"map YAML {yaml_path} not found")
    meta = yaml.safe_load(yaml_path.read_text()) or {}
    missing = [k for k in ("image", "resolution", "origin", "negate", "occupied_thresh",
                           "free_thresh") if k not in meta]
    if missing:
        raise MapFileError(f"{yaml_path}: missing key(s) {', '.join(missing)}")
    mode = meta.get("mode", "trinary")
    if mode != "raw":
        raise MapFileError(f"{yaml_path}: mode {mode!r} is not supported here; expected 'raw'")
    pix = read_pgm(yaml_path.parent / meta["image"])
    if int(meta["negate"]):
        pix = 255 - pix
    occ = np.where(pix <= 100, pix, -1).astype(np.int8)
    ox, oy = float(meta["origin"][0]), float(meta["origin"][1])
    grid = GridSpec(pix.shape[1], pix.shape[0], float(meta["resolution"]), ox, oy)
    return np.flipud(occ).copy(), grid
