#!/usr/bin/env python
"""Table 3: every run's costmap against its ground truth.

    python tools/eval_costmap.py runs/<sweep> --out runs/<sweep>/table3.tex \
        --drive runs/<sweep>/scenarios --params runs/<sweep>/costmap.yaml

For every held-out test frame of the sweep's dataset, the ground-truth semantic costmap (true
masks), each finished run's own (its saved test predictions, finer classes relabelled to safety
classes) and the classic one (one margin): margin coverage per safety class, over-cost and the
class confusion of obstacle cells, by distance from the camera, with 95 % bootstrap intervals
over frames and paired differences (safety-trained − lookup from the finer runs; each − classic).
With --drive, the same over a rendered drive fused frame by frame (the runs detect on its
images). Writes LaTeX, Markdown and CSV; --wandb logs it into the sweep's summary run. Bad input
exits 2 with one line naming the file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from riskmap.utils.cli import fail, run_guarded  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.classes import ClassTableError  # noqa: E402
from riskmap.costmap.geometry import GeometryError  # noqa: E402
from riskmap.costmap.nav2_params import load_costmap_params  # noqa: E402
from riskmap.costmap.params import CostmapParamError, apply_overrides  # noqa: E402
from riskmap.costmap.plugins import check_plugins  # noqa: E402
from riskmap.costmap.types import FrameError  # noqa: E402
from riskmap.data.exr import ExrError  # noqa: E402
from riskmap.data.sequence import SequenceError  # noqa: E402
from riskmap.engine.operating_points import OperatingPointsError  # noqa: E402
from riskmap.experiments.costmap_table import (  # noqa: E402
    CostmapTableError,
    evaluate_sweep,
    log_table3,
    write_table3,
)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__)
    p.add_argument("sweep", type=Path, help="sweep folder holding <grouping>_{plain,aug}/")
    p.add_argument("--out", type=Path, default=None,
                   help="LaTeX output (default <sweep>/table3.tex); .md and .csv go beside it")
    p.add_argument("--datasets", default=None,
                   help="folder holding the dataset (default $DETECTRON2_DATASETS or ./datasets)")
    p.add_argument("--drive", type=Path, nargs="+", default=None,
                   help="rendered drives to fuse (layout folders with sequence.json, or a "
                        "tools/render_dataset.py --sequence --scenario render's folder)")
    p.add_argument("--drive-runs", nargs="+", default=None, metavar="RUN",
                   help="runs that detect on the drive (default: every finished run)")
    p.add_argument("--params", default=None, help="costmap parameter YAML")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="costmap parameter override, e.g. labels.method=mask")
    p.add_argument("--score-thresh", type=float, default=None,
                   help="one score threshold for every class (default: each run's operating "
                        "points, tools/choose_operating_points.py, else 0.5)")
    p.add_argument("--resolution", type=float, default=0.05, help="cell size in m")
    p.add_argument("--max-frames", type=int, default=None, help="the first N frames only")
    p.add_argument("--bootstrap", type=int, default=1000, metavar="N",
                   help="frame resamples of the intervals (default %(default)s; 0: none)")
    p.add_argument("--bootstrap-seed", type=int, default=0, metavar="S")
    p.add_argument("--wandb", action="store_true",
                   help="also log the table into the sweep's wandb summary run")
    p.add_argument("--quiet", action="store_true", help="do not print the Markdown table")
    args = p.parse_args(argv)
    if args.score_thresh is not None and not 0 <= args.score_thresh <= 1:
        p.error("--score-thresh must be in [0, 1]")
    if not args.resolution > 0:
        p.error("--resolution must be > 0 m")
    if args.bootstrap < 0 or (args.max_frames is not None and args.max_frames < 1):
        p.error("--bootstrap must be >= 0 and --max-frames >= 1")
    try:
        params = apply_overrides(load_costmap_params(args.params), args.overrides)
        check_plugins(params)
        df = evaluate_sweep(args.sweep, params=params, datasets=args.datasets, drive=args.drive,
                            score_thresh=args.score_thresh, resolution=args.resolution,
                            max_frames=args.max_frames, resamples=args.bootstrap,
                            seed=args.bootstrap_seed, drive_runs=args.drive_runs)
        out = write_table3(df, args.out or args.sweep / "table3.tex")
    except (CostmapTableError, CostmapParamError, FrameError, GeometryError, ExrError,
            SequenceError, ClassTableError, OperatingPointsError, FileNotFoundError) as e:
        return fail(str(e))
    if not args.quiet:
        print(out["md"].read_text())
    print(f"wrote {out['tex']}, {out['md']}, {out['csv']}", file=sys.stderr)
    if args.wandb:
        from riskmap.engine.wandb_writer import init_summary_run

        run = init_summary_run(args.sweep)
        try:
            log_table3(run, df)
            print(f"wandb: table3 logged into run {run.id} of group {run.group}",
                  file=sys.stderr)
        finally:
            run.finish()
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
