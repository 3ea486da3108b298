"""Table 2's rows as a long DataFrame (``table2_frame``): values, intervals, seed statistics.

The table reads, per grouping of the class table, the bbox AP50 of every class with the plain
and the augmented run side by side, the average (mean of the class rows) and, for every grouping
but ``safety``, the "safety class by lookup" rows: the paper's mean of the member classes'
AP50 (``lookup_mean``) and our remapped evaluation (``lookup_remapped``), then per safety
class the differences "trained on safety - looked up". Rows are sorted alphabetically within
each grouping, as in the paper's Table 2. Runs trained with other seeds add the mean and
standard deviation over seeds. Missing runs, unfinished runs and missing values are NaN (an
en dash in the outputs).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from riskmap.classes import SAFETY, ClassTable, load_class_table
from riskmap.engine.bootstrap import interval, nanmean_rows
from riskmap.engine.run_files import VARIANTS, run_name
from riskmap.experiments.tables.resampling import _diff, _Resampler, _Samples, _stack
from riskmap.experiments.tables.results import Bootstrap, SweepResults, _number

DASH = "\u2013"  # en dash: no value (missing/unfinished run, or no test instances)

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


# Table 2 of boxes (the paper's) or of masks: the results.json task its values come from.
TASKS = ("bbox", "segm")
TASK_NOTES = {"bbox": "on bounding boxes", "segm": "on instance masks"}


def _lookup(data: dict | None, section: str, safety_class: str, task: str = "bbox",
            members: tuple[str, ...] = ()) -> float:
    if data is None:
        return math.nan
    if section == SECTION_LOOKUP:
        if task != "bbox":  # results.json's lookup_mean is the boxes'; the same mean here
            vals = [v for v in (_class_value(data, c, task) for c in members)
                    if not math.isnan(v)]
            return float(np.mean(vals)) if vals else math.nan
        values = data.get("lookup_mean") or {}
    else:
        values = ((data.get("lookup_remapped") or {}).get(task) or {}).get("per_class_AP50") or {}
    return _number(values.get(safety_class))


def _class_value(data: dict | None, cls: str, task: str = "bbox") -> float:
    if data is None:
        return math.nan
    return _number(((data.get(task) or {}).get("per_class_AP50") or {}).get(cls))


Docs = Callable[[str], "dict | None"]  # grouping -> results of one variant (and seed)
Boot = Callable[[str, str], "_Samples | None"]  # (grouping, evaluation key) -> samples


@dataclass
class _Row:
    grouping: str
    section: str
    cls: str
    point: Callable[[Docs], float]
    samples: Callable[[Boot], np.ndarray | None]


def _row_specs(table: ClassTable, grouping: str, task: str = "bbox") -> list[_Row]:
    """The rows of one grouping: how to get each value from results and from samples."""
    g = grouping
    remapped = f"safety_{task}"
    classes = sorted(table.grouping(g).classes)
    rows = []
    for cls in classes:
        rows.append(_Row(g, SECTION_CLASS, cls, lambda d, c=cls: _class_value(d(g), c, task),
                         lambda b, c=cls: None if b(g, task) is None
                         else b(g, task).by_class.get(c)))

    def average_point(d: Docs) -> float:
        vals = [v for v in (_class_value(d(g), c, task) for c in classes)
                if not math.isnan(v)]
        return float(np.mean(vals)) if vals else math.nan

    rows.append(_Row(g, SECTION_AVERAGE, "average", average_point,
                     lambda b: None if b(g, task) is None
                     else nanmean_rows(_stack(b(g, task), classes))))
    if g == SAFETY or SAFETY not in table.names:
        return rows
    members = table.safety_members(g)
    safety_classes = sorted(table.grouping(SAFETY).classes)

    def lookup_samples(b: Boot, s: str) -> np.ndarray | None:
        stacked = _stack(b(g, task), members[s])
        return None if stacked is None else nanmean_rows(stacked)

    def remapped_samples(b: Boot, s: str) -> np.ndarray | None:
        samples = b(g, remapped)
        return None if samples is None else samples.by_class.get(s)

    def trained_samples(b: Boot, s: str, other: _Samples | None) -> np.ndarray | None:
        samples = b(SAFETY, task)
        if samples is None or other is None or samples.files != other.files:
            return None  # unpaired: not the same test images
        return samples.by_class.get(s)

    for s in safety_classes:
        rows.append(_Row(g, SECTION_LOOKUP, s,
                         lambda d, s=s: _lookup(d(g), SECTION_LOOKUP, s, task, members[s]),
                         lambda b, s=s: lookup_samples(b, s)))
    for s in safety_classes:
        rows.append(_Row(g, SECTION_REMAPPED, s,
                         lambda d, s=s: _lookup(d(g), SECTION_REMAPPED, s, task),
                         lambda b, s=s: remapped_samples(b, s)))
    for s in safety_classes:
        rows.append(_Row(
            g, SECTION_DIFF_LOOKUP, s,
            lambda d, s=s: (_class_value(d(SAFETY), s, task)
                            - _lookup(d(g), SECTION_LOOKUP, s, task, members[s])),
            lambda b, s=s: _diff(trained_samples(b, s, b(g, task)), lookup_samples(b, s))))
    for s in safety_classes:
        rows.append(_Row(
            g, SECTION_DIFF_REMAPPED, s,
            lambda d, s=s: (_class_value(d(SAFETY), s, task)
                            - _lookup(d(g), SECTION_REMAPPED, s, task)),
            lambda b, s=s: _diff(trained_samples(b, s, b(g, remapped)),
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
                 bootstrap: Bootstrap | None = None, task: str = "bbox") -> pd.DataFrame:
    """Table 2 as a long DataFrame with the columns ``COLUMNS`` (AP50 %, NaN for no value).

    ``section`` is ``class``, ``average``, ``lookup`` (mean of members, the paper's),
    ``lookup_remapped`` (ours), ``diff_lookup`` / ``diff_lookup_remapped`` (safety run minus
    lookup, per safety class); class rows are alphabetical within each grouping. Per
    variant: ``<v>_lo``/``<v>_hi`` (bootstrap interval; NaN without evaldata.npz or with
    ``bootstrap.resamples`` 0) and ``<v>_seeds_mean``/``_std``/``_n`` (over seeds, NaN
    below two). ``task``: ``bbox`` (the paper's) or ``segm`` (mask AP50). Notes on missing
    values are appended to ``sweep.notes``; the metric note is ``frame.attrs["note"]``.
    """
    if task not in TASKS:
        raise ValueError(f"task must be one of {', '.join(TASKS)}, got {task!r}")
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
        for row in _row_specs(table, grouping, task):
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
    note = METRIC_NOTE.replace(TASK_NOTES["bbox"], TASK_NOTES[task]) + " " + _nms_note(sweep)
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
    frame.attrs["task"] = task
    return frame
