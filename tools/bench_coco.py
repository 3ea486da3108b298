#!/usr/bin/env python
"""Benchmark of the EXR -> COCO builder against a pycococreator-style polygon conversion.

Makes synthetic 1280x720 index EXRs with ~30 instances (real files), then measures in
one run: (1) the polygon path the paper used (per-instance binary mask -> skimage
contours -> polygons, bbox and area from the mask; one process, like pycococreator),
(2) bare EXR decode, (3) our builder's per-image work (decode + RLE + bbox), each on one
core, and (4) the whole build (JSON for all groupings included) and (5) bare decode
with all cores. Prints images/s and the ratios.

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

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from riskmap.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

import numpy as np  # noqa: E402

from riskmap.coco_builder import build_coco, list_images, load_scene_mapping, process_image  # noqa: E402,E501
from riskmap.exr import read_index  # noqa: E402
from riskmap.synthetic import write_raw_dataset  # noqa: E402


def polygon_annotations(index: np.ndarray) -> list[dict]:
    """pycococreator's path: one binary mask per instance, polygons from contours."""
    from pycocotools import mask as mask_utils
    from skimage import measure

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


def _decode(path):
    return read_index(path).shape


def timed(fn, items) -> float:
    t = time.perf_counter()
    for it in items:
        fn(it)
    return time.perf_counter() - t


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--images", type=int, default=40)
    p.add_argument("--polygon-images", type=int, default=8,
                   help="images for the (slow) polygon baseline")
    p.add_argument("--workers", type=int, default=os.cpu_count())
    args = p.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "raw"
        print(f"writing {args.images} synthetic 1280x720 EXRs with ~30 instances ...")
        write_raw_dataset(raw, args.images, 1280, 720, seed=0, instances_per_image=(26, 34),
                          with_depth=False)
        images = list_images([raw])
        mapping = load_scene_mapping(raw)
        n_inst = np.mean([len(np.unique(read_index(i.exr))) - 1 for i in images[:8]])
        print(f"instances per image (visible): {n_inst:.1f}")

        poly = timed(lambda i: polygon_annotations(read_index(i.exr)),
                     images[: args.polygon_images]) / args.polygon_images
        dec1 = timed(lambda i: read_index(i.exr), images) / len(images)
        ours1 = timed(lambda i: process_image(i, mapping, 10), images) / len(images)

        with get_context("fork").Pool(args.workers) as pool:
            t = time.perf_counter()
            list(pool.imap(_decode, [i.exr for i in images], chunksize=4))
            dec_all = (time.perf_counter() - t) / len(images)
        t = time.perf_counter()
        build_coco(raw, Path(tmp) / "ds", split="1.0,0,0", workers=args.workers,
                   progress=False)
        build_all = (time.perf_counter() - t) / len(images)

    print(f"\n{'path':52s} {'ms/img':>8s} {'img/s':>8s}")
    rows = [
        ("polygon baseline (pycococreator-style, 1 core)", poly),
        ("bare EXR decode, 1 core", dec1),
        ("builder per image (decode+RLE+bbox), 1 core", ours1),
        (f"bare EXR decode, {args.workers} workers", dec_all),
        (f"whole build (all groupings, JSON), {args.workers} workers", build_all),
    ]
    for name, s in rows:
        print(f"{name:52s} {s * 1e3:8.1f} {1 / s:8.1f}")
    print(f"\nspeed-up vs polygon path, 1 core:            {poly / ours1:6.1f}x  (target >= 25x)")
    print(f"speed-up vs polygon path, whole build:       {poly / build_all:6.1f}x")
    print(f"builder / bare decode, 1 core:               {ours1 / dec1:6.2f}x  (target <= 3x)")
    print(f"whole build / bare decode, {args.workers} workers:      "
          f"{build_all / dec_all:6.2f}x  (target <= 3x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
