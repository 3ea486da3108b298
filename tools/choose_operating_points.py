#!/usr/bin/env python
"""Risk-aware operating points: each run's score threshold per safety class, chosen on the
validation split by an asymmetric cost, stored in <run>/operating_points.json.

    python tools/choose_operating_points.py runs/<sweep>
    python tools/choose_operating_points.py runs/<sweep> --runs safety_plain \
        --figure-runs safety_plain

Each finished run detects on the safety grouping's validation images (which Tables 2, 3 and 4
never use); per safety class the threshold with the lowest cost C_miss * misses + C_false *
false detections wins (box IoU >= 0.5; miss : false = 5 : 1 for people, 2 : 1 for dynamic,
1 : 1 for static obstacles). tools/costmap.py --run, tools/eval_costmap.py and
tools/eval_navigation.py then use them (unless --score-thresh is given). --figure-runs also
draws <run>/operating_points.png: coverage against over-cost per class along the thresholds.
Bad input exits 2 with one line naming the file.
"""

from __future__ import annotations

import sys
from pathlib import Path

from riskmap.utils.cli import fail, run_guarded  # noqa: E402
from riskmap.utils.help_format import parser  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.classes import ClassTableError  # noqa: E402
from riskmap.costmap.types import FrameError  # noqa: E402
from riskmap.data.exr import ExrError  # noqa: E402
from riskmap.engine.operating_points import OperatingPointsError  # noqa: E402
from riskmap.engine.run_folder import RunFolderError  # noqa: E402
from riskmap.experiments.costmap_table import (  # noqa: E402
    CostmapTableError,
    sweep_dataset,
    sweep_datasets_root,
    sweep_runs,
)
from riskmap.experiments.operating_points import (  # noqa: E402
    OperatingPointError,
    choose_for_runs,
    val_images,
)


def main(argv=None) -> int:
    p = parser(__doc__)
    p.add_argument("sweep", type=Path, help="sweep folder holding <grouping>_{plain,aug}/")
    p.add_argument("--runs", nargs="+", default=None, metavar="RUN",
                   help="runs to choose for (default: every finished run)")
    p.add_argument("--figure-runs", nargs="*", default=None, metavar="RUN",
                   help="runs whose coverage / over-cost figure to draw (default: the safety "
                        "runs among --runs)")
    p.add_argument("--datasets", default=None,
                   help="folder holding the dataset (default: <sweep>/datasets when it holds "
                        "it, else $DETECTRON2_DATASETS or ./datasets)")
    args = p.parse_args(argv)
    try:
        runs = sweep_runs(args.sweep)
        chosen = list(runs) if args.runs is None else args.runs
        unknown = [r for r in chosen if r not in runs]
        if unknown:
            return fail(f"--runs {' '.join(unknown)}: not a finished run of {args.sweep}; "
                        f"valid: {', '.join(runs)}")
        figures = ([r for r in chosen if r.startswith("safety_")] if args.figure_runs is None
                   else args.figure_runs)
        stray = [r for r in figures if r not in chosen]
        if stray:
            return fail(f"--figure-runs {' '.join(stray)}: not among --runs ({', '.join(chosen)})")
        root = sweep_datasets_root(args.sweep, args.datasets)
        images = val_images(sweep_dataset(runs), root)
        out = choose_for_runs({r: runs[r] for r in chosen}, images, figure_runs=figures)
    except (OperatingPointError, OperatingPointsError, CostmapTableError, FrameError, ExrError,
            ClassTableError, FileNotFoundError, RunFolderError) as e:
        return fail(str(e))
    for name, res in out.items():
        th = ", ".join(f"{c} >= {t:g}" for c, t in res["thresholds"].items())
        print(f"{name}: {th} ({len(images)} validation images); wrote "
              + ", ".join(str(f) for f in res["files"]))
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
