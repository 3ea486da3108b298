"""The paper's Fig. 4: instances per individual class and their split distribution."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import pandas as pd

from riskmap.utils.atomic import atomic_path


def plot_stats(stats_csv: str | os.PathLike, out_png: str | os.PathLike, title: str = "") -> Path:
    """Stacked horizontal bars (train/val/test) per class from ``stats.csv``; writes a PNG."""
    matplotlib.use("Agg")

    stats_csv = Path(stats_csv)
    if not stats_csv.is_file():
        raise FileNotFoundError(f"{stats_csv}: not found; tools/build_coco.py writes stats.csv")
    out_png = Path(out_png)
    if out_png.resolve() == stats_csv.resolve():
        raise ValueError(f"--out {out_png} is the stats.csv it draws; write the figure elsewhere")
    try:
        df = pd.read_csv(stats_csv)
    except (ValueError, OSError) as e:  # pandas' ParserError and EmptyDataError included
        raise ValueError(f"{stats_csv}: not a stats.csv of tools/build_coco.py ("
                         f"{' '.join(str(e).split())}); rebuild the dataset") from None
    missing = {"class", "train", "val", "test"} - set(df.columns)
    if missing:
        raise ValueError(f"{stats_csv}: missing columns {sorted(missing)}; rebuild the dataset")
    for split in ("train", "val", "test"):
        counts = pd.to_numeric(df[split], errors="coerce")
        if counts.isna().any() or (counts < 0).any():
            raise ValueError(f"{stats_csv}: column {split!r} holds {df[split].tolist()[:3]}..., "
                             "not instance counts >= 0; rebuild the dataset")
        df[split] = counts
    df = df.iloc[::-1]
    fig, ax = plt.subplots(figsize=(7, 0.32 * len(df) + 1.2), dpi=120)
    left = None
    for split, colour in (("train", "#4c72b0"), ("val", "#dd8452"), ("test", "#55a868")):
        ax.barh(df["class"], df[split], left=left, color=colour, label=split)
        left = df[split] if left is None else left + df[split]
    for y, total in enumerate(left):
        ax.text(total, y, f" {int(total)}", va="center", fontsize=7)
    ax.set_xlabel("instances")
    ax.set_title(title or f"Instances per class and split ({stats_csv.parent.name})")
    ax.legend(loc="lower right")
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return out_png
