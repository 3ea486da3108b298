"""Learning curves of a sweep: total_loss and held-out AP50 against iteration, with time.

Inputs per run folder (``<sweep>/<run>/``): detectron2's ``metrics.json`` in each stage folder
(``heads/``, ``all/``: JSON lines, losses as medians over 20 iterations), the stage's
``evaluations.json`` written by ``TEST.EVAL_PERIOD`` (see :mod:`riskmap.engine.training`; AP50 keys
``bbox/AP50`` in metrics.json are read too) and ``results.json``, whose bbox AP50 is the
final point. Iterations are counted over both stages and as iterations done (detectron2's
0-based ``iteration`` + 1), so stage "all" continues where "heads" ended.

Time: detectron2's ``time`` is the wall-clock seconds of one training step (data, forward,
backward, optimizer; evaluations and checkpoints excluded), a median over 20 iterations. Its
sum over the iterations gives wall minutes of training. CPU minutes = wall minutes x the
run's threads (``threads_per_run``), which assumes each thread is busy the whole step: at one
thread per run, as in the CPU demo, wall and CPU minutes agree.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from matplotlib import colormaps

from riskmap.classes import load_class_table
from riskmap.engine.run_files import (
    ALL_STAGE,
    EVALUATIONS_FILE,
    HEADS_STAGE,
    METRICS_FILE,
    RESULTS_FILE,
    STAGES,
    run_names,
)
from riskmap.engine.wandb_writer import STEP_KEY
from riskmap.utils.atomic import atomic_path, write_text

LOSS_KEY = "total_loss"
AP50_KEY = "bbox/AP50"
CSV_COLUMNS = ("run", "stage", "iteration", "metric", "value", "wall_minutes", "cpu_minutes")


class CurvesError(ValueError):
    """A sweep folder or one of its metrics files is missing or unreadable."""


@dataclass
class RunCurves:
    """One run's points: ``loss`` and ``ap50`` rows of (stage, iteration done, value, wall
    minutes of training so far); ``stage_ends``: stage -> its last iteration done."""

    name: str
    loss: list[tuple[str, int, float, float]] = field(default_factory=list)
    ap50: list[tuple[str, int, float, float]] = field(default_factory=list)
    stage_ends: dict[str, int] = field(default_factory=dict)
    final_ap50: tuple[int, float, float] | None = None  # (iteration, AP50, wall minutes)


def read_json_lines(path: str | os.PathLike) -> dict[int, dict]:
    """detectron2-style JSON lines -> ``{iteration: merged keys}``; a later line wins.

    A resumed stage appends lines for iterations it had logged before its kill, so the later
    line is the one of the training that went on. A truncated last line (a killed process) is
    ignored; a bad line elsewhere is an error naming the file and line.
    """
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise CurvesError(f"{path}: unreadable ({e}); delete it or rerun the stage") from None
    rows: dict[int, dict] = {}
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            doc = json.loads(line)
        except json.JSONDecodeError:
            if n == len(lines):
                break
            raise CurvesError(f"{path}, line {n}: not JSON; delete the line or rerun the "
                              "stage") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("iteration"), int):
            raise CurvesError(f"{path}, line {n}: needs an integer 'iteration'")
        rows.setdefault(doc["iteration"], {}).update(doc)
    return rows


def _number(v) -> float | None:
    if v is None or isinstance(v, bool):
        return None
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(v) or math.isinf(v) else v


def _cumulative_seconds(rows: dict[int, dict]) -> tuple[np.ndarray, np.ndarray]:
    """(iterations done, wall seconds of training up to them) from the rows' ``time``.

    Each logged median covers the iterations since the previous logged one.
    """
    its, secs, prev, total = [0], [0.0], 0, 0.0
    for it in sorted(rows):
        t = _number(rows[it].get("time"))
        if t is None:
            continue
        done = it + 1
        total += (done - prev) * t
        its.append(done)
        secs.append(total)
        prev = done
    return np.asarray(its, float), np.asarray(secs, float)


def _seconds_at(its: np.ndarray, secs: np.ndarray, done: float) -> float:
    """Training seconds at ``done`` iterations: interpolated, extrapolated at the last pace."""
    if done <= its[-1] or len(its) < 2:
        return float(np.interp(done, its, secs))
    pace = (secs[-1] - secs[-2]) / (its[-1] - its[-2])
    return float(secs[-1] + (done - its[-1]) * pace)


def run_curves(run_dir: str | os.PathLike, name: str | None = None) -> RunCurves:
    """The learning-curve points of one run folder (stages that have not started are skipped)."""
    run_dir = Path(run_dir)
    curves = RunCurves(name or run_dir.name)
    planned = {}
    results = None
    if (run_dir / RESULTS_FILE).is_file():
        try:
            results = json.loads((run_dir / RESULTS_FILE).read_text())
            planned = dict(results.get("iterations") or {})
        except (OSError, ValueError, AttributeError, TypeError) as e:  # ValueError: not JSON
            # or not UTF-8; AttributeError, TypeError: not an object, 'iterations' no mapping
            raise CurvesError(f"{run_dir / RESULTS_FILE}: not a results.json ({e}); evaluate "
                              "the run again (train_net.py --eval-only)") from None
    offset, offset_s = 0, 0.0
    for stage in STAGES:
        d = run_dir / stage
        rows = read_json_lines(d / METRICS_FILE) if (d / METRICS_FILE).is_file() else {}
        evals = read_json_lines(d / EVALUATIONS_FILE) if (d / EVALUATIONS_FILE).is_file() else {}
        if not rows and not evals:
            offset += int(planned.get(stage) or 0)
            continue
        its, secs = _cumulative_seconds(rows)

        def minutes(done, its=its, secs=secs, offset_s=offset_s):
            return (offset_s + _seconds_at(its, secs, done)) / 60.0

        for it in sorted(rows):
            v = _number(rows[it].get(LOSS_KEY))
            if v is not None:
                curves.loss.append((stage, offset + it + 1, v, minutes(it + 1)))
        ap = {it: _number(r.get(AP50_KEY)) for it, r in rows.items()}
        ap.update({it: _number(r.get(AP50_KEY)) for it, r in evals.items()})
        for it in sorted(ap):
            if ap[it] is not None:
                curves.ap50.append((stage, offset + it + 1, ap[it], minutes(it + 1)))
        last = max([*rows, *evals]) + 1
        n = int(planned.get(stage) or last)
        curves.stage_ends[stage] = offset + n
        offset_s += _seconds_at(its, secs, n)
        offset += n
    final = _number(((results or {}).get("bbox") or {}).get("AP50"))
    if final is not None and curves.stage_ends:
        curves.final_ap50 = (offset, final, offset_s / 60.0)
    return curves


def _run_order(name: str) -> tuple:
    known = run_names()
    for i, k in enumerate(known):
        if name == k or name.startswith(k + "_"):
            return (i, name)
    return (len(known), name)


def collect_curves(sweep_dir: str | os.PathLike) -> list[RunCurves]:
    """Every run folder of a sweep that has a stage's metrics.json, in Table 2's run order."""
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise CurvesError(f"sweep folder {sweep_dir} not found; pass runs/<sweep name>")
    runs = sorted((d for d in sweep_dir.iterdir() if d.is_dir() and any(
        (d / s / f).is_file() for s in STAGES for f in (METRICS_FILE, EVALUATIONS_FILE))),
        key=lambda d: _run_order(d.name))
    if not runs:
        raise CurvesError(f"{sweep_dir}: no run folder with heads/ or all/{METRICS_FILE}; "
                          "train the sweep first (tools/sweep.py)")
    return [run_curves(d) for d in runs]


def _style(name: str, i: int) -> dict:
    """Colour by grouping, solid for plain and dashed for augmented runs."""
    groupings = list(load_class_table().names)
    grouping, _, rest = name.partition("_")
    colours = colormaps["tab10"].colors
    c = colours[groupings.index(grouping) % 10] if grouping in groupings else colours[
        (len(groupings) + i) % 10]
    return {"color": c, "linestyle": "--" if rest.startswith("aug") else "-"}


def curves_figure(curves: list[RunCurves], threads_per_run: int = 1, title: str = ""):
    """The matplotlib Figure: loss (top) and AP50 (bottom) against iteration, CPU min on top.

    The top axis maps iterations to CPU minutes (wall minutes of the training steps x
    ``threads_per_run``), averaged over the runs: the runs of a sweep share one config, so
    their paces differ little. Without any ``time`` in the metrics the axis is left out.
    """
    matplotlib.use("Agg")

    fig, (ax_loss, ax_ap) = plt.subplots(2, 1, sharex=True, figsize=(8.5, 7.5),
                                         constrained_layout=True)
    for i, c in enumerate(curves):
        st = _style(c.name, i)
        if c.loss:
            ax_loss.plot([p[1] for p in c.loss], [p[2] for p in c.loss], label=c.name, **st)
        pts = [(p[1], p[2]) for p in c.ap50]
        if c.final_ap50 is not None:
            pts.append(c.final_ap50[:2])
        if pts:
            ax_ap.plot(*zip(*pts), marker="o", markersize=4, **st)  # legend: loss panel
        if c.final_ap50 is not None:
            ax_ap.plot([c.final_ap50[0]], [c.final_ap50[1]], marker="*", markersize=11,
                       color=st["color"], linestyle="none")
    heads_ends = {c.stage_ends[HEADS_STAGE] for c in curves if HEADS_STAGE in c.stage_ends
                  and ALL_STAGE in c.stage_ends}
    for x in sorted(heads_ends):
        for ax in (ax_loss, ax_ap):
            ax.axvline(x, color="0.5", linestyle=":", linewidth=1)
        ax_loss.annotate(f"{HEADS_STAGE} | {ALL_STAGE}", (x, 1), xycoords=("data", "axes fraction"),
                         xytext=(3, -12), textcoords="offset points", color="0.4", fontsize=8)
    ax_loss.set_ylabel("total_loss (median of 20 iterations)")
    ax_ap.set_ylabel("held-out bbox AP50 [%]")
    ax_ap.set_xlabel("iteration (both stages)")
    ax_ap.set_ylim(bottom=0)
    for ax in (ax_loss, ax_ap):
        ax.grid(True, alpha=0.3)
    if curves and any(c.loss for c in curves):
        ax_loss.legend(fontsize=8, ncol=2)
    if any(c.final_ap50 for c in curves):
        ax_ap.plot([], [], marker="*", markersize=11, color="0.3", linestyle="none",
                   label="final evaluation")
        ax_ap.legend(fontsize=8, loc="lower right")
    _minutes_axis(ax_loss, curves, threads_per_run)
    if title:
        fig.suptitle(title)
    return fig


def _minutes_axis(ax, curves: list[RunCurves], threads_per_run: int) -> None:
    pts = sorted({(p[1], p[3]) for c in curves for p in c.loss})
    if not pts:
        return
    grid = np.unique([p[0] for p in pts]).astype(float)
    per_run = []
    for c in curves:
        if len(c.loss) >= 1:
            x = np.array([p[1] for p in c.loss], float)
            m = np.array([p[3] for p in c.loss], float) * threads_per_run
            per_run.append(np.interp(grid, np.r_[0.0, x], np.r_[0.0, m]))
    mean = np.mean(per_run, axis=0)
    x, m = np.r_[0.0, grid], np.r_[0.0, mean]
    keep = np.r_[True, np.diff(m) > 0]
    x, m = x[keep], m[keep]
    if len(x) < 2:
        return
    pace = (m[-1] - m[0]) / (x[-1] - x[0])

    def to_min(it):
        it = np.asarray(it, float)
        return np.where(it <= x[-1], np.interp(it, x, m), m[-1] + (it - x[-1]) * pace)

    def to_iter(mins):
        mins = np.asarray(mins, float)
        return np.where(mins <= m[-1], np.interp(mins, m, x), x[-1] + (mins - m[-1]) / pace)

    top = ax.secondary_xaxis("top", functions=(to_min, to_iter))
    threads = f"{threads_per_run} thread" + ("s" if threads_per_run > 1 else "")
    top.set_xlabel(f"CPU minutes of training (wall min of the steps x {threads}; mean of the "
                   "runs)")


def curve_rows(curves: list[RunCurves], threads_per_run: int = 1) -> list[dict]:
    """The plotted points as CSV rows (CSV_COLUMNS); metric ``total_loss`` or ``bbox_AP50``
    (the final evaluation's row has stage ``final``)."""
    out = []
    for c in curves:
        for metric, pts in ((LOSS_KEY, c.loss), ("bbox_AP50", c.ap50)):
            for stage, it, v, mins in pts:
                out.append({"run": c.name, "stage": stage, "iteration": it, "metric": metric,
                            "value": v, "wall_minutes": round(mins, 4),
                            "cpu_minutes": round(mins * threads_per_run, 4)})
        if c.final_ap50 is not None:
            it, v, mins = c.final_ap50
            out.append({"run": c.name, "stage": "final", "iteration": it, "metric": "bbox_AP50",
                        "value": v, "wall_minutes": round(mins, 4),
                        "cpu_minutes": round(mins * threads_per_run, 4)})
    return out


def write_curves(sweep_dir: str | os.PathLike, out_png: str | os.PathLike | None = None,
                 csv_path: str | os.PathLike | None = None, threads_per_run: int = 1,
                 title: str | None = None) -> dict:
    """Plot a sweep's learning curves: PNG (default ``<sweep>/curves.png``) and the points as
    CSV beside it (same name, ``.csv``). Returns ``{"png", "csv", "runs", "points"}``."""
    if threads_per_run < 1:
        raise CurvesError(f"threads_per_run must be >= 1, got {threads_per_run}")
    sweep_dir = Path(sweep_dir)
    curves = collect_curves(sweep_dir)
    png = Path(out_png) if out_png else sweep_dir / "curves.png"
    csv_out = Path(csv_path) if csv_path else png.with_suffix(".csv")
    if csv_out == png:
        raise CurvesError(f"--csv {csv_out} is the --out figure itself; give the points "
                          "another file (default: beside the figure, .csv)")
    rows = curve_rows(curves, threads_per_run)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    fig = curves_figure(curves, threads_per_run,
                        f"learning curves: {sweep_dir.name}" if title is None else title)

    try:
        with atomic_path(png) as tmp:
            fig.savefig(tmp, format="png", dpi=110)
    finally:
        plt.close(fig)
    write_text(csv_out, buf.getvalue())
    return {"png": png, "csv": csv_out, "runs": [c.name for c in curves], "points": len(rows)}


def log_curves(run, png: str | os.PathLike, csv_path: str | os.PathLike | None = None,
               key: str = "curves", step: int | None = None) -> None:
    """Log the curves PNG to a wandb run as an image, and the CSV points as a wandb.Table.

    ``step``: the run's ``global_iter`` to log at (None: no step key, e.g. a summary run).
    """
    import wandb

    row = {key: wandb.Image(str(png))}
    if csv_path is not None:
        with open(csv_path, newline="") as f:
            data = list(csv.reader(f))
        if data:
            row[f"{key}_points"] = wandb.Table(columns=data[0], data=[
                [_cast(v) for v in r] for r in data[1:]])
    if step is not None:
        row[STEP_KEY] = step
    run.log(row)


def _cast(v: str):
    try:
        return int(v)
    except ValueError:
        try:
            return float(v)
        except ValueError:
            return v
