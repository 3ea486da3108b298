#!/usr/bin/env python
"""Does a run see a person in a real photo? The transfer check of the synthetic-only models.

    python tools/eval_real_photos.py runs/demo/safety_plain runs/demo/safety_aug
    python tools/eval_real_photos.py runs/demo/safety_plain --json real_photos.json

Runs each run on scikit-image's real photos of one person each (astronaut, cameraman; shipped
with the package, nothing downloaded) at its operating points, and prints per photo what it
keeps and the best score of any human detection at a threshold of 0.05. --json writes the
records. Bad input exits 2 with one line naming the run.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from riskmap.utils.cli import check_output_files, fail, run_guarded  # noqa: E402
from riskmap.utils.help_format import parser  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.engine.operating_points import OperatingPointsError  # noqa: E402
from riskmap.engine.run_files import check_not_run_input  # noqa: E402
from riskmap.engine.run_folder import RunFolderError  # noqa: E402
from riskmap.experiments.real_photos import as_records, describe, score_photos  # noqa: E402
from riskmap.utils.atomic import write_text  # noqa: E402


def main(argv=None) -> int:
    p = parser(__doc__)
    p.add_argument("runs", nargs="+", type=Path, help="trained run folders (safety grouping)")
    p.add_argument("--json", type=Path, help="also write the records to this JSON file")
    args = p.parse_args(argv)
    if args.json:
        try:
            check_not_run_input(args.json, args.runs, "--json")
            check_output_files(args.json)  # a folder fails now, not after the runs
        except ValueError as e:
            return fail(str(e))
    results = []
    for run in args.runs:
        try:
            results += score_photos(run)
        except (FileNotFoundError, RunFolderError, OperatingPointsError) as e:
            return fail(f"{run}: {e}")
    print(describe(results))
    if args.json:
        write_text(args.json, json.dumps(as_records(results), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
