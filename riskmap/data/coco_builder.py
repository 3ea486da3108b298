"""Raw renders -> one COCO dataset per class grouping of Table 1.

Raw format (one folder per scene layout; a dataset may have several)::

    <raw>/scene.json            {"instances": {"<pass index>": {"object": name, "category": cls}}}
    <raw>/images/<stem>.png     8-bit RGB
    <raw>/index/<stem>.exr      object pass index per pixel (float32), 0 = background
    <raw>/depth/<stem>.exr      optional: planar depth in metres
    <raw>/cameras/<stem>.json   optional: intrinsics and pose

Masks are pixel exact: each visible pass index becomes one compressed-RLE instance
(holes and disconnected parts kept), bbox = tight pixel extent ``[x, y, w, h]`` in
pixels, area = pixel count. The RLE of all instances of an image is computed from the
runs of the column-major index image in one pass, not from one binary mask per
instance. Image ids are the same in every grouping.

Image paths (``file_name``, ``depth_file``, ``camera_file``) are relative to one image root,
the folder holding every ``--src`` (the raw folder itself for one), which each json records
as ``info.image_root``, relative to the json's own folder (so the dataset and the renders can
move together). ``coco_image_root`` resolves it; jsons of older builds (format 1, paths
relative to the dataset folder, no ``info.image_root``) resolve to the dataset folder.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import logging
import math
import numbers
import os
import re
import shutil
import signal
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from PIL import Image
from pycocotools import mask as mask_utils
from tqdm import tqdm

from riskmap.classes import DISTRACTOR, OBJECT, ClassTableError, load_class_table
from riskmap.data.exr import ExrError, read_index
from riskmap.data.names import SPLITS
from riskmap.data.schemas import SceneFile, validate
from riskmap.utils.atomic import atomic_path, fsync_dir, write_json
from riskmap.utils.cli import check_folder

logger = logging.getLogger(__name__)

DEFAULT_MIN_AREA = 10  # pixels; smaller slivers (object edges behind occluders) are noise
CACHE_DIR = ".build_cache"
CACHE_VERSION = 2  # 2: keys cover scene.json and the class table
# The annotation files' format, info.version: 2 = paths relative to info.image_root (1, the
# older builds': relative to the dataset folder, no image_root).
FORMAT_VERSION = "2"
DEFAULT_LICENSE = "unspecified"  # licenses[0].name unless --license names one
# How much of a json's start is read for its "info" (written first) without parsing the rest.
_INFO_HEAD_BYTES = 8192


class DatasetBuildError(ValueError):
    """Bad raw input or arguments; the message names the file and the fix."""


@dataclass(frozen=True)
class RawImage:
    stem: str
    raw_dir: Path
    png: Path
    exr: Path
    depth: Path | None
    camera: Path | None


# ---------------------------------------------------------------------------- discovery


def find_raw_dirs(src: str | os.PathLike | Sequence[str | os.PathLike]) -> list[Path]:
    """Raw folders (those holding ``scene.json``) at or below each ``src``, sorted."""
    srcs = [src] if isinstance(src, (str, os.PathLike)) else list(src)
    out: list[Path] = []
    for s in srcs:
        s = Path(s)
        if not s.exists():
            raise DatasetBuildError(f"{s}: raw dataset folder not found (check --src)")
        if (s / "scene.json").is_file():
            out.append(s)
        else:
            found = sorted(p.parent for p in s.rglob("scene.json"))
            if not found:
                raise DatasetBuildError(
                    f"{s}: no scene.json found in it or below it; --src must point at a raw "
                    "folder written by tools/render_dataset.py (or a folder of them)"
                )
            out.extend(found)
    return sorted(set(out))


def load_scene_mapping(raw_dir: Path) -> dict[int, dict]:
    """``scene.json``'s instances: pass index -> {"object", "category"}, validated."""
    path = raw_dir / "scene.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DatasetBuildError(
            f"{path}: cannot read the instance mapping ({e}); it must be JSON with an "
            '"instances" object: {"<pass index>": {"object": ..., "category": ...}}'
        ) from e
    inst = {k: v.model_dump() for k, v in validate(
        SceneFile, data, path, DatasetBuildError,
        'it must hold an "instances" object: {"<pass index>": {"object": ..., "category": '
        '...}} (docs/schemas.md)').instances.items()}
    table = load_class_table()
    out: dict[int, dict] = {}
    for key, entry in inst.items():
        try:
            idx = int(key)
            cat = entry["category"]
        except (ValueError, KeyError, TypeError) as e:
            raise DatasetBuildError(f"{path}: bad instance entry {key!r}: {entry!r}") from e
        if idx <= 0:
            raise DatasetBuildError(f"{path}: pass index {idx} must be >= 1 (0 is background)")
        try:
            if cat != DISTRACTOR:
                table.check_individual(cat, where=f"{path} (pass index {idx})")
        except ClassTableError as e:
            raise DatasetBuildError(str(e)) from None
        out[idx] = {"object": entry.get("object") or "", "category": cat}
    return out


def list_images(raw_dirs: Iterable[Path]) -> list[RawImage]:
    """Every image of the raw folders, sorted by stem; stems must be unique."""
    seen: dict[str, Path] = {}
    images: list[RawImage] = []
    for raw in raw_dirs:
        img_dir = raw / "images"
        if not img_dir.is_dir():
            raise DatasetBuildError(f"{img_dir}: missing images/ folder in raw folder {raw}")
        for png in sorted(img_dir.glob("*.png")):
            stem = png.stem
            if stem in seen:
                raise DatasetBuildError(
                    f"duplicate image stem {stem!r} in {seen[stem]} and {raw}; stems must be "
                    "unique across raw folders (render layouts with distinct image numbers)"
                )
            seen[stem] = raw
            exr = raw / "index" / f"{stem}.exr"
            if not exr.is_file():
                raise DatasetBuildError(
                    f"{exr}: index EXR missing for {png}; re-render the image or delete the PNG"
                )
            depth = raw / "depth" / f"{stem}.exr"
            cam = raw / "cameras" / f"{stem}.json"
            images.append(RawImage(stem, raw, png, exr, depth if depth.is_file() else None,
                                   cam if cam.is_file() else None))
    images.sort(key=lambda r: r.stem)
    return images


# ---------------------------------------------------------------------------- per image


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) of a PNG that decodes fully; a truncated or corrupt PNG is an error.

    The whole image is decoded (not only its header), so that a file cut short by an
    interrupted copy fails here, naming the file, and not later inside a training worker.
    """
    with open(path, "rb") as f:
        head = f.read(24)
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n":
        raise DatasetBuildError(f"{path}: not a PNG file; re-render it")

    try:
        with Image.open(path) as im:
            im.load()
            return im.size
    except Exception as e:  # PIL raises OSError, SyntaxError, zlib.error ... for bad data
        raise DatasetBuildError(
            f"{path}: PNG does not decode ({e}); the file is truncated or corrupt, re-render it"
        ) from None


def encode_instances(index: np.ndarray, min_area: int = 0) -> list[dict]:
    """All instances of an index image as COCO RLE, in one pass over its runs.

    ``index``: (H, W) integer pass indices, 0 = background. Returns, sorted by pass
    index, dicts ``{"pass_index", "counts" (uncompressed RLE list), "bbox" [x, y, w, h]
    (pixels), "area"}``. Instances with fewer than ``min_area`` pixels are left out.
    """
    h, w = index.shape
    n = h * w
    flat = np.ascontiguousarray(index.T).ravel()  # COCO RLE is column-major
    if n == 0:
        return []
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    starts = np.concatenate(([0], change))
    ends = np.concatenate((change, [n]))
    vals = flat[starts]
    keep = vals != 0
    starts, ends, vals = starts[keep], ends[keep], vals[keep]
    if vals.size == 0:
        return []
    order = np.argsort(vals, kind="stable")  # runs stay in raster order within a value
    starts, ends, vals = starts[order], ends[order], vals[order]
    first = np.concatenate(([0], np.flatnonzero(vals[1:] != vals[:-1]) + 1))
    lengths = ends - starts
    areas = np.add.reduceat(lengths, first)
    # bbox: a run can wrap from the bottom of one column to the top of the next
    c0, c1 = starts // h, (ends - 1) // h
    r0, r1 = starts % h, (ends - 1) % h
    wraps = c1 > c0
    y_min = np.where(wraps, 0, r0)
    y_max = np.where(wraps, h - 1, r1)
    x_min = np.minimum.reduceat(c0, first)
    x_max = np.maximum.reduceat(c1, first)
    ymin = np.minimum.reduceat(y_min, first)
    ymax = np.maximum.reduceat(y_max, first)
    # uncompressed RLE counts: [zeros, ones, zeros, ones, ..., trailing zeros]
    bounds = np.empty(2 * len(starts), np.int64)
    bounds[0::2] = starts
    bounds[1::2] = ends
    out = []
    last = np.concatenate((first[1:], [len(starts)]))
    for k, (a, b) in enumerate(zip(first, last)):
        if areas[k] < min_area:
            continue
        seg = bounds[2 * a : 2 * b]
        counts = np.diff(np.concatenate(([0], seg, [n])))
        if counts[-1] == 0:  # pycocotools' canonical form has no trailing empty run
            counts = counts[:-1]
        out.append({
            "pass_index": int(vals[a]),
            "counts": counts.tolist(),
            "bbox": [int(x_min[k]), int(ymin[k]), int(x_max[k] - x_min[k] + 1),
                     int(ymax[k] - ymin[k] + 1)],
            "area": int(areas[k]),
        })
    return out


def compress_counts(counts: list[int], h: int, w: int) -> str:
    """Uncompressed RLE counts -> COCO compressed RLE string (pycocotools)."""
    rle = mask_utils.frPyObjects({"counts": counts, "size": [h, w]}, h, w)
    return rle["counts"].decode("ascii")


def process_image(img: RawImage, mapping: dict[int, dict], min_area: int) -> dict:
    """Decode one image's index EXR and return its instances (compressed RLE)."""
    try:
        index = read_index(img.exr)
    except ExrError as e:
        raise DatasetBuildError(str(e)) from None
    h, w = index.shape
    pw, ph = png_size(img.png)
    if (pw, ph) != (w, h):
        raise DatasetBuildError(
            f"{img.exr}: EXR is {w}x{h} but {img.png} is {pw}x{ph}; both must come from the "
            "same render (re-render the image)"
        )
    instances = encode_instances(index, min_area=0)
    for inst in instances:
        if inst["pass_index"] not in mapping:
            raise DatasetBuildError(
                f"{img.exr}: pass index {inst['pass_index']} is not in "
                f"{img.raw_dir / 'scene.json'}; the mapping must list every annotated object "
                "(re-render the layout, or add the index with its category)"
            )
    instances = [i for i in instances if i["area"] >= min_area]
    for inst in instances:
        inst["counts"] = compress_counts(inst.pop("counts"), h, w)
    return {"stem": img.stem, "width": w, "height": h, "instances": instances}


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group: the parent alone stops the pool (and reports
    # it once), instead of every worker printing its own KeyboardInterrupt traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def check_options(min_area: int, workers: int | None) -> None:
    """``--min-area`` (pixels) >= 0 and ``--workers`` (processes) >= 1 or None (all cores)."""
    if min_area < 0:
        raise DatasetBuildError(f"--min-area {min_area}: give 0 (keep every instance) or more "
                                "pixels")
    if workers is not None and workers < 1:
        raise DatasetBuildError(f"--workers {workers}: give 1 or more processes, or leave it "
                                "out (all cores)")


def _worker(job):
    img, mapping, min_area = job
    return process_image(img, mapping, min_area)


# ---------------------------------------------------------------------------- splits


_SPLIT_HELP = (
    "give train,val,test as three whole numbers, the image counts (7500,1000,1500), or as "
    "three numbers with a decimal point, fractions that add up to 1 (0.75,0.10,0.15)"
)


@dataclass(frozen=True)
class Split:
    """Train, val and test images as counts (``fractions`` False) or as fractions of 1."""

    values: tuple[int, int, int] | tuple[float, float, float]
    fractions: bool

    def __str__(self) -> str:
        return ",".join(map(str, self.values))


def _split_value(v) -> int | float:
    """One split value: an integer (count) or a float (fraction); a string by its spelling."""
    if isinstance(v, str):
        t = v.strip()
        if re.fullmatch(r"[0-9]+", t):
            return int(t)
        if re.fullmatch(r"[0-9]*\.[0-9]*", t) and t != ".":
            return float(t)
        raise ValueError(v)
    if isinstance(v, numbers.Integral) and not isinstance(v, bool):
        return int(v)
    if isinstance(v, numbers.Real) and not isinstance(v, bool):
        return float(v)
    raise ValueError(v)


def parse_split(spec: str | Sequence[int | float] | Split) -> Split:
    """``--split``: whole numbers are image counts, numbers with a decimal point fractions.

    ``"7500,1000,1500"`` and ``"1,0,0"`` are counts, ``"0.75,0.1,0.15"`` and ``"1.0,0.0,0.0"``
    fractions, which must add up to 1. Anything else (a mix of both, a sign, an exponent,
    ``nan``, not three values) is an error. In a sequence, ints are counts and floats
    fractions.
    """
    if isinstance(spec, Split):
        return spec
    parts = spec.split(",") if isinstance(spec, str) else list(spec)
    text = spec if isinstance(spec, str) else ",".join(map(str, parts))
    where = f"--split {text!r}"
    if len(parts) != 3:
        raise DatasetBuildError(f"{where}: expected three values train,val,test; {_SPLIT_HELP}")
    try:
        vals = [_split_value(v) for v in parts]
    except ValueError as e:
        raise DatasetBuildError(f"{where}: {e.args[0]!r} is not a count or a fraction; "
                                f"{_SPLIT_HELP}") from None
    kinds = {type(v) for v in vals}
    if len(kinds) > 1:
        raise DatasetBuildError(f"{where} mixes counts and fractions; {_SPLIT_HELP}")
    if kinds == {int}:
        if sum(vals) == 0:
            raise DatasetBuildError(f"{where}: asks for no image at all; {_SPLIT_HELP}")
        return Split(tuple(vals), fractions=False)  # type: ignore[arg-type]
    if any(not math.isfinite(v) or v < 0 for v in vals):
        raise DatasetBuildError(f"{where}: fractions must be finite and >= 0; {_SPLIT_HELP}")
    total = sum(vals)
    if abs(total - 1) > 1e-6:
        raise DatasetBuildError(f"{where}: fractions add up to {total:g}, not 1; {_SPLIT_HELP}")
    return Split(tuple(vals), fractions=True)  # type: ignore[arg-type]


def split_counts(split: str | Sequence[int | float] | Split, n: int) -> tuple[int, int, int]:
    """Image counts per split for ``n`` images.

    Fractions: each split gets ``floor(fraction * n)`` images and the images left over go,
    one each, to the largest remainders (ties: train, val, test), so the counts add up to
    ``n`` and a zero fraction gets no image.
    """
    split = parse_split(split)
    if not split.fractions:
        counts = tuple(int(v) for v in split.values)
        if sum(counts) > n:
            raise DatasetBuildError(
                f"--split {split} asks for {sum(counts)} images but the raw data has {n}; "
                "lower the counts or render more images"
            )
        return counts  # type: ignore[return-value]
    total = sum(split.values)  # 1 up to rounding of the decimal fractions
    exact = [f * n / total for f in split.values]
    counts = [int(math.floor(x)) for x in exact]
    by_remainder = sorted(range(3), key=lambda k: (-(exact[k] - counts[k]), k))
    for k in by_remainder[: max(n - sum(counts), 0)]:
        counts[k] += 1
    return tuple(counts)  # type: ignore[return-value]


SPLIT_BY = ("image", "layout")


def assign_splits(stems: Sequence[str], split: str | Sequence[int | float] | Split, seed: int,
                  groups: Sequence[object] | None = None) -> dict[str, str]:
    """stem -> split name; disjoint, deterministic for ``seed``; unassigned images left out.

    ``groups`` (one key per stem, e.g. its layout) keeps each group's images in one split:
    the groups are shuffled and laid end to end, and a group goes to the split in whose image
    range its midpoint falls, so each split gets the whole groups nearest its count.
    """
    counts = split_counts(split, len(stems))
    # One image per group is the by-image split: the same permutation, the same assignment.
    members: dict[object, list[int]] = {}
    for k, g in enumerate(range(len(stems)) if groups is None else groups):
        members.setdefault(g, []).append(k)
    keys = list(members)
    ends = np.cumsum(counts)
    out: dict[str, str] = {}
    pos = 0
    for i in np.random.default_rng(seed).permutation(len(keys)):
        group = members[keys[i]]
        k = int(np.searchsorted(ends, pos + len(group) / 2, side="right"))
        pos += len(group)
        if k < len(SPLITS):
            for j in group:
                out[stems[j]] = SPLITS[k]
    return out


def layout_split(images: Sequence[RawImage], split: Split, seed: int) -> dict[str, str]:
    """``assign_splits`` by layout: every raw folder (one ``scene.json``) is one layout.

    Raises DatasetBuildError when a split asked for images receives no whole layout.
    """
    split_of = assign_splits([i.stem for i in images], split, seed,
                             groups=[i.raw_dir for i in images])
    got = {s: sum(v == s for v in split_of.values()) for s in SPLITS}
    asked = split_counts(split, len(images))
    empty = [s for s, c in zip(SPLITS, asked) if c and not got[s]]
    if empty:
        n_layouts = len({i.raw_dir for i in images})
        raise DatasetBuildError(
            f"--split {split} --split-by layout: split(s) {', '.join(empty)} get no whole layout "
            f"of the {n_layouts} raw folders ({len(images)} images); render more layouts or "
            "ask for at least half a layout's images per split")
    return split_of


# ---------------------------------------------------------------------------- cache


def input_digest(raw_dir: Path, table_path: Path) -> str:
    """sha256 of a raw folder's ``scene.json`` and of the class table file.

    Part of every cache key: a per-image result was checked against the mapping of that
    moment (every pass index must be mapped), so an edited mapping or table re-checks it.
    """
    h = hashlib.sha256()
    for path in (raw_dir / "scene.json", table_path):
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


class _Cache:
    """Per-image results of an earlier (possibly interrupted) build.

    Keyed by the EXR's and PNG's path, size and mtime and by ``input_digest`` of the image's
    raw folder.
    """

    def __init__(self, out: Path, min_area: int):
        self.path = out / CACHE_DIR / f"images_minarea{min_area}.jsonl"
        self.entries: dict[str, dict] = {}
        if self.path.is_file():
            with self.path.open() as f:
                for line in f:
                    try:
                        rec = json.loads(line)
                    except json.JSONDecodeError:
                        continue  # a line cut off by an interruption
                    if rec.get("v") == CACHE_VERSION:
                        self.entries[rec["key"]] = rec["result"]
        self._f: io.TextIOBase | None = None

    @staticmethod
    def key(img: RawImage, digest: str) -> str:
        s, p = img.exr.stat(), img.png.stat()
        return (f"{img.exr.resolve()}|{s.st_size}|{s.st_mtime_ns}|{p.st_size}|{p.st_mtime_ns}"
                f"|{digest}")

    def get(self, img: RawImage, digest: str) -> dict | None:
        return self.entries.get(self.key(img, digest))

    def put(self, img: RawImage, digest: str, result: dict) -> None:
        if self._f is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = self.path.open("a")
        rec = {"v": CACHE_VERSION, "key": self.key(img, digest), "result": result}
        try:
            self._f.write(json.dumps(rec) + "\n")
            self._f.flush()
        except OSError as e:
            e.filename = e.filename or str(self.path)  # a full disk: name the file
            raise

    def close(self) -> None:
        if self._f is None:
            return
        f, self._f = self._f, None
        try:
            f.close()  # closes the file even when its last flush fails (a full disk)
        except OSError as e:
            e.filename = e.filename or str(self.path)
            raise
        finally:
            # A cache file the full disk left empty holds nothing to resume from.
            if self.path.is_file() and self.path.stat().st_size == 0:
                self.path.unlink()


# ---------------------------------------------------------------------------- build


def build_coco(
    src: str | os.PathLike | Sequence[str | os.PathLike],
    out: str | os.PathLike,
    split: str | Sequence[int | float] | Split = (0.75, 0.1, 0.15),
    seed: int = 0,
    min_area: int = DEFAULT_MIN_AREA,
    workers: int | None = None,
    groupings: Sequence[str] | None = None,
    progress: bool = True,
    split_by: str = "image",
    license_name: str = DEFAULT_LICENSE,
    license_url: str = "",
    contributor: str = "",
    url: str = "",
) -> dict:
    """Build ``out/annotations/<grouping>_<split>.json`` and ``out/stats.csv``.

    ``split``: train, val, test as image counts or fractions (see ``parse_split``).
    ``min_area`` in pixels. ``groupings``: Table 1's groupings (default: all), and/or
    ``"object"``, the class-agnostic one (every object, distractors included, is one class).
    ``workers``: processes (default: all cores). Nothing is written if any input is bad;
    per-image results are cached in ``out/.build_cache`` so an interrupted build resumes.
    ``split_by``: "image" (any image in any split, as the paper's) or "layout" (a layout's
    images stay in one split: the held-out images show layouts no training image shows).
    ``license_name``, ``license_url``: the one entry of ``licenses`` (every image's
    ``license``); ``contributor``, ``url``: COCO's ``info`` fields (may be empty).
    Returns a summary dict (paths, the image root and counts).
    """
    out = Path(out)
    table = load_class_table()
    names = list(groupings) if groupings else list(table.names)
    for g in names:
        try:
            if g != OBJECT:
                table.grouping(g)
        except ClassTableError as e:
            raise DatasetBuildError(str(e)) from None
    split_vals = parse_split(split)
    if split_by not in SPLIT_BY:
        raise DatasetBuildError(f"--split-by {split_by!r}: choose one of {', '.join(SPLIT_BY)}")
    check_options(min_area, workers)
    check_folder(out, "annotations", CACHE_DIR)
    raw_dirs = find_raw_dirs(src)
    mappings = {raw: load_scene_mapping(raw) for raw in raw_dirs}
    digests = {raw: input_digest(raw, table.path) for raw in raw_dirs}
    images = list_images(raw_dirs)
    if not images:
        raise DatasetBuildError(f"no images found under {', '.join(map(str, raw_dirs))}")
    if split_by == "layout":
        split_of = layout_split(images, split_vals, seed)
    else:
        split_of = assign_splits([i.stem for i in images], split_vals, seed)

    cache = _Cache(out, min_area)
    results: dict[str, dict] = {}
    todo = []
    for img in images:
        hit = cache.get(img, digests[img.raw_dir])
        if hit is not None:
            results[img.stem] = hit
        else:
            todo.append(img)
    workers = workers or os.cpu_count() or 1
    bar = _progress(len(images), len(results), progress)
    try:
        jobs = [(img, mappings[img.raw_dir], min_area) for img in todo]
        if workers > 1 and len(jobs) > 1:
            with get_context("fork").Pool(workers, initializer=_ignore_sigint) as pool:
                for img, res in zip(todo, pool.imap(_worker, jobs, chunksize=4)):
                    cache.put(img, digests[img.raw_dir], res)
                    results[img.stem] = res
                    bar.update(1)
        else:
            for img, job in zip(todo, jobs):
                res = _worker(job)
                cache.put(img, digests[img.raw_dir], res)
                results[img.stem] = res
                bar.update(1)
    finally:
        bar.close()  # first: an error message must not share the progress bar's line
        cache.close()

    meta = {"root": image_root_of(src), "license": {"id": 1, "name": license_name,
                                                     "url": license_url},
            "contributor": contributor, "url": url}
    summary = _write_outputs(out, images, results, mappings, split_of, names, meta)
    logger.debug("wrote %s", ", ".join(summary["files"]))
    return summary


def _progress(total: int, done: int, enabled: bool):
    return tqdm(total=total, initial=done, desc="EXR -> COCO", unit="img", disable=not enabled,
                dynamic_ncols=True)


def _categories(table, grouping: str):
    """COCO categories of ``grouping`` and the 0-based class id of an individual category
    (None: no annotation in this grouping).

    ``OBJECT`` is the class-agnostic grouping: every object, distractors included, is class 0.
    Distractors have no class in the table's groupings.
    """
    if grouping == OBJECT:
        return [{"id": 1, "name": OBJECT, "supercategory": OBJECT}], lambda cat: 0
    g = table.grouping(grouping)
    to_safety = table.to_safety(grouping) if "safety" in table.names else {}
    categories = [{"id": i + 1, "name": c, "supercategory": to_safety.get(c) or "background"}
                  for i, c in enumerate(g.classes)]
    return categories, lambda cat: None if cat == DISTRACTOR else g.contiguous_id(cat)


def image_root_of(src: str | os.PathLike | Sequence[str | os.PathLike]) -> Path:
    """The image root of a build: the folder holding every ``src`` (resolved)."""
    srcs = [src] if isinstance(src, (str, os.PathLike)) else list(src)
    return Path(os.path.commonpath([Path(s).resolve() for s in srcs]))


def _rel(path: Path, root: Path) -> str:
    return Path(os.path.relpath(path.resolve(), root)).as_posix()


def build_date() -> time.struct_time:
    """UTC time of the build; ``$SOURCE_DATE_EPOCH`` (reproducible builds) where set."""
    return time.gmtime(int(os.environ.get("SOURCE_DATE_EPOCH") or time.time()))


def _info(grouping: str, split: str, ann_dir: Path, meta: dict) -> dict:
    """COCO's ``info`` (year, version, description, contributor, url, date_created) plus our
    grouping, split and image_root (relative to ``ann_dir``, the json's folder)."""
    date = build_date()
    return {"description": f"riskmap dataset, grouping {grouping}, split {split}",
            "version": FORMAT_VERSION, "year": date.tm_year,
            "contributor": meta["contributor"], "url": meta["url"],
            "date_created": time.strftime("%Y-%m-%d", date),
            "grouping": grouping, "split": split,
            "image_root": Path(os.path.relpath(meta["root"], ann_dir.resolve())).as_posix()}


def _write_outputs(out, images, results, mappings, split_of, names, meta) -> dict:
    table = load_class_table()
    ann_dir = out / "annotations"
    root = meta["root"]
    image_entries = {}
    for k, img in enumerate(images, start=1):
        res = results[img.stem]
        entry = {
            "id": k,
            "file_name": _rel(img.png, root),
            "width": res["width"],
            "height": res["height"],
            "license": meta["license"]["id"],
        }
        if img.depth is not None:
            entry["depth_file"] = _rel(img.depth, root)
        if img.camera is not None:
            entry["camera_file"] = _rel(img.camera, root)
        image_entries[img.stem] = entry

    files = []
    payloads: dict[Path, dict] = {}
    for g in names:
        categories, class_id = _categories(table, g)
        for s in SPLITS:
            imgs, anns = [], []
            for img in images:
                if split_of.get(img.stem) != s:
                    continue
                entry = image_entries[img.stem]
                imgs.append(entry)
                mapping = mappings[img.raw_dir]
                res = results[img.stem]
                for inst in res["instances"]:
                    cat = mapping[inst["pass_index"]]["category"]
                    cid = class_id(cat)
                    if cid is None:
                        continue
                    anns.append({
                        "id": len(anns) + 1,
                        "image_id": entry["id"],
                        "category_id": cid + 1,
                        "segmentation": {"size": [res["height"], res["width"]],
                                         "counts": inst["counts"]},
                        "area": inst["area"],
                        "bbox": inst["bbox"],
                        "iscrowd": 0,
                        "pass_index": inst["pass_index"],
                        "individual": cat,
                    })
            # "info" first: coco_image_root reads it without parsing the annotations.
            payloads[ann_dir / f"{g}_{s}.json"] = {
                "info": _info(g, s, ann_dir, meta),
                "licenses": [meta["license"]],
                "images": imgs,
                "annotations": anns,
                "categories": categories,
            }
    # Every file is written into a staging folder first and renamed into place only once all
    # are complete: a build stopped by a full disk or a kill leaves no mix of old and new files.
    staging = out / f".staging{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    try:
        for path, payload in payloads.items():
            write_json(staging / path.name, payload)
        _write_stats(staging / "stats.csv", table, images, results, mappings, split_of)
        ann_dir.mkdir(parents=True, exist_ok=True)
        for path in [*payloads, out / "stats.csv"]:
            os.replace(staging / path.name, path)
            files.append(str(path))
        fsync_dir(ann_dir)
        fsync_dir(out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    n_split = {s: sum(1 for v in split_of.values() if v == s) for s in SPLITS}
    return {"files": files, "images": n_split, "groupings": names, "out": str(out),
            "image_root": str(root)}


def _write_stats(stats_path: Path, table, images, results, mappings, split_of) -> None:
    """stats.csv: instances per individual class and split (distractors in a last row)."""
    counts = {c: {s: 0 for s in SPLITS} for c in (*table.individual_classes, DISTRACTOR)}
    for img in images:
        s = split_of.get(img.stem)
        if s is None:
            continue
        mapping = mappings[img.raw_dir]
        for inst in results[img.stem]["instances"]:
            counts[mapping[inst["pass_index"]]["category"]][s] += 1
    with atomic_path(stats_path) as tmp, tmp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["class", *SPLITS, "total"])
        for c in table.individual_classes:
            row = [counts[c][s] for s in SPLITS]
            w.writerow([c, *row, sum(row)])
        row = [counts[DISTRACTOR][s] for s in SPLITS]
        if sum(row):
            w.writerow([DISTRACTOR, *row, sum(row)])


# ---------------------------------------------------------------------------- reading


_LEGACY_TOLD: set[Path] = set()  # legacy jsons this process has warned about


class AnnotationFileError(ValueError):
    """A COCO annotation file that cannot be read as the builder writes it; the message
    names the file and the fix."""


_REBUILD = "rebuild the dataset (tools/build_coco.py)"


def _annotation_error(path: Path, what: str) -> AnnotationFileError:
    return AnnotationFileError(f"annotation file {path}: {what}; {_REBUILD}")


def read_annotation_file(json_file: str | os.PathLike) -> dict:
    """The document of a COCO annotation file, checked as far as its readers rely on it: a
    JSON object with the lists ``images`` (each with an integer ``id``, a ``file_name``,
    ``height`` and ``width``), ``annotations`` (integer ``image_id`` and ``category_id``, a
    ``bbox`` of 4 finite numbers) and ``categories`` (integer ``id``, ``name``);
    :class:`AnnotationFileError` naming the file and the first fault otherwise."""
    path = Path(json_file)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as e:  # ValueError: JSONDecodeError and UnicodeDecodeError
        raise _annotation_error(path, f"not readable JSON ({' '.join(str(e).split())})"
                                ) from None
    if not isinstance(doc, dict):
        raise _annotation_error(path, f"expected a JSON object, got {type(doc).__name__}")
    for key in ("images", "annotations", "categories"):
        if not isinstance(doc.get(key), list):
            raise _annotation_error(path, f"no list {key!r}")
    fields = {"images": {"id": int, "file_name": str, "height": int, "width": int},
              "annotations": {"image_id": int, "category_id": int, "bbox": list},
              "categories": {"id": int, "name": str}}
    for key, want in fields.items():
        for i, item in enumerate(doc[key]):
            bad = [f for f, t in want.items() if not isinstance(item, dict)
                   or not isinstance(item.get(f), t) or isinstance(item.get(f), bool)]
            if bad:
                raise _annotation_error(path, f"{key}[{i}].{bad[0]} is missing or not "
                                        f"{want[bad[0]].__name__}")
    images = {img["id"] for img in doc["images"]}
    categories = {c["id"] for c in doc["categories"]}
    for i, a in enumerate(doc["annotations"]):
        if a["image_id"] not in images or a["category_id"] not in categories:
            raise _annotation_error(path, f"annotations[{i}] names image {a['image_id']} and "
                                    f"category {a['category_id']}, not both in the file")
        box = a["bbox"]
        if len(box) != 4 or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                    and math.isfinite(v) for v in box):
            raise _annotation_error(path, f"annotations[{i}].bbox must be 4 finite numbers, "
                                    f"got {json.dumps(box)[:60]}")
    return doc


def read_info(json_file: str | os.PathLike) -> dict:
    """The ``info`` object of a COCO json: from its first bytes where it comes first (as the
    builder writes it), else from the whole file; {} without one. AnnotationFileError for a
    file that cannot be read."""
    path = Path(json_file)
    try:
        with open(path, "rb") as f:
            head = f.read(_INFO_HEAD_BYTES).decode("utf-8", errors="replace")
    except OSError as e:
        raise _annotation_error(path, f"unreadable ({e.strerror or e})") from None
    m = re.match(r'\s*\{\s*"info"\s*:\s*', head)
    if m:
        try:
            info, _ = json.JSONDecoder().raw_decode(head, m.end())
            return info if isinstance(info, dict) else {}
        except json.JSONDecodeError:
            pass  # longer than the head read
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise _annotation_error(path, f"not readable JSON ({' '.join(str(e).split())})"
                                ) from None
    info = doc.get("info") if isinstance(doc, dict) else None
    return info if isinstance(info, dict) else {}


def coco_image_root(json_file: str | os.PathLike) -> Path:
    """The folder that a built json's ``file_name``s are relative to (resolved).

    ``info.image_root`` against the json's folder; a json without it (format 1, an older
    build) has paths relative to its dataset folder (the json's folder's parent): that is
    returned, with a warning (once per file and process) saying how to rebuild.
    """
    path = Path(json_file).resolve()
    root = read_info(path).get("image_root")
    if isinstance(root, str) and root:
        return (path.parent / root).resolve()
    dataset = path.parent.parent
    if path not in _LEGACY_TOLD:
        _LEGACY_TOLD.add(path)
        logger.warning(
            "%s: built by an older tools/build_coco.py (file_name relative to %s, no "
            "info.image_root); still read, but COCO viewers need an image root: rebuild with "
            "tools/build_coco.py --src <raw folders> --out %s", path, dataset, dataset)
    return dataset
