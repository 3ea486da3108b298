#!/usr/bin/env python
"""Train the in-domain base weights the CPU configs fine-tune from (``make base-weights``).

Renders the built-in scene with seeds disjoint from the demo's and the tests', builds
class-agnostic ("object") annotations, trains the CPU preset's Mask R-CNN from random
weights, evaluates it on its held-out renders and writes the weights plus a model card.
Every step resumes: a rerun skips finished renders and continues the training.

Examples:
    python tools/pretrain_base.py --work runs/base_weights --out weights/base_object_r18.pth \
        --images 640 --iterations 4000
    python tools/pretrain_base.py --objects distractors --iterations 4000
"""

import argparse
import sys
from pathlib import Path

from riskmap.utils.cli import run_guarded, watch_output  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.config import ConfigError  # noqa: E402
from riskmap.experiments.base_weights import (  # noqa: E402
    OBJECT_SOURCES,
    BaseSettings,
    pretrain_base,
)
from riskmap.render import RenderError  # noqa: E402


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--resolution {text!r}: expected WIDTHxHEIGHT") from None
    return w, h


def main(argv=None) -> int:
    d = BaseSettings()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--objects", choices=OBJECT_SOURCES, default=d.objects,
                   help="what the renders hold: the class table's objects, or procedural "
                        "distractors of no class (default %(default)s)")
    p.add_argument("--work", type=Path, default=None,
                   help="renders, annotations, checkpoints (default: runs/base_weights, or "
                        "runs/base_distractors)")
    p.add_argument("--out", type=Path, default=None,
                   help="weights file (.pth; .md/.json beside; default: weights/"
                        "base_object_r18.pth, or weights/base_distractor_r18.pth)")
    p.add_argument("--images", type=int, default=d.images, help="renders to make")
    p.add_argument("--resolution", type=_size, default=d.resolution, help="WIDTHxHEIGHT")
    p.add_argument("--samples", type=int, default=d.samples, help="Cycles samples per pixel")
    p.add_argument("--images-per-layout", type=int, default=d.images_per_layout)
    p.add_argument("--seed", type=int, default=None,
                   help="render seed (default 1000, or 2000 for distractors; keep it apart "
                        "from the demo's 0 and the tests')")
    p.add_argument("--test-images", type=int, default=d.test_images, help="held-out renders")
    p.add_argument("--min-area", type=int, default=d.min_area,
                   help="drop instances under this many pixels (render resolution)")
    p.add_argument("--iterations", type=int, default=d.iterations)
    p.add_argument("--ims-per-batch", type=int, default=d.ims_per_batch)
    p.add_argument("--lr", type=float, default=d.base_lr, help="SGD base learning rate")
    p.add_argument("--warmup", type=int, default=d.warmup_iters, help="warm-up iterations")
    p.add_argument("--threads", type=int, default=d.threads, help="torch threads")
    p.add_argument("opts", nargs=argparse.REMAINDER, help="KEY VALUE config overrides")
    a = p.parse_args(argv)
    words = argv if argv is not None else sys.argv[1:]
    command = " ".join(["python tools/pretrain_base.py", *words])
    try:
        s = BaseSettings(objects=a.objects, work=a.work, out=a.out, images=a.images,
                         resolution=a.resolution,
                         samples=a.samples, images_per_layout=a.images_per_layout, seed=a.seed,
                         test_images=a.test_images, min_area=a.min_area,
                         iterations=a.iterations, ims_per_batch=a.ims_per_batch,
                         base_lr=a.lr, warmup_iters=a.warmup, threads=a.threads,
                         opts=tuple(a.opts))
        watch_output(s.work)  # a failed first run leaves no empty folders
        record = pretrain_base(s, command=command)
    except (ConfigError, ValueError, RenderError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    m = record["metrics"]
    print(f"base weights: {s.out} ({record['bytes'] / 1e6:.1f} MB), held-out box AP50 "
          f"{m['bbox_AP50']:.1f}, mask AP50 {m['segm_AP50']:.1f}; model card "
          f"{s.out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main, resumable=True))
