#!/usr/bin/env python
"""Galleries coloured by safety class: model predictions on images, or renders with ground truth.

Examples:
    python tools/gallery.py --images photos/ --runs runs/paper/individual_aug runs/paper/type_aug \\
        runs/paper/safety_aug --out gallery.png --input-column
    python tools/gallery.py --renders datasets/industrial/raw --out renders.png

Writes the grid PNG, an HTML page beside it (<out>.html) and the full-size cells in
<out stem>_files/; --wandb logs the grid to a wandb run (offline without an API key).
"""

from __future__ import annotations

import sys
from pathlib import Path

from riskmap.utils.cli import number_problem, run_guarded, watch_output  # noqa: E402
from riskmap.utils.help_format import parser  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.classes import ClassTableError  # noqa: E402
from riskmap.data.exr import ExrError  # noqa: E402
from riskmap.data.ground_truth import GroundTruthError  # noqa: E402
from riskmap.engine.run_folder import RunFolderError  # noqa: E402
from riskmap.experiments.gallery import (  # noqa: E402
    MAX_CELL_WIDTH,
    GalleryError,
    log_to_wandb,
    make_gallery,
    make_render_gallery,
)
from riskmap.utils.image import ImageReadError  # noqa: E402
from riskmap.utils.visualizer import VisualizerError  # noqa: E402


def main(argv=None) -> int:
    p = parser(__doc__)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--images", help="folder of JPEG/PNG images (rows); needs --runs")
    src.add_argument("--renders", metavar="RAW_DIR",
                     help="raw dataset folder (or the renderer's output with layout_*/): "
                          "renders with their ground truth")
    p.add_argument("--runs", nargs="+", default=[], metavar="RUN_DIR",
                   help="finished run folders, one column each (e.g. runs/<sweep>/safety_aug)")
    p.add_argument("--out", required=True, help="grid PNG; the HTML page goes beside it")
    p.add_argument("--max-images", type=int, default=None,
                   help="at most this many images, in name order (default: all; renders: 8)")
    p.add_argument("--score-thresh", type=float, default=0.5, help="detection score threshold")
    p.add_argument("--cell-width", type=int, default=400, help="cell width in the grid (px)")
    p.add_argument("--input-column", action="store_true",
                   help="add the plain input image as the first column (model gallery)")
    p.add_argument("--wandb", action="store_true", help="log the grid to wandb")
    p.add_argument("--wandb-project", default=None,
                   help="wandb project (default: the one the runs logged to, their "
                   "RISKMAP.WANDB.PROJECT, e.g. riskmap-cpu for the CPU presets; with --renders "
                   "riskmap)")
    p.add_argument("--wandb-entity", default=None,
                   help="wandb entity (default: the one the runs logged to, else the API "
                        "key's default entity)")
    p.add_argument("--wandb-group", default=None,
                   help="wandb group (default: the sweep's name, the runs' parent folder)")
    p.add_argument("--wandb-mode", choices=["online", "offline", "disabled"], default=None,
                   help="default: $WANDB_MODE, else online with WANDB_API_KEY set, else offline")
    args = p.parse_args(argv)
    if args.images and not args.runs:
        p.error("--images needs --runs RUN_DIR [RUN_DIR ...]")
    if args.renders and args.runs:
        p.error("--runs is for --images; --renders draws the ground truth")
    for bad in (number_problem("--cell-width", args.cell_width, low=16, high=MAX_CELL_WIDTH),
                number_problem("--max-images", args.max_images, low=1),
                number_problem("--score-thresh", args.score_thresh, low=0.0, high=1.0)):
        if bad:
            p.error(bad)
    watch_output(Path(args.out).parent)  # a failed gallery leaves no empty folder
    try:
        if args.renders:
            gallery = make_render_gallery(args.renders, args.out,
                                          max_images=args.max_images or 8,
                                          cell_width=args.cell_width)
            group = args.wandb_group
        else:
            gallery = make_gallery(args.images, args.runs, args.out,
                                   score_thresh=args.score_thresh, max_images=args.max_images,
                                   cell_width=args.cell_width, input_column=args.input_column)
            group = args.wandb_group or Path(args.runs[0]).resolve().parent.name
        print(f"wrote {gallery.png} ({gallery.size[0]}x{gallery.size[1]} px, "
              f"{len(gallery.row_titles)} rows x {len(gallery.col_titles)} columns) and "
              f"{gallery.html}")
        if args.wandb:
            run_dir = log_to_wandb(gallery, project=args.wandb_project,
                                   entity=args.wandb_entity, group=group, mode=args.wandb_mode,
                                   name=Path(args.out).stem, runs=args.runs or ())
            print(f"logged to wandb: {run_dir}")
    except (GalleryError, GroundTruthError, VisualizerError, ImageReadError, ClassTableError,
            ExrError, FileNotFoundError, RunFolderError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
