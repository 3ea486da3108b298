#!/usr/bin/env python
"""Draw the paper's Fig. 4 (instances per class and split) from a dataset's stats.csv.

Example:
    python tools/dataset_stats.py datasets/industrial/stats.csv --out datasets/industrial/fig4.png
"""

import argparse
import sys
from pathlib import Path

from riskmap.utils.cli import run_guarded  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.data.stats import plot_stats  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("stats_csv", help="stats.csv written by tools/build_coco.py")
    p.add_argument("--out", default=None, help="PNG path (default: fig4.png beside stats.csv)")
    args = p.parse_args(argv)
    out = args.out or str(Path(args.stats_csv).with_name("fig4.png"))
    try:
        path = plot_stats(args.stats_csv, out)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
