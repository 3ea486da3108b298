#!/usr/bin/env python
"""Table 2 of a sweep: ``python tools/make_tables.py runs/<sweep> --out runs/<sweep>/table2.tex``.

Writes the LaTeX table and a Markdown and CSV table beside it, prints the Markdown table, and
names every missing or unfinished run on stderr (exit 0: a partial sweep is fine; exit 2 for
a missing sweep folder or a results.json without its grouping). Every value gets a 95%
bootstrap interval over the test images where the run has inference/evaldata.npz
(--bootstrap N resamples, --bootstrap-seed S), runs of other seeds (<run>_s<seed>) a
mean +- std. --task segm writes the same table of mask AP50 (default output
<sweep>/table2_mask.tex). --wandb logs the table (wandb key table2, with --task segm
table2_mask) and the learning curves into the sweep's wandb summary run, in the runs' wandb/
tree (offline without an API key); the curves are plotted for wandb only, so
<sweep>/curves.png stays as it was (tools/plot_curves.py writes it).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from riskmap.utils.atomic import commit_together  # noqa: E402
from riskmap.utils.cli import fail, run_guarded, watch_output  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.classes import ClassTableError  # noqa: E402
from riskmap.engine.bootstrap import resampling_problem  # noqa: E402
from riskmap.experiments.curves import CurvesError, write_curves  # noqa: E402
from riskmap.experiments.tables import DASH, Bootstrap, ResultsError, write_tables  # noqa: E402
from riskmap.experiments.tables.summary import log_summary, table_key  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sweep", help="sweep folder holding <grouping>_{plain,aug}/results.json")
    p.add_argument("--out", default=None,
                   help="LaTeX output (default <sweep>/table2.tex, with --task segm "
                   "<sweep>/table2_mask.tex); .md and .csv go beside it")
    p.add_argument("--task", choices=("bbox", "segm"), default="bbox",
                   help="AP50 of boxes (the paper's Table 2, default) or of masks")
    p.add_argument("--fragment", action="store_true",
                   help="write only the table environment (for \\input), not a whole document")
    p.add_argument("--quiet", action="store_true", help="do not print the Markdown table")
    p.add_argument("--bootstrap", type=int, default=Bootstrap.resamples, metavar="N",
                   help="image resamples of the 95%% intervals (default %(default)s; 0: none)")
    p.add_argument("--bootstrap-seed", type=int, default=Bootstrap.seed, metavar="S",
                   help="numpy seed of the resamples (default %(default)s)")
    p.add_argument("--wandb", action="store_true",
                   help="also log the table and the learning curves into the sweep's wandb "
                   "summary run (offline without an API key, as the training runs; "
                   "<sweep>/curves.png is not rewritten)")
    args = p.parse_args(argv)
    bad = resampling_problem(args.bootstrap, args.bootstrap_seed)
    if bad:
        p.error(bad)
    try:
        out_tex = args.out
        if out_tex is None and args.task == "segm":
            out_tex = Path(args.sweep) / "table2_mask.tex"
        watch_output(Path(out_tex or Path(args.sweep) / "table2.tex").parent)
        with commit_together():  # tex, md and csv renamed into place together
            out = write_tables(args.sweep, out_tex, standalone=not args.fragment,
                               bootstrap=Bootstrap(args.bootstrap, args.bootstrap_seed),
                               task=args.task)
    except (FileNotFoundError, ClassTableError, ResultsError) as e:
        return fail(str(e))
    if not args.quiet:
        print(out["markdown"])
    for run, why in out["problems"].items():
        print(f"{DASH} {run}: {why}", file=sys.stderr)
    for note in out["notes"]:
        print(f"note: {note}", file=sys.stderr)
    print(f"wrote {out['tex']}, {out['md']}, {out['csv']}", file=sys.stderr)
    if args.wandb:
        # The curves go to wandb from a temporary plot: this tool writes only the tables.
        with tempfile.TemporaryDirectory() as tmp:
            try:
                curves = write_curves(args.sweep, Path(tmp) / "curves.png")
            except CurvesError as e:
                curves = None
                print(f"note: no learning curves for wandb: {e}", file=sys.stderr)
            print(log_summary(args.sweep, {table_key(args.task): out["frame"]}, curves),
                  file=sys.stderr)
        if curves is not None:
            print(f"note: the learning curves were plotted for wandb only; "
                  f"{Path(args.sweep) / 'curves.png'} is left as it was (tools/plot_curves.py "
                  "writes it)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
