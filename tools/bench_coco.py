#!/usr/bin/env python
"""Benchmark of the EXR -> COCO builder against two per-instance-mask baselines.

Makes synthetic index EXRs (1280x720 with ~30 instances by default; real files), then
measures in one run, every path on the same images after one untimed warm-up image (imports
done at start-up): (1) the polygon path the paper used (per-instance binary mask -> skimage
contours -> polygons, bbox and area from the mask's RLE; one process, like pycococreator),
(2) per-instance binary masks RLE-encoded by ``pycocotools.mask.encode`` (no polygons),
(3) bare EXR decode, (4) our builder's per-image work (decode + RLE of all instances in one
pass + bbox), each on one core, then (5) the whole build (JSON for all groupings included)
and (6) bare decode with all cores. Every path starts from the EXR file. Prints ms/image
(wall, and CPU time for the one-core paths: steadier on a shared machine), images/s and the
ratios.

Example:
    python tools/bench_coco.py --images 40
"""

import argparse
import os
import sys
import tempfile
import time
from multiprocessing import get_context
from pathlib import Path

from riskmap.utils.cli import run_guarded  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

import numpy as np  # noqa: E402
from pycocotools import mask as mask_utils  # noqa: E402
from skimage import measure  # noqa: E402

from riskmap.data.coco_builder import build_coco, list_images, load_scene_mapping, process_image  # noqa: E402,E501
from riskmap.data.exr import read_index  # noqa: E402
from riskmap.data.synthetic import write_raw_dataset  # noqa: E402


def polygon_annotations(index: np.ndarray) -> list[dict]:
    """pycococreator's path: one binary mask per instance, polygons from contours."""
    anns = []
    for value in np.unique(index):
        if value == 0:
            continue
        binary = (index == value).astype(np.uint8)
        padded = np.pad(binary, 1, mode="constant", constant_values=0)
        polygons = []
        for contour in measure.find_contours(padded, 0.5):
            contour = np.subtract(contour, 1)
            contour = measure.approximate_polygon(contour, 0)
            if len(contour) < 3:
                continue
            contour = np.flip(contour, axis=1)
            polygons.append(np.maximum(contour.ravel(), 0).tolist())
        rle = mask_utils.encode(np.asfortranarray(binary))
        anns.append({"segmentation": polygons, "area": int(mask_utils.area(rle)),
                     "bbox": mask_utils.toBbox(rle).tolist()})
    return anns


def mask_encode_annotations(index: np.ndarray) -> list[dict]:
    """One binary mask per instance, RLE by ``pycocotools.mask.encode``, area and bbox."""
    anns = []
    for value in np.unique(index):
        if value == 0:
            continue
        rle = mask_utils.encode(np.asfortranarray(index == value, dtype=np.uint8))
        anns.append({"segmentation": rle, "area": int(mask_utils.area(rle)),
                     "bbox": mask_utils.toBbox(rle).tolist()})
    return anns


def _decode(path):
    return read_index(path).shape


def timed(fn, items) -> tuple[float, float]:
    """(wall, CPU) seconds per item of ``fn`` over ``items``, after one untimed warm-up call."""
    fn(items[0])
    t, c = time.perf_counter(), time.process_time()
    for it in items:
        fn(it)
    return (time.perf_counter() - t) / len(items), (time.process_time() - c) / len(items)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--images", type=int, default=40, help="images, the same for every path")
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=720)
    p.add_argument("--workers", type=int, default=os.cpu_count())
    args = p.parse_args(argv)
    if args.images < 1 or args.workers < 1 or args.width < 16 or args.height < 16:
        p.error("--images and --workers must be >= 1, --width and --height >= 16")
    size = f"{args.width}x{args.height}"

    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "raw"
        print(f"writing {args.images} synthetic {size} EXRs with ~30 instances ...")
        write_raw_dataset(raw, args.images, args.width, args.height, seed=0,
                          instances_per_image=(26, 34), with_depth=False)
        images = list_images([raw])
        mapping = load_scene_mapping(raw)
        n_inst = np.mean([len(np.unique(read_index(i.exr))) - 1 for i in images])
        print(f"instances per image (visible): {n_inst:.1f}; every path on the same "
              f"{len(images)} images, one untimed warm-up image first")

        poly, poly_c = timed(lambda i: polygon_annotations(read_index(i.exr)), images)
        enc, enc_c = timed(lambda i: mask_encode_annotations(read_index(i.exr)), images)
        dec1, dec1_c = timed(lambda i: read_index(i.exr), images)
        ours1, ours1_c = timed(lambda i: process_image(i, mapping, 10), images)

        with get_context("fork").Pool(args.workers) as pool:
            list(pool.imap(_decode, [i.exr for i in images[: args.workers]]))  # warm up
            t = time.perf_counter()
            list(pool.imap(_decode, [i.exr for i in images], chunksize=4))
            dec_all = (time.perf_counter() - t) / len(images)
        t = time.perf_counter()
        build_coco(raw, Path(tmp) / "ds", split="1.0,0.0,0.0", workers=args.workers,
                   progress=False)
        build_all = (time.perf_counter() - t) / len(images)

    print(f"\n{'path (every one from the EXR file)':58s} {'ms/img':>8s} {'img/s':>8s} "
          f"{'CPU ms/img':>10s}")
    rows = [
        ("baseline: polygons (pycococreator-style), 1 core", poly, poly_c),
        ("baseline: pycocotools.mask.encode per instance, 1 core", enc, enc_c),
        ("bare EXR decode, 1 core", dec1, dec1_c),
        ("ours: builder per image (decode+RLE+bbox), 1 core", ours1, ours1_c),
        (f"bare EXR decode, {args.workers} workers", dec_all, None),
        (f"ours: whole build (all groupings, JSON), {args.workers} workers", build_all, None),
    ]
    for name, s, c in rows:
        cpu = f"{c * 1e3:10.1f}" if c is not None else f"{'-':>10s}"
        print(f"{name:58s} {s * 1e3:8.1f} {1 / s:8.1f} {cpu}")
    print("\nratios: wall (CPU time of this process)")
    for name, value in [
        ("ours vs polygon baseline, 1 core",
         f"{poly / ours1:6.1f}x faster ({poly_c / ours1_c:.1f}x) (target >= 25x)"),
        ("ours vs pycocotools.mask.encode baseline, 1 core",
         f"{enc / ours1:6.1f}x faster ({enc_c / ours1_c:.1f}x)"),
        ("ours vs polygon baseline, whole build", f"{poly / build_all:6.1f}x faster"),
        ("ours / bare decode, 1 core",
         f"{ours1 / dec1:6.2f}x ({ours1_c / dec1_c:.2f}x) (target <= 3x)"),
        (f"whole build / bare decode, {args.workers} workers",
         f"{build_all / dec_all:6.2f}x (target <= 3x)"),
    ]:
        print(f"{name + ':':50s} {value}")
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
