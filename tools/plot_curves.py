#!/usr/bin/env python
"""Learning curves of a sweep: ``tools/plot_curves.py runs/<sweep> --out curves.png``.

Plots total_loss and held-out bbox AP50 against iteration (both stages) for every run folder
of the sweep, with CPU minutes of training on the top axis, and writes the plotted points as
CSV beside the PNG. AP50 points between the start and the end need TEST.EVAL_PERIOD > 0 in
the training; the final AP50 comes from results.json.
"""

from __future__ import annotations

import argparse
import sys

from riskmap.utils.cli import run_guarded  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.experiments.curves import CurvesError, write_curves  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sweep", nargs="?", help="sweep folder holding <run>/heads, <run>/all (as "
                   "make_tables and eval_costmap take it)")
    p.add_argument("--sweep", dest="sweep_option", metavar="SWEEP",
                   help="the same, as an option (earlier releases' form)")
    p.add_argument("--out", default=None, help="PNG to write (default <sweep>/curves.png)")
    p.add_argument("--csv", default=None, help="CSV of the points (default: beside --out)")
    p.add_argument("--threads", type=int, default=1,
                   help="threads each run trained with: CPU min = wall min x threads (default 1)")
    p.add_argument("--title", default=None, help="figure title (default: the sweep's name)")
    args = p.parse_args(argv)
    if (args.sweep is None) == (args.sweep_option is None):
        p.error("give the sweep folder once: tools/plot_curves.py runs/<sweep>")
    args.sweep = args.sweep or args.sweep_option
    if args.threads < 1:
        p.error(f"--threads {args.threads}: must be >= 1 (the torch threads of each run)")
    try:
        out = write_curves(args.sweep, args.out, args.csv, threads_per_run=args.threads,
                           title=args.title)
    except CurvesError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out['png']} and {out['csv']} ({len(out['runs'])} runs, {out['points']} "
          "points)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
