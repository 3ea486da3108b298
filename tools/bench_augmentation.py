#!/usr/bin/env python
"""Throughput of the training data mapper in one process (= one data-loader worker).

    python tools/bench_augmentation.py [--images 8] [--samples 60] [--instances 70]
        [--config-file configs/safety_aug.yaml] [--workdir DIR]

Writes a synthetic 1280x720 dataset with about ``--instances`` objects drawn per image
(later ones occlude earlier ones: 70 drawn leave about 28 visible instances, the ~30 of the
target; unless ``--workdir`` already holds one), then times, on the same images in the same run,
detectron2's DatasetMapper (no augmentation), riskmap's mapper without and with the
imgaug augmentation. PNG decoding and mask decoding are included. Prints samples/s and
the ratio of the augmented mapper against the un-augmented ones; target: >= 20 samples/s.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from riskmap.utils.cli import fail, number_problem, repo_path, run_guarded  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

TARGET = 20.0


def _dataset(workdir: Path, images: int, instances: int, width: int, height: int) -> list:
    from detectron2.data.datasets import load_coco_json

    from riskmap.data.coco_builder import build_coco, coco_image_root
    from riskmap.data.synthetic import write_raw_dataset

    ann = workdir / "dataset" / "annotations" / "safety_train.json"
    if not ann.is_file():
        print(f"writing {images} synthetic {width}x{height} images to {workdir} ...")
        write_raw_dataset(workdir / "raw", images, width=width, height=height, seed=0,
                          instances_per_image=(instances - 3, instances + 3), with_depth=False)
        build_coco(workdir / "raw", workdir / "dataset", split=(images, 0, 0), seed=0,
                   workers=1, groupings=["safety"], progress=False)
    return load_coco_json(str(ann), str(coco_image_root(ann)), "bench_safety_train")


def _time(mapper, dicts, samples: int) -> tuple[float, float]:
    mapper(dicts[0])  # warm-up (imports, caches)
    n_inst = 0
    t0 = time.perf_counter()
    for i in range(samples):
        out = mapper(dicts[i % len(dicts)])
        n_inst += len(out["instances"])
    dt = time.perf_counter() - t0
    return samples / dt, n_inst / samples


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config-file", default="configs/safety_aug.yaml",
                   help="a run's config (relative: to this folder, else to the repository)")
    p.add_argument("--images", type=int, default=8)
    p.add_argument("--samples", type=int, default=60)
    p.add_argument("--instances", type=int, default=70,
                   help="objects drawn per image (about 40 %% end up hidden)")
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=720)
    p.add_argument("--workdir", default=None, help="keep/reuse the synthetic data here")
    args = p.parse_args(argv)
    for option, value, least in (("--images", args.images, 1), ("--samples", args.samples, 1),
                                 ("--instances", args.instances, 1), ("--width", args.width, 32),
                                 ("--height", args.height, 32)):
        bad = number_problem(option, value, low=least)
        if bad:
            return fail(bad)

    import torch
    from detectron2.data import DatasetMapper

    from riskmap.config import ConfigError, load_config
    from riskmap.data.mapper import RiskmapDatasetMapper

    torch.set_num_threads(1)  # a data-loader worker is one process doing its own work
    torch.manual_seed(0)  # the mapper seeds imgaug from it: same draws in every run
    try:
        cfg = load_config(repo_path(args.config_file),
                          ["INPUT.MIN_SIZE_TRAIN", f"({args.height},)",
                           "INPUT.MAX_SIZE_TRAIN", str(args.width)])
    except ConfigError as e:
        return fail(str(e))
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(args.workdir or tmp)
        dicts = _dataset(workdir, args.images, args.instances, args.width, args.height)
        d2 = DatasetMapper(cfg, is_train=True)
        plain = RiskmapDatasetMapper(cfg, is_train=True, augment=False)
        aug = RiskmapDatasetMapper(cfg, is_train=True, augment=True)
        rates = {}
        for name, mapper in (("detectron2 DatasetMapper (no augmentation)", d2),
                             ("riskmap mapper, augmentation off", plain),
                             ("riskmap mapper, imgaug augmentation on", aug)):
            rate, inst = _time(mapper, dicts, args.samples)
            rates[name] = rate
            print(f"{name:45s} {rate:6.1f} samples/s  ({inst:.1f} instances/sample)")
    aug_rate = rates["riskmap mapper, imgaug augmentation on"]
    print(f"{args.width}x{args.height}, {args.samples} samples, one process")
    print(f"augmented / detectron2 mapper: {aug_rate / rates[next(iter(rates))]:.2f}x, "
          f"augmented / riskmap un-augmented: "
          f"{aug_rate / rates['riskmap mapper, augmentation off']:.2f}x")
    ok = aug_rate >= TARGET
    print(f"augmented throughput {aug_rate:.1f} samples/s: "
          f"{'meets' if ok else 'BELOW'} the target of {TARGET:g} samples/s")
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
