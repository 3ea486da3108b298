"""Reading and checking a sweep's run results: ``<sweep>/<grouping>_{plain,aug}[_s<seed>]/``.

A sweep folder holds one folder per run, ``<sweep>/<grouping>_{plain,aug}/``, and a run is
finished when its ``results.json`` exists (AP values in percent, 0-100, ``null`` for NaN).
Runs trained with other seeds are ``<run>_s<seed>/`` beside ``<run>/`` (see
``tools/sweep.py --seeds``); the values of a run are those of its lowest finished seed
(``<run>/`` itself, seed 0, where finished).

Missing, unfinished and unreadable runs are reported as problems; a partial sweep never
raises. A ``results.json`` without its ``grouping``, or with an AP value that is neither
``null`` nor a finite number (a string, ``NaN``, ``Infinity``), raises ResultsError naming the
file and the key (bad input, not a partial sweep: such a value would shift the averages).
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from riskmap.classes import ClassTable, load_class_table
from riskmap.engine.run_files import RESULTS_FILE, SWEEP_FILE, VARIANTS, run_name, seed_run_name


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


# The AP entries of a results.json (riskmap.engine.evaluation.build_results): per task its
# summary values and per-class AP50s, the same under lookup_remapped, and lookup_mean.
AP_TASKS = ("bbox", "segm")
AP_SUMMARY_KEYS = ("AP", "AP50", "AP75")


def _ap_values(data: dict):
    """(dotted key, value) of every AP value of a results.json document."""
    for prefix, node in [("", data), ("lookup_remapped.", data.get("lookup_remapped"))]:
        if not isinstance(node, dict):
            continue
        for task in AP_TASKS:
            entry = node.get(task)
            if not isinstance(entry, dict):
                continue
            for key in AP_SUMMARY_KEYS:
                if key in entry:
                    yield f"{prefix}{task}.{key}", entry[key]
            per_class = entry.get("per_class_AP50")
            if isinstance(per_class, dict):
                for cls, v in per_class.items():
                    yield f"{prefix}{task}.per_class_AP50.{cls}", v
    if isinstance(data.get("lookup_mean"), dict):
        for cls, v in data["lookup_mean"].items():
            yield f"lookup_mean.{cls}", v
    remapped = data.get("lookup_remapped")
    if isinstance(remapped, dict) and "nms_thresh" in remapped:
        yield "lookup_remapped.nms_thresh", remapped["nms_thresh"]


def check_ap_values(data: dict, path: Path, classes=None) -> None:
    """ResultsError naming ``path`` and the key of the first AP value that is neither null
    (an AP that is not defined) nor a finite number in 0..100 (percent), or (with
    ``classes``, the run's grouping's) of a per-class AP50 of a class not in it."""
    for key, v in _ap_values(data):
        if v is None:
            continue
        high = 1.0 if key.endswith("nms_thresh") else 100.0  # an IoU, not an AP
        if (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                or not 0.0 <= v <= high):
            raise ResultsError(
                f"{path}: {key} is {json.dumps(v)[:40]}, not a finite number in 0..{high:g} or "
                "null (AP values are numbers in percent, null where undefined); rewrite the "
                "file by evaluating the run again (train_net.py --eval-only, or "
                "tools/reevaluate.py --write) or fix the value")
    for task in AP_TASKS if classes is not None else ():
        per_class = (data.get(task) or {}).get("per_class_AP50") if isinstance(
            data.get(task), dict) else None
        stray = [c for c in per_class or {} if c not in classes]
        if stray:
            raise ResultsError(f"{path}: {task}.per_class_AP50.{stray[0]}: not a class of "
                               f"grouping {data.get('grouping')!r} ({', '.join(classes)}); "
                               "evaluate the run again (train_net.py --eval-only)")


def _check_results(data, path: Path, grouping: str, augment: bool, classes=None
                   ) -> str | None:
    """Why ``data`` (a parsed results.json) cannot be used for this run, or None.

    Raises ResultsError when the file has no ``grouping`` (it cannot be a run of the table)
    or holds an AP value that is not a finite number or null (:func:`check_ap_values`).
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
    check_ap_values(data, path, classes)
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


def _read_run(run_dir: Path, grouping: str, augment: bool, classes=None
              ) -> tuple[dict | None, str | None]:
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
    why = _check_results(data, path, grouping, augment, classes)
    return (None, why) if why else (data, None)


def collect_results(sweep_dir: str | os.PathLike, table: ClassTable | None = None) -> SweepResults:
    """Read ``<sweep_dir>/<grouping>_{plain,aug}[_s<seed>]/results.json`` for every grouping.

    Never raises for missing, unfinished or unreadable runs: they get ``None`` and a problem
    (a seed folder without results only a note). Raises ResultsError for a results.json
    without ``grouping``.
    """
    table = table or load_class_table()
    sweep_dir = Path(sweep_dir)
    expected = [run_name(g, v) for g in table.names for v in VARIANTS]
    if sweep_dir.is_dir() and not (sweep_dir / SWEEP_FILE).is_file() and not any(
            (sweep_dir / n).is_dir() or any(sweep_dir.glob(f"{n}_s*")) for n in expected):
        raise ResultsError(
            f"{sweep_dir} holds none of Table 2's run folders ({', '.join(expected)}); pass the "
            "sweep folder that tools/sweep.py wrote (runs/<sweep>), not a dataset or render folder")
    out = SweepResults(sweep_dir, table.names, {})
    for grouping in table.names:
        for variant, augment in VARIANTS.items():
            name = run_name(grouping, variant)
            out.results[name] = None
            out.seeds[name], out.run_dirs[name] = {}, {}
            why_not: dict[int, str] = {}
            folders = _seed_folders(sweep_dir, name)
            for seed, run_dir in folders.items():
                data, why = _read_run(run_dir, grouping, augment,
                                      table.grouping(grouping).classes)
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
