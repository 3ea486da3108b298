"""Table 2 of the paper from a sweep's run results: LaTeX (booktabs), Markdown and CSV.

A sweep folder holds one folder per run, ``<sweep>/<grouping>_{plain,aug}/``, and a run is
finished when its ``results.json`` exists (AP values in percent, 0-100, ``null`` for NaN).
The table reads, per grouping of the class table, the bbox AP50 of every class with the plain
and the augmented run side by side, the average (mean of the class rows) and, for every grouping
but ``safety``, the "safety class by lookup" rows: the paper's mean of the member classes'
AP50 (``lookup_mean``) and our remapped evaluation (``lookup_remapped``), then per safety
class the differences "trained on safety - looked up". Rows are sorted alphabetically within
each grouping, as in the paper's Table 2.

Statistics (see riskmap.engine.bootstrap): every value gets a 95% percentile bootstrap interval over
the test images from the run's ``inference/evaldata.npz`` (the per-image evaluation written at
evaluation time; the model is not run again). All runs share the same image resamples, so the
differences are paired. Runs trained with other seeds (``<run>_s<seed>/`` beside ``<run>/``,
see ``tools/sweep.py --seeds``) add the mean and standard deviation over seeds. The values and
intervals are those of the lowest finished seed (``<run>/`` itself, seed 0, where finished).

Missing runs, unfinished runs and missing values show as an en dash and are reported as
problems; a partial sweep never raises. A ``results.json`` without its ``grouping`` raises
ResultsError (bad input, not a partial sweep).
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from decimal import ROUND_HALF_UP, Decimal
from pathlib import Path

import numpy as np
import pandas as pd

from riskmap.classes import SAFETY, ClassTable, load_class_table
from riskmap.engine.bootstrap import (
    EVAL_DATA_FILE,
    INFERENCE_DIR,
    ap50,
    interval,
    nanmean_rows,
    read_eval_data,
    resample_counts,
)
from riskmap.engine.run_files import RESULTS_FILE, VARIANTS, run_name, seed_run_name
from riskmap.utils.atomic import write_text

DASH = "\u2013"  # en dash: no value (missing/unfinished run, or no test instances)
COLUMN_TITLES = {"plain": "plain", "aug": "augm."}

SECTION_CLASS = "class"
SECTION_AVERAGE = "average"
SECTION_LOOKUP = "lookup"
SECTION_REMAPPED = "lookup_remapped"
SECTION_DIFF_LOOKUP = "diff_lookup"
SECTION_DIFF_REMAPPED = "diff_lookup_remapped"
SECTIONS = (SECTION_CLASS, SECTION_AVERAGE, SECTION_LOOKUP, SECTION_REMAPPED,
            SECTION_DIFF_LOOKUP, SECTION_DIFF_REMAPPED)
SECTION_TITLES = {
    SECTION_LOOKUP: "safety class by lookup",
    SECTION_REMAPPED: "safety class by lookup, remapped evaluation (ours)",
    SECTION_DIFF_LOOKUP: "trained on safety \u2212 safety class by lookup",
    SECTION_DIFF_REMAPPED: "trained on safety \u2212 lookup, remapped evaluation (ours)",
}
# Per variant v: v (the value), v_lo/v_hi (interval), v_seeds_mean/_std/_n (over seeds).
STAT_SUFFIXES = ("lo", "hi", "seeds_mean", "seeds_std", "seeds_n")
COLUMNS = ["grouping", "section", "class", "plain", "aug",
           *[f"{v}_{s}" for v in VARIANTS for s in STAT_SUFFIXES]]

METRIC_NOTE = (
    "Class AP50 [%] on bounding boxes over the test split. Values are COCO-style AP50 computed "
    "with pycocotools (101-point interpolated precision per class over the whole split), not "
    "the paper's exact averaging; \"average\" is the mean of the class rows. \"Safety class by "
    "lookup\" is the mean of the member classes' AP50 (the paper's definition); the remapped "
    "rows (ours) evaluate the predictions relabelled to safety classes against the safety "
    "ground truth. Rows are alphabetical within each grouping. "
    f"{DASH}: run missing or unfinished, or no value."
)


class ResultsError(ValueError):
    """A results.json that cannot be placed in the table; the message names the file."""


@dataclass
class Bootstrap:
    """Bootstrap settings: ``resamples`` (0: no intervals), numpy ``seed``, interval ``level``."""

    resamples: int = 1000
    seed: int = 0
    level: float = 0.95


@dataclass
class SweepResults:
    """The results.json of each expected run (None where missing) and the problems found.

    ``results``: run name -> the results of its lowest finished seed; ``seeds``: run name ->
    seed -> results of every finished seed; ``run_dirs``: run name -> seed -> folder.
    """

    sweep_dir: Path
    groupings: tuple[str, ...]
    results: dict[str, dict | None]
    problems: dict[str, str] = field(default_factory=dict)  # run name -> why it has no values
    notes: list[str] = field(default_factory=list)  # values missing inside finished runs
    seeds: dict[str, dict[int, dict]] = field(default_factory=dict)
    run_dirs: dict[str, dict[int, Path]] = field(default_factory=dict)

    @property
    def missing(self) -> list[str]:
        return [r for r, v in self.results.items() if v is None]

    def primary_seed(self, name: str) -> int | None:
        found = self.seeds.get(name) or {}
        return min(found) if found else None


def _check_results(data, path: Path, grouping: str, augment: bool) -> str | None:
    """Why ``data`` (a parsed results.json) cannot be used for this run, or None.

    Raises ResultsError when the file has no ``grouping``: it cannot be a run of the table.
    """
    if not isinstance(data, dict):
        return f"{path}: not a JSON object"
    if not isinstance(data.get("grouping"), str):
        raise ResultsError(f"{path}: no \"grouping\" key (expected {grouping!r}); rewrite it by "
                           "evaluating the run again (train_net.py --eval-only)")
    if data["grouping"] != grouping:
        return f"{path}: grouping is {data.get('grouping')!r}, the folder name says {grouping!r}"
    if "augment" in data and bool(data["augment"]) != augment:
        return f"{path}: augment is {data['augment']!r}, the folder name says {augment}"
    bbox = data.get("bbox")
    if not isinstance(bbox, dict) or not isinstance(bbox.get("per_class_AP50"), dict):
        return f"{path}: no bbox.per_class_AP50 (rerun the evaluation of this run)"
    return None


def _seed_folders(sweep_dir: Path, name: str) -> dict[int, Path]:
    """seed -> folder of run ``name``: ``name`` (seed 0) and every ``name_s<seed>`` present."""
    out = {0: sweep_dir / name}
    pattern = re.compile(rf"{re.escape(name)}_s(\d+)")
    if sweep_dir.is_dir():
        for p in sweep_dir.iterdir():
            m = pattern.fullmatch(p.name)
            if m and p.is_dir() and int(m.group(1)) > 0:
                out[int(m.group(1))] = p
    return dict(sorted(out.items()))


def _read_run(run_dir: Path, grouping: str, augment: bool) -> tuple[dict | None, str | None]:
    """(results, None) of a finished run folder, else (None, why)."""
    path = run_dir / RESULTS_FILE
    if not run_dir.is_dir():
        return None, f"{run_dir}: run folder missing (run not started)"
    if not path.is_file():
        return None, f"{run_dir}: no results.json (run unfinished)"
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        return None, f"{path}: unreadable ({e}); rerun the evaluation of this run"
    why = _check_results(data, path, grouping, augment)
    return (None, why) if why else (data, None)


def collect_results(sweep_dir: str | os.PathLike, table: ClassTable | None = None) -> SweepResults:
    """Read ``<sweep_dir>/<grouping>_{plain,aug}[_s<seed>]/results.json`` for every grouping.

    Never raises for missing, unfinished or unreadable runs: they get ``None`` and a problem
    (a seed folder without results only a note). Raises ResultsError for a results.json
    without ``grouping``.
    """
    table = table or load_class_table()
    sweep_dir = Path(sweep_dir)
    out = SweepResults(sweep_dir, table.names, {})
    for grouping in table.names:
        for variant, augment in VARIANTS.items():
            name = run_name(grouping, variant)
            out.results[name] = None
            out.seeds[name], out.run_dirs[name] = {}, {}
            why_not: dict[int, str] = {}
            folders = _seed_folders(sweep_dir, name)
            for seed, run_dir in folders.items():
                data, why = _read_run(run_dir, grouping, augment)
                if data is None:
                    why_not[seed] = why
                    continue
                out.seeds[name][seed] = data
                out.run_dirs[name][seed] = run_dir
            if out.seeds[name]:
                out.results[name] = out.seeds[name][min(out.seeds[name])]
                for seed, why in why_not.items():
                    out.notes.append(f"{seed_run_name(name, seed)} (seed {seed}) left out: {why}")
            else:
                out.problems[name] = "; ".join(why_not.values())
    return out


def _number(value) -> float:
    """A results.json value as float; None/NaN/non-numbers become NaN."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return math.nan
    return float(value)


def _lookup(data: dict | None, section: str, safety_class: str) -> float:
    if data is None:
        return math.nan
    if section == SECTION_LOOKUP:
        values = data.get("lookup_mean") or {}
    else:
        values = ((data.get("lookup_remapped") or {}).get("bbox") or {}).get("per_class_AP50") or {}
    return _number(values.get(safety_class))


def _class_value(data: dict | None, cls: str) -> float:
    return math.nan if data is None else _number(data["bbox"]["per_class_AP50"].get(cls))


# -- bootstrap samples ---------------------------------------------------------------------------
@dataclass
class _Samples:
    """Bootstrap samples of one evaluation of one run: class -> [resamples] AP50."""

    files: tuple[str, ...]  # the run's test images (sorted file names): what is resampled
    by_class: dict[str, np.ndarray]


class _Resampler:
    """Per-class AP50 samples of each run's primary seed, from its evaldata.npz (cached).

    The image resamples depend only on the sorted list of test images and the seed, so runs
    over the same test images get the same resamples (paired comparisons).
    """

    def __init__(self, sweep: SweepResults, settings: Bootstrap):
        self.sweep, self.settings = sweep, settings
        self._data: dict[str, dict | None] = {}
        self._samples: dict[tuple[str, str], _Samples | None] = {}
        self.used: set[str] = set()
        self.n_images: set[int] = set()

    def _eval_data(self, name: str) -> dict | None:
        if name in self._data:
            return self._data[name]
        self._data[name] = None
        seed = self.sweep.primary_seed(name)
        if seed is None:
            return None
        label = seed_run_name(name, seed)
        path = self.sweep.run_dirs[name][seed] / INFERENCE_DIR / EVAL_DATA_FILE
        if not path.is_file():
            self.sweep.notes.append(
                f"{label}: no {INFERENCE_DIR}/{EVAL_DATA_FILE}, so no intervals (evaluated "
                f"before they existed: python tools/reevaluate.py {path.parent.parent} --write)")
            return None
        try:
            evals = read_eval_data(path)
        except ValueError as e:
            self.sweep.notes.append(f"{label}: {e}; no intervals")
            return None
        doc = self.sweep.seeds[name][seed]
        expected = {"bbox": doc["bbox"]["per_class_AP50"],
                    "safety_bbox": ((doc.get("lookup_remapped") or {}).get("bbox") or {})
                    .get("per_class_AP50")}
        for key, values in expected.items():
            if key not in evals or not values:
                continue
            full = ap50(evals[key])[0]
            for k, cls in enumerate(evals[key].classes.tolist()):
                want = _number(values.get(cls))
                both_nan = math.isnan(want) and math.isnan(full[k])
                if not both_nan and not abs(full[k] - want) < 1e-6:
                    self.sweep.notes.append(
                        f"{label}: {path} does not match its results.json ({key} {cls}: "
                        f"{full[k]:.4f} vs {want:.4f}); no intervals (evaluate the run again)")
                    return None
        self._data[name] = evals
        return evals

    def get(self, name: str, key: str) -> _Samples | None:
        """Samples of evaluation ``key`` (bbox or safety_bbox) of run ``name``, or None."""
        if (name, key) in self._samples:
            return self._samples[(name, key)]
        evals = self._eval_data(name)
        data = None if evals is None else evals.get(key)
        out = None
        if data is not None and len(data.img_files):
            files = np.array(sorted(data.img_files.tolist()))
            counts = resample_counts(len(files), self.settings.resamples, self.settings.seed)
            values = ap50(data, counts[:, data.image_order(files)])
            out = _Samples(tuple(files.tolist()),
                           {c: values[:, k] for k, c in enumerate(data.classes.tolist())})
            self.used.add(name)
            self.n_images.add(len(files))
        self._samples[(name, key)] = out
        return out


# -- rows ----------------------------------------------------------------------------------------
Docs = Callable[[str], "dict | None"]  # grouping -> results of one variant (and seed)
Boot = Callable[[str, str], "_Samples | None"]  # (grouping, evaluation key) -> samples


@dataclass
class _Row:
    grouping: str
    section: str
    cls: str
    point: Callable[[Docs], float]
    samples: Callable[[Boot], np.ndarray | None]


def _stack(samples: _Samples | None, classes: list[str]) -> np.ndarray | None:
    if samples is None:
        return None
    return np.stack([samples.by_class.get(c, np.full(len(next(iter(samples.by_class.values()))),
                                                     np.nan)) for c in classes], axis=1)


def _diff(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
    return None if a is None or b is None else a - b


def _row_specs(table: ClassTable, grouping: str) -> list[_Row]:
    """The rows of one grouping: how to get each value from results and from samples."""
    g = grouping
    classes = sorted(table.grouping(g).classes)
    rows = []
    for cls in classes:
        rows.append(_Row(g, SECTION_CLASS, cls, lambda d, c=cls: _class_value(d(g), c),
                         lambda b, c=cls: None if b(g, "bbox") is None
                         else b(g, "bbox").by_class.get(c)))

    def average_point(d: Docs) -> float:
        vals = [v for v in (_class_value(d(g), c) for c in classes) if not math.isnan(v)]
        return float(np.mean(vals)) if vals else math.nan

    rows.append(_Row(g, SECTION_AVERAGE, "average", average_point,
                     lambda b: None if b(g, "bbox") is None
                     else nanmean_rows(_stack(b(g, "bbox"), classes))))
    if g == SAFETY or SAFETY not in table.names:
        return rows
    members = table.safety_members(g)
    safety_classes = sorted(table.grouping(SAFETY).classes)

    def lookup_samples(b: Boot, s: str) -> np.ndarray | None:
        stacked = _stack(b(g, "bbox"), members[s])
        return None if stacked is None else nanmean_rows(stacked)

    def remapped_samples(b: Boot, s: str) -> np.ndarray | None:
        samples = b(g, "safety_bbox")
        return None if samples is None else samples.by_class.get(s)

    def trained_samples(b: Boot, s: str, other: _Samples | None) -> np.ndarray | None:
        samples = b(SAFETY, "bbox")
        if samples is None or other is None or samples.files != other.files:
            return None  # unpaired: not the same test images
        return samples.by_class.get(s)

    for s in safety_classes:
        rows.append(_Row(g, SECTION_LOOKUP, s, lambda d, s=s: _lookup(d(g), SECTION_LOOKUP, s),
                         lambda b, s=s: lookup_samples(b, s)))
    for s in safety_classes:
        rows.append(_Row(g, SECTION_REMAPPED, s,
                         lambda d, s=s: _lookup(d(g), SECTION_REMAPPED, s),
                         lambda b, s=s: remapped_samples(b, s)))
    for s in safety_classes:
        rows.append(_Row(
            g, SECTION_DIFF_LOOKUP, s,
            lambda d, s=s: _class_value(d(SAFETY), s) - _lookup(d(g), SECTION_LOOKUP, s),
            lambda b, s=s: _diff(trained_samples(b, s, b(g, "bbox")), lookup_samples(b, s))))
    for s in safety_classes:
        rows.append(_Row(
            g, SECTION_DIFF_REMAPPED, s,
            lambda d, s=s: _class_value(d(SAFETY), s) - _lookup(d(g), SECTION_REMAPPED, s),
            lambda b, s=s: _diff(trained_samples(b, s, b(g, "safety_bbox")),
                                 remapped_samples(b, s))))
    return rows


def _seed_stats(sweep: SweepResults, row: _Row, variant: str) -> tuple[float, float, int]:
    """(mean, sample std, n) of the row's value over the seeds where it has one."""
    seeds = sorted(set().union(*(sweep.seeds.get(run_name(g, variant), {})
                                 for g in sweep.groupings)))
    values = []
    for seed in seeds:
        v = row.point(lambda g, s=seed: sweep.seeds.get(run_name(g, variant), {}).get(s))
        if not math.isnan(v):
            values.append(v)
    if len(values) < 2:
        return math.nan, math.nan, len(values)
    return float(np.mean(values)), float(np.std(values, ddof=1)), len(values)


def _nms_note(sweep: SweepResults) -> str:
    """What the remapped rows did after relabelling, from the runs' results.json."""
    used = {}
    for name, data in sweep.results.items():
        if data is None or data.get("grouping") == SAFETY or "lookup_remapped" not in data:
            continue
        t = _number((data.get("lookup_remapped") or {}).get("nms_thresh"))
        used[name] = None if math.isnan(t) or t <= 0 else t
    if not used:
        return ""
    values = set(used.values())
    if values == {None}:
        return "The remapped rows keep every relabelled detection (no NMS after relabelling). "
    if len(values) == 1:
        return ("The remapped rows apply class-wise NMS to the relabelled detections (box IoU > "
                f"{values.pop():g}), so one object detected as two member classes counts once. ")
    listed = ", ".join(f"{n}: {'off' if t is None else f'{t:g}'}" for n, t in used.items())
    return f"NMS after relabelling (box IoU threshold) differs between runs: {listed}. "


def table2_frame(sweep: SweepResults, table: ClassTable | None = None,
                 bootstrap: Bootstrap | None = None) -> pd.DataFrame:
    """Table 2 as a long DataFrame with the columns ``COLUMNS`` (AP50 %, NaN for no value).

    ``section`` is ``class``, ``average``, ``lookup`` (mean of members, the paper's),
    ``lookup_remapped`` (ours), ``diff_lookup`` / ``diff_lookup_remapped`` (safety run minus
    lookup, per safety class); class rows are alphabetical within each grouping. Per
    variant: ``<v>_lo``/``<v>_hi`` (bootstrap interval; NaN without evaldata.npz or with
    ``bootstrap.resamples`` 0) and ``<v>_seeds_mean``/``_std``/``_n`` (over seeds, NaN
    below two). Notes on missing values are appended to ``sweep.notes``; the metric note
    is ``frame.attrs["note"]``.
    """
    table = table or load_class_table()
    bootstrap = bootstrap if bootstrap is not None else Bootstrap()
    resampler = _Resampler(sweep, bootstrap) if bootstrap.resamples > 0 else None
    safety_classes = sorted(table.grouping(SAFETY).classes) if SAFETY in table.names else []
    records: list[dict] = []
    for grouping in sweep.groupings:
        classes = sorted(table.grouping(grouping).classes)
        runs = {v: sweep.results.get(run_name(grouping, v)) for v in VARIANTS}
        for variant, data in runs.items():
            if data is None:
                continue
            per_class = data["bbox"]["per_class_AP50"]
            name = run_name(grouping, variant)
            absent = [c for c in classes if math.isnan(_number(per_class.get(c)))]
            if absent:
                sweep.notes.append(f"{name}: no AP50 (no test objects?) for {', '.join(absent)}")
            extra = sorted(set(per_class) - set(classes))
            if extra:
                sweep.notes.append(
                    f"{name}: classes not in grouping {grouping!r} of the class table ignored: "
                    + ", ".join(extra)
                )
            if grouping != SAFETY:
                for section, key in ((SECTION_LOOKUP, "lookup_mean"),
                                     (SECTION_REMAPPED, "lookup_remapped")):
                    if all(math.isnan(_lookup(data, section, s)) for s in safety_classes):
                        sweep.notes.append(f"{name}: results.json has no {key}")
        for row in _row_specs(table, grouping):
            rec = {"grouping": grouping, "section": row.section, "class": row.cls}
            for variant in VARIANTS:
                primary = lambda g, v=variant: sweep.results.get(run_name(g, v))
                rec[variant] = row.point(primary)
                lo = hi = math.nan
                if resampler is not None and not math.isnan(rec[variant]):
                    samples = row.samples(
                        lambda g, key, v=variant: resampler.get(run_name(g, v), key))
                    if samples is not None:
                        lo, hi = interval(samples, bootstrap.level)
                mean, std, n = _seed_stats(sweep, row, variant)
                rec.update({f"{variant}_lo": lo, f"{variant}_hi": hi,
                            f"{variant}_seeds_mean": mean, f"{variant}_seeds_std": std,
                            f"{variant}_seeds_n": n if n >= 2 else math.nan})
            records.append(rec)
    frame = pd.DataFrame(records, columns=COLUMNS)
    note = METRIC_NOTE + " " + _nms_note(sweep)
    if resampler is not None and resampler.used:
        n_img = "/".join(str(n) for n in sorted(resampler.n_images))
        note += (f"[lo, hi]: {bootstrap.level:.0%} percentile bootstrap interval over the "
                 f"{n_img} test images ({bootstrap.resamples} resamples with replacement, seed "
                 f"{bootstrap.seed}; pycocotools' per-image matching re-accumulated, the model "
                 "not re-run); the differences are paired (the same image resamples for both "
                 "runs). ")
    if frame[[f"{v}_seeds_n" for v in VARIANTS]].notna().any().any():
        note += ("mean \u00b1 std (n): over n training seeds (run folders <run> = seed 0, "
                 "<run>_s<seed>); values and intervals are those of the lowest seed. ")
    frame.attrs["note"] = note.strip()
    return frame


# -- formatting ----------------------------------------------------------------------------------
def format_ap(value: float | None, missing: str = DASH, decimals: int = 2) -> str:
    """AP in percent with two decimals, rounded half up as decimal arithmetic would.

    Floats such as the mean 55.365 are stored as 55.36499..; rounding at 1e-6 first gives
    the printed value a hand calculation (and the paper) gets.
    """
    if value is None or math.isnan(value):
        return missing
    exact = Decimal(f"{value:.6f}")
    text = str(exact.quantize(Decimal(1).scaleb(-decimals), rounding=ROUND_HALF_UP))
    return "0." + "0" * decimals if text.lstrip("-") == "0." + "0" * decimals else text


def _fmt(value: float) -> str:
    return format_ap(value)


def _note(frame: pd.DataFrame) -> str:
    return frame.attrs.get("note", METRIC_NOTE)


def _has(frame: pd.DataFrame, suffix: str) -> bool:
    cols = [f"{v}_{suffix}" for v in VARIANTS]
    return all(c in frame for c in cols) and frame[cols].notna().any().any()


def _blocks(frame: pd.DataFrame) -> list[tuple[str, list[dict]]]:
    """Per grouping: (name, row records) in table order."""
    return [(g, frame[frame.grouping == g].to_dict("records"))
            for g in dict.fromkeys(frame.grouping)]


def _layout(frame: pd.DataFrame) -> list[tuple[str, list]]:
    """The paper's side-by-side layout: lines of (kind, cells per grouping).

    kind is ``class``, ``average``, or a section title line (``title:<section>``) followed
    by that section's lines. Cells are row records or None (empty).
    """
    blocks = _blocks(frame)
    lines: list[tuple[str, list]] = []
    for sec in SECTIONS:
        per_group = [[r for r in rows if r["section"] == sec] for _, rows in blocks]
        depth = max((len(p) for p in per_group), default=0)
        if depth == 0:
            continue
        if sec in SECTION_TITLES:
            lines.append((f"title:{sec}", []))
        for i in range(depth):
            lines.append((sec, [p[i] if i < len(p) else None for p in per_group]))
    return lines


def _seeds_text(rec: dict, variant: str, pm: str = " \u00b1 ") -> str:
    n = rec.get(f"{variant}_seeds_n")
    if n is None or (isinstance(n, float) and math.isnan(n)):
        return DASH
    return (f"{format_ap(rec[f'{variant}_seeds_mean'])}{pm}"
            f"{format_ap(rec[f'{variant}_seeds_std'])} ({int(n)})")


def to_markdown(frame: pd.DataFrame) -> str:
    """Table 2 in the paper's side-by-side layout as a Markdown (GFM) table.

    Interval bounds and the mean ± std over seeds get their own columns where present.
    """
    groups = [g for g, _ in _blocks(frame)]
    ci, seeds = _has(frame, "lo"), _has(frame, "seeds_n")
    per_variant = 1 + 2 * ci + seeds
    header, align = [], []
    for g in groups:
        header.append(g)
        align.append(":--")
        for v in VARIANTS:
            header.append(COLUMN_TITLES[v])
            if ci:
                header += ["95% lo", "95% hi"]
            if seeds:
                header.append("seeds mean \u00b1 std (n)")
            align += ["--:"] * per_variant
    width = len(header)
    out = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    for kind, cells in _layout(frame):
        if kind.startswith("title:"):
            title = SECTION_TITLES[kind.split(":", 1)[1]]
            out.append("| " + " | ".join([f"*{title}*"] + [""] * (width - 1)) + " |")
            continue
        row = []
        for c in cells:
            if c is None:
                row += [""] * (1 + 2 * per_variant)
                continue
            row.append(c["class"])
            for v in VARIANTS:
                value = _fmt(c[v])
                if kind == SECTION_AVERAGE and value != DASH:
                    value = f"**{value}**"
                row.append(value)
                if ci:
                    row += [_fmt(c[f"{v}_lo"]), _fmt(c[f"{v}_hi"])]
                if seeds:
                    row.append(_seeds_text(c, v))
        out.append("| " + " | ".join(row) + " |")
    return "\n".join(out) + "\n\n" + _note(frame) + "\n"


def _tex_escape(text: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"),
                 ("#", r"\#"), ("$", r"\$"), ("{", r"\{"), ("}", r"\}"),
                 ("<", r"\textless{}"), (">", r"\textgreater{}")):
        text = text.replace(a, b)
    return text.replace("\u2212", "$-$").replace("\u00b1", r"$\pm$")


def _tex_number(value: float, decimals: int = 2) -> str:
    text = format_ap(value, missing="--", decimals=decimals)  # "--": en dash in LaTeX
    return "$-$" + text[1:] if text.startswith("-") else text


def _tex_value(rec: dict, variant: str, bold: bool = False) -> str:
    """One cell: the value, then in small print the interval and the mean ± std over seeds."""
    text = _tex_number(rec[variant])
    if bold and text != "--":
        text = rf"\textbf{{{text}}}"
    extra = []
    lo, hi = rec.get(f"{variant}_lo", math.nan), rec.get(f"{variant}_hi", math.nan)
    if not (math.isnan(lo) or math.isnan(hi)):
        extra.append(f"[{_tex_number(lo, 1)}, {_tex_number(hi, 1)}]")
    n = rec.get(f"{variant}_seeds_n", math.nan)
    if not math.isnan(n):
        extra.append(f"{_tex_number(rec[f'{variant}_seeds_mean'], 1)}$\\pm$"
                     f"{_tex_number(rec[f'{variant}_seeds_std'], 1)}")
    if extra and text != "--":
        text += r"\,{\tiny " + r"\,".join(extra) + "}"
    return text


def to_latex(frame: pd.DataFrame, standalone: bool = True) -> str:
    """Table 2 as booktabs LaTeX; ``standalone``: a whole document, else a table environment.

    With intervals the tabular is scaled to the text width (``\\resizebox``: a document that
    ``\\input``s the fragment loads graphicx).
    """
    groups = [g for g, _ in _blocks(frame)]
    ncol = 3 * len(groups)
    wide = _has(frame, "lo") or _has(frame, "seeds_n")
    spec = "@{}" + "@{\\hspace{1.5em}}".join(["lrr"] * len(groups)) + "@{}"
    head = " & ".join(rf"\textbf{{{_tex_escape(g)}}} & {COLUMN_TITLES['plain']} & "
                      rf"{COLUMN_TITLES['aug']}" for g in groups)
    caption = _tex_escape(_tex_quotes(_note(frame))).replace("AP50", "AP$_{50}$")
    caption = caption.replace(DASH, "--")
    body = [r"\begin{table}[htbp]", r"\centering", r"\small",
            rf"\caption{{{caption}}}", r"\label{tab:class-ap50}"]
    if wide:
        body.append(r"\resizebox{\textwidth}{!}{%")
    body += [rf"\begin{{tabular}}{{{spec}}}", r"\toprule", head + r" \\", r"\midrule"]
    previous = None
    for kind, cells in _layout(frame):
        if kind.startswith("title:"):
            title = _tex_escape(SECTION_TITLES[kind.split(":", 1)[1]])
            body += [r"\midrule", rf"\multicolumn{{{ncol}}}{{@{{}}l}}{{\emph{{{title}}}}} \\"]
            previous = kind
            continue
        if kind == SECTION_AVERAGE and previous == SECTION_CLASS:
            body.append(r"\midrule")
        row = []
        for c in cells:
            if c is None:
                row += ["", "", ""]
                continue
            bold = kind == SECTION_AVERAGE
            row += [_tex_escape(c["class"]), _tex_value(c, "plain", bold),
                    _tex_value(c, "aug", bold)]
        body.append(" & ".join(row) + r" \\")
        previous = kind
    body += [r"\bottomrule", r"\end{tabular}"]
    if wide:
        body.append("}")
    body.append(r"\end{table}")
    table = "\n".join(body) + "\n"
    if not standalone:
        return table
    return ("\\documentclass{article}\n\\usepackage{booktabs}\n\\usepackage{graphicx}\n"
            "\\usepackage[margin=2cm]{geometry}\n\\begin{document}\n" + table
            + "\\end{document}\n")


def _tex_quotes(text: str) -> str:
    """Straight double quotes to LaTeX's ``...'' pairs."""
    out, opening = [], True
    for ch in text:
        if ch == "\"":
            out.append("``" if opening else "''")
            opening = not opening
        else:
            out.append(ch)
    return "".join(out)


def to_csv(frame: pd.DataFrame) -> str:
    """The long table as CSV (``COLUMNS``): values two decimals, no value as an en dash."""
    out = frame.copy()
    for col in out.columns[3:]:
        if col.endswith("_seeds_n"):
            out[col] = [DASH if math.isnan(v) else str(int(v)) for v in out[col]]
        else:
            out[col] = [format_ap(v) for v in out[col]]
    return out.to_csv(index=False)


def write_tables(sweep_dir: str | os.PathLike, out_tex: str | os.PathLike | None = None,
                 standalone: bool = True, table: ClassTable | None = None,
                 bootstrap: Bootstrap | None = None) -> dict:
    """Write Table 2 of a sweep as ``out_tex`` plus ``.md`` and ``.csv`` beside it.

    ``out_tex`` defaults to ``<sweep_dir>/table2.tex``; ``bootstrap`` defaults to
    ``Bootstrap()`` (1000 resamples, seed 0, 95%). Returns ``{"tex", "md", "csv"}``
    (paths), ``"frame"`` (the long DataFrame), ``"markdown"`` (its text), ``"problems"``
    (run name -> why it has no values) and ``"notes"`` (values missing in finished runs).
    Raises FileNotFoundError when ``sweep_dir`` does not exist and ResultsError for a
    results.json without grouping, before writing anything.
    """
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise FileNotFoundError(f"sweep folder {sweep_dir} not found; pass runs/<sweep>")
    table = table or load_class_table()
    out_tex = Path(out_tex) if out_tex is not None else sweep_dir / "table2.tex"
    sweep = collect_results(sweep_dir, table)
    frame = table2_frame(sweep, table, bootstrap)
    markdown = to_markdown(frame)
    paths = {"tex": out_tex, "md": out_tex.with_suffix(".md"), "csv": out_tex.with_suffix(".csv")}
    write_text(paths["tex"], to_latex(frame, standalone=standalone))
    write_text(paths["md"], markdown)
    write_text(paths["csv"], to_csv(frame))
    return {**paths, "frame": frame, "markdown": markdown, "problems": dict(sweep.problems),
            "notes": list(sweep.notes)}
