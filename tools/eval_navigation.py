#!/usr/bin/env python
"""Table 4: paths planned over every costmap of a sweep and scored on the ground truth.

    python tools/eval_navigation.py runs/<sweep> --drive runs/<sweep>/scenarios \
        --params runs/<sweep>/costmap.yaml --out runs/<sweep>/table4.tex

On the classic map, each finished run's semantic map (its detections at its operating points)
and the ground truth's semantic map (the upper bound), a planner with Nav2 Smac Planner 2D's
cost (8-connected, step L * (1 + cost_travel_multiplier * c / 252), cells >= 253 never
entered; scikit-image's MCP_Geometric) solves (a) on every held-out test frame, goals drawn
(seeded) 4-9 m ahead in the truth's known free space, and (b) with --drive, on the fused map
of every frame of each rendered drive, the goal on the robot's path 5 m ahead. Every path is
scored on the ground truth: success, collision, distance to true people, path length within
0.5 m / 1 m of a person, clearance to static obstacles, length and cost regret; 95 % bootstrap
intervals over frames and paired differences (each map - classic, safety - lookup). Writes
LaTeX, Markdown, CSV (and <stem>_problems.csv per problem) and the figure of one problem that
passes a person; prints each subset's main columns (--verbose: the whole Markdown); --wandb
logs it into the sweep's summary run. Bad input exits 2 with one line naming the file or key,
writing nothing.
"""

from __future__ import annotations

import sys
from pathlib import Path

from riskmap.utils.atomic import commit_together  # noqa: E402
from riskmap.utils.cli import check_output_files, fail, run_guarded, watch_output  # noqa: E402
from riskmap.utils.help_format import parser  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

import yaml  # noqa: E402

from riskmap.classes import ClassTableError  # noqa: E402
from riskmap.costmap.geometry import GeometryError  # noqa: E402
from riskmap.costmap.params import CostmapParamError, load_params  # noqa: E402
from riskmap.costmap.types import FrameError  # noqa: E402
from riskmap.data.exr import ExrError  # noqa: E402
from riskmap.data.sequence import SequenceError  # noqa: E402
from riskmap.engine.operating_points import OperatingPointsError  # noqa: E402
from riskmap.experiments.costmap_table import (  # noqa: E402
    CostmapTableError,
    add_pass_arguments,
    check_pass_arguments,
    log_into_summary,
)
from riskmap.experiments.navigation_table import (  # noqa: E402
    GOAL_RANGE_M,
    GOALS_PER_FRAME,
    NavigationTableError,
    evaluate_navigation,
    log_table4,
    table4_outputs,
    write_table4,
)
from riskmap.navigation.planner import PlannerParamError, PlannerParams  # noqa: E402
from riskmap.utils.markdown import markdown_summary  # noqa: E402

#: the columns of Table 4's Markdown that the tool prints (the rest: --verbose, the .md)
SUMMARY_COLUMNS = ("success %", "collision %", ">= 1 m from people %", "min. person dist. m",
                   "path within 1 m of people %")


def planner_params(items: list[str]) -> PlannerParams:
    """``--planner KEY=VALUE`` overrides (values read as YAML) on the defaults."""
    data = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise PlannerParamError(f"--planner {item!r}: expected KEY=VALUE, e.g. "
                                    "cost_travel_multiplier=2.0")
        try:
            data[key] = yaml.safe_load(value)
        except yaml.YAMLError as e:
            raise PlannerParamError(f"--planner {item!r}: not a YAML value ({e})") from None
    return PlannerParams.from_mapping(data)


def main(argv=None) -> int:
    p = parser(__doc__)
    p.add_argument("sweep", type=Path, help="sweep folder holding <grouping>_{plain,aug}/")
    p.add_argument("--out", type=Path, default=None,
                   help="LaTeX output (default <sweep>/table4.tex); .md, .csv, _problems.csv "
                        "and _example.png go beside it")
    add_pass_arguments(p)
    p.add_argument("--no-test-frames", action="store_true",
                   help="plan on the drives only (problems b)")
    p.add_argument("--planner", action="append", default=[], metavar="KEY=VALUE",
                   help="planner parameter (Nav2's names): cost_travel_multiplier (default "
                        "2.0), allow_unknown (default true)")
    p.add_argument("--goals", type=int, default=GOALS_PER_FRAME,
                   help="goals drawn per held-out frame")
    p.add_argument("--goal-range", default=f"{GOAL_RANGE_M[0]:g},{GOAL_RANGE_M[1]:g}",
                   metavar="MIN,MAX", help="goal distance from the robot in m")
    p.add_argument("--seed", type=int, default=0, help="seed of the goals")
    p.add_argument("--fragment", action="store_true",
                   help="LaTeX floats only, for \\input in a paper")
    p.add_argument("--verbose", action="store_true",
                   help="print the whole Markdown (default: each subset's main columns)")
    args = p.parse_args(argv)
    try:
        lo, hi = (float(v) for v in args.goal_range.split(","))
    except ValueError:
        return fail(f"--goal-range {args.goal_range!r}: expected MIN,MAX metres, e.g. 4,9")
    bad = check_pass_arguments(args)
    if bad:
        return fail(bad)
    if args.seed < 0:
        return fail(f"--seed {args.seed}: a numpy seed must be >= 0")
    if args.no_test_frames and not args.drive:
        return fail("--no-test-frames leaves nothing to plan: give --drive")
    out = args.out or args.sweep / "table4.tex"
    watch_output(out.parent)
    try:
        check_output_files(out, *table4_outputs(out))  # before the evaluation
        planner = planner_params(args.planner)
        params = load_params(args.params, args.overrides)
        scorer = evaluate_navigation(
            args.sweep, params=params, planner=planner, datasets=args.datasets,
            drive=args.drive, score_thresh=args.score_thresh, resolution=args.resolution,
            max_frames=args.max_frames, drive_runs=args.drive_runs, goals=args.goals,
            goal_range=(lo, hi), seed=args.seed, test=not args.no_test_frames)
        df = scorer.frame(args.bootstrap, args.bootstrap_seed)
        import pandas as pd

        with commit_together():  # tables, problems and figure renamed into place together
            files = write_table4(df, pd.DataFrame(scorer.records), out, not args.fragment)
            figure = scorer.write_example(out.with_name(f"{out.stem}_example.png"))
    except (NavigationTableError, PlannerParamError, CostmapTableError, CostmapParamError,
            OperatingPointsError, FrameError, GeometryError, ExrError, SequenceError,
            ClassTableError, FileNotFoundError) as e:
        return fail(str(e))
    if args.verbose and not args.quiet:
        print(files["md"].read_text())
    elif not args.quiet:
        print("\n".join(markdown_summary(files["md"].read_text(), SUMMARY_COLUMNS)))
        print(f"the whole table (every column, differences, per scenario): {files['md']}")
    written = [files["tex"], files["md"], files["csv"], files["problems"], figure]
    print("wrote " + ", ".join(str(f) for f in written if f), file=sys.stderr)
    if args.wandb:
        print(log_into_summary(args.sweep, lambda run: log_table4(run, df, figure), "table4"),
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
