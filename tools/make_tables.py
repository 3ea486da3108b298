#!/usr/bin/env python
"""Table 2 of a sweep: ``python tools/make_tables.py runs/<sweep> --out runs/<sweep>/table2.tex``.

Writes the LaTeX table and a Markdown and CSV table beside it, prints the Markdown table, and
names every missing or unfinished run on stderr (exit 0: a partial sweep is fine).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from riskmap.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.classes import ClassTableError  # noqa: E402
from riskmap.tables import DASH, write_tables  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sweep", help="sweep folder holding <grouping>_{plain,aug}/results.json")
    p.add_argument("--out", default=None,
                   help="LaTeX output (default <sweep>/table2.tex); .md and .csv go beside it")
    p.add_argument("--fragment", action="store_true",
                   help="write only the table environment (for \\input), not a whole document")
    p.add_argument("--quiet", action="store_true", help="do not print the Markdown table")
    args = p.parse_args(argv)
    try:
        out = write_tables(args.sweep, args.out, standalone=not args.fragment)
    except (FileNotFoundError, ClassTableError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(out["markdown"])
    for run, why in out["problems"].items():
        print(f"{DASH} {run}: {why}", file=sys.stderr)
    for note in out["notes"]:
        print(f"note: {note}", file=sys.stderr)
    print(f"wrote {out['tex']}, {out['md']}, {out['csv']}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
