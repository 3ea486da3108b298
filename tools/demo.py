#!/usr/bin/env python
"""The whole pipeline at CPU scale (`make demo`): render, build, six-run sweep, table,
gallery, costmap. Outputs go to runs/demo/; a rerun skips finished phases and runs.
--preset cpu-long is the CPU-scale experiment (1056 renders, runs/cpu_long/; 1 h 14 min on 2
cores with native bf16).

Example:
    python tools/demo.py                      # the default (17-21 minutes on 2 cores)
    python tools/demo.py --preset cpu-long    # the CPU-scale experiment
    python tools/demo.py --images 24 --split 16,0,8 --out runs/demo-small
"""

import argparse
import dataclasses
import sys
from pathlib import Path

from riskmap.utils.cli import fail, run_guarded, watch_output  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.data.coco_builder import SPLIT_BY, DatasetBuildError  # noqa: E402
from riskmap.experiments.cluster import ClusterError  # noqa: E402
from riskmap.experiments.demo import DEMO_PRESETS, run_demo  # noqa: E402
from riskmap.experiments.demo_checks import check_demo_settings  # noqa: E402
from riskmap.render.settings import RenderError, parse_people, parse_scenarios  # noqa: E402


def main(argv=None) -> int:
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", choices=sorted(DEMO_PRESETS), default="cpu")
    d = DEMO_PRESETS[pre.parse_known_args(argv)[0].preset]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter,
                                parents=[pre])
    p.add_argument("--out", type=Path, default=d.out, help=f"demo folder (default {d.out})")
    p.add_argument("--images", type=int, default=d.images, help="renders in the dataset")
    p.add_argument("--width", type=int, default=d.width, help="render width in pixels")
    p.add_argument("--height", type=int, default=d.height, help="render height in pixels")
    p.add_argument("--samples", type=int, default=d.samples, help="Cycles samples per pixel")
    p.add_argument("--split", default=d.split,
                   help="train,val,test: image counts (whole numbers) or fractions adding up "
                   "to 1 (with a decimal point)")
    p.add_argument("--split-by", choices=SPLIT_BY, default=d.split_by,
                   help="keep each image or each layout in one split (default %(default)s)")
    p.add_argument("--seed", type=int, default=d.seed, help="seed of the scene layouts and split")
    p.add_argument("--people", default="{},{}".format(*d.people), metavar="MIN,MAX",
                   help="people per layout of the built-in scene (default {},{})".format(
                       *d.people))
    p.add_argument("--min-area", type=int, default=d.min_area,
                   help=f"drop instances under this many pixels (default {d.min_area})")
    p.add_argument("--gallery-images", type=int, default=d.gallery_images,
                   help="held-out renders in the gallery")
    p.add_argument("--cpus-per-run", type=int, default=d.cpus_per_run,
                   help=f"torch threads per run; runs at a time = cores // this "
                   f"(default {d.cpus_per_run})")
    p.add_argument("--readme-png", type=Path, default=d.readme_png, metavar="PNG",
                   help="also write a small palette copy of the gallery here (maintainers "
                   "refreshing the README: docs/demo_gallery.png); default: none")
    p.add_argument("--sequence-frames", type=int, default=d.sequence_frames,
                   help="frames of each scenario drive (Tables 3 and 4, the drive video; "
                   f"default {d.sequence_frames}; 0 = none)")
    p.add_argument("--scenarios", default=",".join(d.scenarios), metavar="NAME[,NAME...]",
                   help="scenario drives to render, one layout each (default "
                   f"{','.join(d.scenarios)}; tools/render_dataset.py --scenario)")
    p.add_argument("--readme-strip", type=Path, default=d.readme_strip, metavar="PNG",
                   help="also write palette copies of the drive strips (the truth's here, "
                   "safety_plain's with its name appended), and beside them the costmap, "
                   "operating-point and navigation figures (maintainers: "
                   "docs/demo_costmap_strip.png); default: none")
    p.add_argument("opts", nargs=argparse.REMAINDER, metavar="KEY VALUE",
                   help="config overrides for every run, e.g. RISKMAP.ALL_EPOCHS 2")
    a = p.parse_args(argv)
    if len(a.opts) % 2:
        p.error(f"config overrides must be KEY VALUE pairs; got {a.opts}")
    if a.sequence_frames < 0:
        p.error(f"--sequence-frames must be 0 (no video) or more, got {a.sequence_frames}")
    try:
        # The preset's other fields (eval period, images per layout ...) carry over.
        s = dataclasses.replace(d, out=a.out, images=a.images, width=a.width, height=a.height,
                                samples=a.samples, split=a.split, split_by=a.split_by,
                                min_area=a.min_area, seed=a.seed,
                                people=parse_people(a.people), gallery_images=a.gallery_images,
                                sweep_opts=a.opts, cpus_per_run=a.cpus_per_run,
                                readme_png=a.readme_png, sequence_frames=a.sequence_frames,
                                readme_strip=a.readme_strip,
                                scenarios=parse_scenarios(a.scenarios))
        check_demo_settings(s)  # every option, before minutes of rendering
        watch_output(s.out)
        summary = run_demo(s)
    except (RenderError, DatasetBuildError, ClusterError) as e:
        return fail(str(e))
    return 1 if summary["unfinished_runs"] else 0


if __name__ == "__main__":
    sys.exit(run_guarded(main, resumable=True))
