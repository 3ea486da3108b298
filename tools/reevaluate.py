#!/usr/bin/env python
"""Lookup (b) with and without NMS after relabelling, from a run's saved predictions.

Examples:
    python tools/reevaluate.py runs/<sweep>/individual_plain [runs/<sweep>/type_plain ...]
    python tools/reevaluate.py runs/<sweep>/individual_plain --nms 0.6
    python tools/reevaluate.py runs/<sweep>/*_plain runs/<sweep>/*_aug --write

Reads <run>/config.yaml and <run>/inference/instances_predictions.pth (the model is not run),
evaluates lookup (b) (predictions relabelled to safety classes, against the safety ground
truth) without NMS and with class-wise NMS at IoU --nms (default: the run's
RISKMAP.LOOKUP_NMS_THRESH), and prints bbox AP50 [%] per safety class for both. --write
rewrites the run's results.json and inference/evaldata.npz from the evaluation at --nms
(e.g. for runs evaluated before the NMS or the bootstrap intervals existed); the previous
files are kept beside them as results.json.<UTC time>.bak and evaldata.npz.<UTC time>.bak
(rename one back to undo). A run whose config.yaml, weights and results.json disagree (e.g.
a config edited to another grouping) or whose config.yaml holds a Python tag is refused.
Datasets come from $DETECTRON2_DATASETS (default ./datasets), as in training.
"""

from __future__ import annotations

import sys
from pathlib import Path

from tabulate import tabulate

from riskmap.utils.cli import number_problem, run_guarded  # noqa: E402
from riskmap.utils.help_format import parser  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.classes import SAFETY  # noqa: E402
from riskmap.data.coco_builder import AnnotationFileError  # noqa: E402
from riskmap.experiments.reevaluate import (  # noqa: E402
    RunFolderError,
    evaluate_saved,
    lookup_comparison,
    rewrite_run,
    run_config,
)


def _cell(v) -> str:
    if v is None or v != v:
        return "\u2013"
    return str(v) if isinstance(v, int) else f"{v:.2f}"


def main(argv=None) -> int:
    p = parser(__doc__)
    p.add_argument("runs", nargs="+", type=Path, help="run folders (holding config.yaml)")
    p.add_argument("--nms", type=float, default=None,
                   help="IoU threshold of the NMS after relabelling (default: the run's "
                   "RISKMAP.LOOKUP_NMS_THRESH)")
    p.add_argument("--write", action="store_true",
                   help="rewrite results.json and inference/evaldata.npz with NMS at --nms, "
                   "keeping the previous ones as <file>.<UTC time>.bak")
    args = p.parse_args(argv)
    bad = number_problem("--nms", args.nms, low=0.0, high=1.0)
    if bad:
        p.error(f"{bad} (an IoU; 0: no NMS)")

    for run in args.runs:
        try:
            cfg = run_config(run)
            thresh = cfg.RISKMAP.LOOKUP_NMS_THRESH if args.nms is None else args.nms
            if cfg.RISKMAP.GROUPING == SAFETY:
                evals = evaluate_saved(run, [thresh]) if args.write else []
                print(f"{run}: grouping {SAFETY} has no lookup (b)")
            else:
                threshs = [0.0, thresh] if thresh > 0 else [0.0]
                evals = evaluate_saved(run, threshs)
                titles = ["no NMS" if t <= 0 else f"NMS IoU>{t:g}" for t in threshs]
                print(f"{run} ({cfg.RISKMAP.GROUPING}): lookup (b), bbox AP50 [%] of the "
                      "relabelled saved predictions")
                rows = [[r[0], *map(_cell, r[1:])] for r in lookup_comparison(evals)]
                print(tabulate(rows, headers=["safety class", *titles], tablefmt="plain",
                               colalign=("left", *("right",) * len(titles)),
                               disable_numparse=True))
            if args.write:
                path = rewrite_run(run, evals[-1])
                print(f"{run}: wrote {path} and its evaldata.npz (lookup NMS "
                      f"{'off' if evals[-1].nms_thresh <= 0 else evals[-1].nms_thresh})")
        except (RunFolderError, AnnotationFileError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        except KeyError as e:  # dataset not registered: riskmap.data.datasets adds a hint
            print(f"error: {run}: {e.args[0] if e.args else e}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
