#!/usr/bin/env python
"""Table 2 of a sweep: ``python tools/make_tables.py runs/<sweep> --out runs/<sweep>/table2.tex``.

Writes the LaTeX table and a Markdown and CSV table beside it, prints the Markdown table, and
names every missing or unfinished run on stderr (exit 0: a partial sweep is fine; exit 2 for
a missing sweep folder or a results.json without its grouping). Every value gets a 95%
bootstrap interval over the test images where the run has inference/evaldata.npz
(--bootstrap N resamples, --bootstrap-seed S), runs of other seeds (<run>_s<seed>) a
mean +- std; --wandb logs the table into the sweep's wandb summary run. --task segm writes
the same table of mask AP50 (default output <sweep>/table2_mask.tex).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from riskmap.utils.cli import fail, run_guarded  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.classes import ClassTableError  # noqa: E402
from riskmap.experiments.tables import DASH, Bootstrap, ResultsError, write_tables  # noqa: E402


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
                   help="also log the table into the sweep's wandb summary run (offline "
                   "without an API key, as the training runs)")
    args = p.parse_args(argv)
    if args.bootstrap < 0:
        p.error("--bootstrap must be >= 0")
    try:
        out_tex = args.out
        if out_tex is None and args.task == "segm":
            out_tex = Path(args.sweep) / "table2_mask.tex"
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
        from riskmap.engine.wandb_writer import init_summary_run, log_table2
        from riskmap.experiments.curves import CurvesError, log_curves, write_curves

        run = init_summary_run(args.sweep)
        try:
            log_table2(run, out["frame"], "table2" if args.task == "bbox" else "table2_mask")
            print(f"wandb: table2 logged into run {run.id} of group {run.group} "
                  f"({run.settings.mode}; files in {Path(run.dir).parent})", file=sys.stderr)
            try:
                curves = write_curves(args.sweep)
            except CurvesError as e:
                print(f"note: no learning curves for wandb: {e}", file=sys.stderr)
            else:
                log_curves(run, curves["png"], curves["csv"])
                print(f"wandb: learning curves {curves['png']} logged", file=sys.stderr)
        finally:
            run.finish()
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
