#!/usr/bin/env python
r"""Raw renders -> COCO annotations for every class grouping of Table 1.

Example:
    python tools/build_coco.py --src datasets/industrial/raw --out datasets/industrial \
        --split 7500,1000,1500 --seed 0
"""

import logging
import sys

from riskmap.utils.cli import fail, run_guarded, watch_output  # noqa: E402
from riskmap.utils.help_format import parser  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.data.coco_builder import (  # noqa: E402
    DEFAULT_LICENSE,
    DEFAULT_MIN_AREA,
    SPLIT_BY,
    DatasetBuildError,
    build_coco,
)


def main(argv=None) -> int:
    p = parser(__doc__)
    p.add_argument("--src", nargs="+", required=True,
                   help="raw folder(s) with scene.json, or folders holding several of them")
    p.add_argument("--out", required=True, help="dataset folder; writes annotations/ and stats.csv")
    p.add_argument("--split", default="0.75,0.1,0.15",
                   help="train,val,test: whole numbers are image counts (7500,1000,1500; "
                   "1,0,0 is one image),\nnumbers with a decimal point are fractions adding "
                   "up to 1 (0.75,0.1,0.15);\na mix of both is an error (default %(default)s)")
    p.add_argument("--split-by", choices=SPLIT_BY, default="image",
                   help="image: any image in any split (the paper's); layout: the images of one "
                   "layout\n(one raw folder) stay in one split, so held-out images show unseen "
                   "layouts (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the image split")
    p.add_argument("--min-area", type=int, default=DEFAULT_MIN_AREA,
                   help=f"drop instances under this many pixels (default {DEFAULT_MIN_AREA})")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--groupings", nargs="*", default=None,
                   help="subset of groupings (default: every grouping of datasets/classes.csv); "
                   "'object' is the class-agnostic one")
    p.add_argument("--license", default=DEFAULT_LICENSE,
                   help="name of the renders' licence, the json's licenses[0] "
                   "(default %(default)s)")
    p.add_argument("--license-url", default="", help="URL of that licence (default: empty)")
    p.add_argument("--contributor", default="", help="info.contributor (default: empty)")
    p.add_argument("--url", default="", help="info.url, the dataset's page (default: empty)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    watch_output(args.out)
    try:
        summary = build_coco(args.src, args.out, split=args.split, seed=args.seed,
                             min_area=args.min_area, workers=args.workers,
                             groupings=args.groupings, split_by=args.split_by,
                             license_name=args.license, license_url=args.license_url,
                             contributor=args.contributor, url=args.url)
    except DatasetBuildError as e:
        return fail(str(e))
    print(f"images per split: {summary['images']}")
    print(f"image root (file_name is relative to it): {summary['image_root']}")
    for f in summary["files"]:
        print(f"wrote {f}")
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main, resumable=True))
