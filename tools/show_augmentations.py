#!/usr/bin/env python
r"""Draw a grid like the paper's Fig. 6: one training image and several augmented draws.

Examples:
    python tools/show_augmentations.py --config-file configs/cpu/safety_aug.yaml \
        --out runs/augmentations.png
    # image 3 of the training split, 11 draws in rows of 6, dropout up to 10 % of the pixels
    python tools/show_augmentations.py --config-file configs/cpu/safety_aug.yaml \
        --out runs/augmentations_3.png --index 3 --draws 11 --columns 6 \
        RISKMAP.AUGMENT.DROPOUT "(0.0, 0.1)"

The first tile is the un-augmented image; masks (coloured, translucent) and boxes of
the mapper's output are drawn on every tile.
"""

from __future__ import annotations

import argparse
import sys

from riskmap.utils.cli import number_problem, run_guarded  # noqa: E402
from riskmap.utils.help_format import parser  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.config import ConfigError, load_config  # noqa: E402
from riskmap.experiments.augmentations import render_augmentation_grid  # noqa: E402


def main(argv=None) -> int:
    p = parser(__doc__)
    p.add_argument("--config-file", required=True,
                   help="a run's config: its training set and RISKMAP.AUGMENT")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--index", type=int, default=0, help="training image index (0-based)")
    p.add_argument("--draws", type=int, default=7, help="augmented tiles besides the original")
    p.add_argument("--seed", type=int, default=0, help="seed of the augmented draws")
    p.add_argument("--columns", type=int, default=4, help="tiles per row of the grid")
    p.add_argument("opts", nargs=argparse.REMAINDER, metavar="KEY VALUE",
                   help="config overrides, e.g. RISKMAP.AUGMENT.DROPOUT \"(0.0, 0.1)\"")
    args = p.parse_args(argv)
    for bad in (number_problem("--draws", args.draws, low=0),
                number_problem("--columns", args.columns, low=1)):
        if bad:
            p.error(bad)
    try:
        cfg = load_config(args.config_file, args.opts)
        path = render_augmentation_grid(cfg, args.out, index=args.index, draws=args.draws,
                                        seed=args.seed, columns=args.columns)
    except (ConfigError, KeyError, IndexError) as e:
        print(f"error: {e.args[0] if isinstance(e, KeyError) and e.args else e}",
              file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
