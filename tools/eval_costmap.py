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
images). Writes LaTeX (--fragment: the table* floats alone, to \\input in a paper),
Markdown and CSV, and prints each source's main rows (--verbose: the whole Markdown);
--wandb logs it into the sweep's summary run. Bad input
exits 2 with one line naming the file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from riskmap.utils.atomic import commit_together  # noqa: E402
from riskmap.utils.cli import check_output_files, fail, run_guarded, watch_output  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.classes import ClassTableError  # noqa: E402
from riskmap.costmap.geometry import GeometryError  # noqa: E402
from riskmap.costmap.params import CostmapParamError, load_params  # noqa: E402
from riskmap.costmap.types import FrameError  # noqa: E402
from riskmap.data.exr import ExrError  # noqa: E402
from riskmap.data.sequence import SequenceError  # noqa: E402
from riskmap.engine.operating_points import OperatingPointsError  # noqa: E402
from riskmap.engine.run_folder import RunFolderError  # noqa: E402
from riskmap.experiments.costmap_table import (  # noqa: E402
    CostmapTableError,
    add_pass_arguments,
    check_pass_arguments,
    evaluate_sweep,
    log_into_summary,
    log_table3,
    table3_outputs,
    write_table3,
)
from riskmap.utils.markdown import markdown_summary  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[1],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__)
    p.add_argument("sweep", type=Path, help="sweep folder holding <grouping>_{plain,aug}/")
    p.add_argument("--out", type=Path, default=None,
                   help="LaTeX output (default <sweep>/table3.tex); .md and .csv go beside it")
    add_pass_arguments(p)
    p.add_argument("--fragment", action="store_true",
                   help="LaTeX floats only (table*), for \\input in a paper")
    p.add_argument("--verbose", action="store_true",
                   help="print the whole Markdown (default: each source's main rows)")
    args = p.parse_args(argv)
    bad = check_pass_arguments(args)
    if bad:
        p.error(bad)
    tex = args.out or args.sweep / "table3.tex"
    watch_output(tex.parent)  # Ctrl-C: no empty folder
    try:
        check_output_files(tex, *table3_outputs(tex))  # before the evaluation
        params = load_params(args.params, args.overrides)
        df = evaluate_sweep(args.sweep, params=params, datasets=args.datasets, drive=args.drive,
                            score_thresh=args.score_thresh, resolution=args.resolution,
                            max_frames=args.max_frames, resamples=args.bootstrap,
                            seed=args.bootstrap_seed, drive_runs=args.drive_runs)
        with commit_together():  # tex, md and csv renamed into place together
            out = write_table3(df, tex, not args.fragment)
    except (CostmapTableError, CostmapParamError, FrameError, GeometryError, ExrError,
            SequenceError, ClassTableError, OperatingPointsError, FileNotFoundError,
            RunFolderError) as e:
        return fail(str(e))
    if args.verbose and not args.quiet:
        print(out["md"].read_text())
    elif not args.quiet:
        print("\n".join(markdown_summary(out["md"].read_text())))
        print(f"the whole table (by distance, differences, classes): {out['md']}")
    print(f"wrote {out['tex']}, {out['md']}, {out['csv']}", file=sys.stderr)
    if args.wandb:
        print(log_into_summary(args.sweep, lambda run: log_table3(run, df), "table3"),
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
