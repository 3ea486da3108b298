#!/usr/bin/env python
"""The whole pipeline at CPU scale (`make demo`): render, build, six-run sweep, table,
gallery, costmap. Outputs go to runs/demo/; a rerun skips finished phases and runs.

Example:
    python tools/demo.py                      # the default (about 12 minutes on 2 cores)
    python tools/demo.py --images 24 --out runs/demo-small
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from riskmap.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.demo import DemoSettings, run_demo  # noqa: E402


def main(argv=None) -> int:
    d = DemoSettings()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", type=Path, default=d.out, help=f"demo folder (default {d.out})")
    p.add_argument("--images", type=int, default=d.images, help="renders in the dataset")
    p.add_argument("--width", type=int, default=d.width, help="render width in pixels")
    p.add_argument("--height", type=int, default=d.height, help="render height in pixels")
    p.add_argument("--samples", type=int, default=d.samples, help="Cycles samples per pixel")
    p.add_argument("--split", default=d.split,
                   help="train,val,test: image counts (whole numbers) or fractions adding up "
                   "to 1 (with a decimal point)")
    p.add_argument("--seed", type=int, default=d.seed, help="seed of the scene layouts and split")
    p.add_argument("--gallery-images", type=int, default=d.gallery_images,
                   help="held-out renders in the gallery")
    p.add_argument("--cpus-per-run", type=int, default=d.cpus_per_run,
                   help=f"torch threads per run; runs at a time = cores // this "
                   f"(default {d.cpus_per_run})")
    p.add_argument("--readme-png", type=Path, default=d.readme_png, metavar="PNG",
                   help="also write a small palette copy of the gallery here (maintainers "
                   "refreshing the README: docs/demo_gallery.png); default: none")
    p.add_argument("opts", nargs=argparse.REMAINDER, metavar="KEY VALUE",
                   help="config overrides for every run, e.g. RISKMAP.ALL_EPOCHS 2")
    a = p.parse_args(argv)
    if len(a.opts) % 2:
        p.error(f"config overrides must be KEY VALUE pairs; got {a.opts}")
    s = DemoSettings(out=a.out, images=a.images, width=a.width, height=a.height, samples=a.samples,
                     split=a.split,
                     seed=a.seed, gallery_images=a.gallery_images, sweep_opts=a.opts,
                     cpus_per_run=a.cpus_per_run, readme_png=a.readme_png)
    summary = run_demo(s)
    return 1 if summary["unfinished_runs"] else 0


if __name__ == "__main__":
    sys.exit(main())
