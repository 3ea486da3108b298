"""Table 3: each run's costmap against its ground truth, on the held-out test frames and over a
fused drive (``tools/eval_costmap.py``).

For every test frame of the sweep's dataset (the safety grouping's test split, the same images
for every run) the ground-truth semantic costmap (true masks) is built, then each run's own
semantic costmap from its saved test predictions (``<run>/inference/instances_predictions.pth``,
the final evaluation's; the finer runs' classes relabelled to safety classes by the class
table, as lookup (b) does) and the classic costmap (one margin, no detections). The figures of
:mod:`riskmap.costmap.pipeline.scoring` are pooled over frames with 95 % bootstrap intervals
over frames (one set of resamples for every map, so differences are paired). A drive (a
rendered sequence) is fused the same way from the ground truth and from each run's detections
on its images, and scored frame by frame.

Maps are :data:`SIZE_M` metres square at ``resolution`` centred on the camera (so the camera
sees 10 m ahead), with the costmap parameters given (default :class:`CostmapParams`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from pycocotools import mask as mask_util
from tqdm import tqdm

from riskmap.classes import SAFETY, load_class_table
from riskmap.config import ConfigError, read_config_file
from riskmap.costmap.fusion import FusedCostmap
from riskmap.costmap.geometry import Camera, GridSpec
from riskmap.costmap.labels import mask_box
from riskmap.costmap.params import RESOLUTION_M, CostmapParams, safety_class_names
from riskmap.costmap.pipeline.drive import fuse_maps
from riskmap.costmap.pipeline.frame import costmap_from_frame, ground_truth_frame
from riskmap.costmap.pipeline.scoring import BIN_NAMES, MapCounts, TruthMap, pooled
from riskmap.costmap.pipeline.sequence import (
    ground_truth_detector,
    path_grid,
    run_detector,
    sequence_frames,
)
from riskmap.costmap.types import CostmapFrame, Detection, FrameError, RgbdFrame
from riskmap.data.coco_builder import AnnotationFileError, read_annotation_file
from riskmap.data.datasets import discover
from riskmap.data.names import DatasetName
from riskmap.data.sequence import Sequence, find_sequences, read_sequence
from riskmap.engine.bootstrap import (
    INFERENCE_DIR,
    interval,
    resample_counts,
    resampling_problem,
)
from riskmap.engine.operating_points import OperatingPoints, run_operating_points
from riskmap.engine.predictor import RunPredictor
from riskmap.engine.run_files import CONFIG_FILE, RESULTS_FILE, run_names
from riskmap.engine.wandb_writer import init_summary_run
from riskmap.experiments.operating_points import match
from riskmap.experiments.reevaluate import PREDICTIONS_FILE, RunFolderError, saved_predictions
from riskmap.experiments.tables.formats import latex_document
from riskmap.utils.atomic import beside, write_text

SIZE_M = 20.0
CLASSIC = "classic"


class CostmapTableError(ValueError):
    """A sweep, run or frame that Table 3 cannot use; the message names the file."""


@dataclass(frozen=True)
class TestFrame:
    """A held-out frame: its image file, raw folder and stem."""

    image: Path
    raw_dir: Path
    stem: str


def sweep_runs(sweep: str | os.PathLike) -> dict[str, Path]:
    """The finished runs of a sweep folder (those with ``results.json``), in Table 2's order."""
    sweep = Path(sweep)
    if not sweep.is_dir():
        raise CostmapTableError(f"sweep folder {sweep} not found")
    runs = {n: sweep / n for n in run_names() if (sweep / n / RESULTS_FILE).is_file()}
    if not runs:
        raise CostmapTableError(f"{sweep}: no finished run (<grouping>_<plain|aug>/"
                                f"{RESULTS_FILE}); train the sweep first (tools/sweep.py)")
    return runs


def _run_config(run_dir: Path) -> dict:
    path = run_dir / CONFIG_FILE
    try:
        cfg = read_config_file(path)  # safe YAML: a Python tag is refused, never run
    except ConfigError as e:
        raise CostmapTableError(str(e)) from None
    try:
        return {"dataset": cfg["RISKMAP"]["DATASET"], "grouping": cfg["RISKMAP"]["GROUPING"],
                "test": cfg["DATASETS"]["TEST"][0]}
    except (KeyError, TypeError, IndexError) as e:
        raise CostmapTableError(f"{path}: not a run config with RISKMAP.DATASET, "
                                f"RISKMAP.GROUPING and DATASETS.TEST ({e})") from None


def sweep_dataset(runs: dict[str, Path]) -> str:
    """The one dataset (``RISKMAP.DATASET``) the sweep's runs trained on."""
    datasets_of = {_run_config(d)["dataset"] for d in runs.values()}
    if len(datasets_of) > 1:
        raise CostmapTableError(f"runs trained on several datasets "
                                f"({', '.join(sorted(datasets_of))}); a table needs one")
    return datasets_of.pop()


def sweep_datasets_root(sweep: str | os.PathLike, datasets=None):
    """Where a sweep's datasets are: ``datasets`` when given, else the sweep's own
    ``datasets/`` folder where it has one (the demo's), else None ($DETECTRON2_DATASETS or
    ./datasets, :func:`riskmap.data.datasets.datasets_root`)."""
    if datasets is not None:
        return datasets
    own = Path(sweep) / "datasets"
    return own if own.is_dir() and not os.environ.get("DETECTRON2_DATASETS") else None


def _dataset_json(name: str, root) -> dict:
    info = discover(root).get(name)
    if info is None:
        raise CostmapTableError(f"dataset {name} not found under {root or '$DETECTRON2_DATASETS'}"
                                "; pass --datasets with the folder that holds it")
    return info


def _images(info: dict) -> list[dict]:
    """The ``images`` of a dataset's annotation file (read and checked)."""
    try:
        return read_annotation_file(info["json_file"])["images"]
    except AnnotationFileError as e:
        raise CostmapTableError(str(e)) from None


def test_frames(dataset: str, root=None, limit: int | None = None) -> list[TestFrame]:
    """The safety grouping's test images of ``dataset`` (under ``root``), in file order."""
    info = _dataset_json(DatasetName(dataset, SAFETY, "test").name, root)
    images = _images(info)
    frames = []
    for img in sorted(images, key=lambda i: i["file_name"]):
        path = (Path(info["image_root"]) / img["file_name"]).resolve()
        frames.append(TestFrame(path, path.parent.parent, path.stem))
    return frames[:limit] if limit else frames


def saved_detections(run_dir: Path, frames: list[TestFrame], points: OperatingPoints,
                     root=None) -> list[list[Detection]]:
    """Per frame, the run's saved test predictions at its operating points (a detection of
    safety class c needs ``points.threshold(c)``) as detections (safety class by the class
    table; background classes dropped)."""
    cfg = _run_config(run_dir)
    path = run_dir / INFERENCE_DIR / PREDICTIONS_FILE
    try:
        preds = saved_predictions(run_dir)
    except RunFolderError as e:
        raise CostmapTableError(str(e)) from None
    info = _dataset_json(cfg["test"], root)
    id_to_file = {i["id"]: (Path(info["image_root"]) / i["file_name"]).resolve()
                  for i in _images(info)}
    by_file = {}
    for p in preds:
        f = id_to_file.get(p.get("image_id"))
        if f is None:
            raise CostmapTableError(f"{path}: image id {p.get('image_id')} is not in "
                                    f"{info['json_file']}; was the dataset rebuilt? Evaluate "
                                    "the run again")
        by_file[f] = p.get("instances", [])
    table = load_class_table()
    classes = table.grouping(cfg["grouping"]).classes
    to_safety = table.to_safety(cfg["grouping"])
    out = []
    for fr in frames:
        if fr.image not in by_file:
            raise CostmapTableError(f"{path}: no prediction for {fr.image}; evaluate the run "
                                    "on this dataset again")
        dets = []
        for inst in by_file[fr.image]:
            safety = to_safety[classes[inst["category_id"]]]
            if safety is None or inst["score"] < points.threshold(safety):
                continue
            if "segmentation" not in inst:
                raise CostmapTableError(f"{path}: predictions without masks; Table 3 needs "
                                        "Mask R-CNN runs (MODEL.MASK_ON True)")
            x, y, w, h = inst["bbox"]
            dets.append(Detection(mask_util.decode(inst["segmentation"]).astype(bool), safety,
                                  float(inst["score"]), classes[inst["category_id"]],
                                  (x, y, x + w, y + h)))
        out.append(dets)
    return out


@dataclass
class TestFrameMaps:
    """One held-out frame's maps: the frame, its camera, the ground truth's costmaps (true
    masks; ``truth.classic`` is the classic map) and each run's (``maps``), on one grid."""

    frame: TestFrame
    camera: Camera
    truth: CostmapFrame
    maps: dict[str, CostmapFrame]


def test_frame_maps(frames: list[TestFrame], detections: dict[str, list[list[Detection]]],
                    params: CostmapParams, resolution: float = RESOLUTION_M
                    ) -> Iterator[TestFrameMaps]:
    """Per frame, the ground truth's and each run's costmaps on a :data:`SIZE_M` m map at
    ``resolution`` centred on the camera (each run's detections of that frame from
    ``detections``)."""
    truth_params = params.for_ground_truth()
    for i, fr in enumerate(frames):
        try:
            camera, depth, truth_dets = ground_truth_frame(fr.raw_dir, fr.stem)
            xy = (float(camera.position[0]), float(camera.position[1]))
            grid = GridSpec.centred(*xy, SIZE_M, SIZE_M, resolution)
            gt = costmap_from_frame(truth_dets, depth, camera, params=truth_params, grid=grid)
            maps = {run: costmap_from_frame(dets[i], depth, camera, params=params, grid=grid)
                    for run, dets in detections.items()}
        except (FrameError, ValueError) as e:
            raise CostmapTableError(f"frame {fr.raw_dir / 'images' / fr.stem}.png: {e}") from None
        yield TestFrameMaps(fr, camera, gt, maps)


def frame_counts(frames: list[TestFrame], detections: dict[str, list[list[Detection]]],
                 params: CostmapParams, resolution: float = RESOLUTION_M, progress=None
                 ) -> dict[str, list[MapCounts]]:
    """Per map (``classic`` and each run of ``detections``), the counts of every frame."""
    scorer = Table3Scorer(params)
    for t in test_frame_maps(frames, detections, params, resolution):
        scorer.test_frame(t)
        if progress is not None:
            progress.update(1)
    return scorer.counts["test frames"]


# A true instance counts for the per-frame detection recall when it shows at least this many
# pixels (the demo's COCO min_area at 256 x 192: what the detector was trained to find).
RECALL_MIN_PIXELS = 144


@dataclass
class DriveFrame:
    """One frame of a fused drive: the sequence, the frame index ``k``, the fusion input from
    the ground truth (``frame``: its true detections, depth, camera, robot), the truth's fused
    map, each run's fused map (``maps``) and that run's detections of the frame."""

    seq: Sequence
    k: int
    frame: RgbdFrame
    truth: FusedCostmap
    maps: dict[str, FusedCostmap]
    detections: dict[str, list[Detection]]


# The truth's key among a fused drive's maps (a run's name is never empty).
_TRUTH = ""


def fused_drive(raw_dir: str | os.PathLike, detectors: dict, params: CostmapParams,
                resolution: float = RESOLUTION_M, max_frames: int | None = None
                ) -> Iterator[DriveFrame]:
    """A rendered drive fused frame by frame, world-fixed over its path, from its ground
    truth (``params.for_ground_truth()``) and from each detector's detections
    (``run_detector(predictor)`` of :mod:`riskmap.costmap.pipeline.sequence`), in the one
    drive loop (:func:`~riskmap.costmap.pipeline.drive.fuse_maps`); the states are live
    (valid until the next frame)."""
    seq = read_sequence(raw_dir)
    n = len(seq) if max_frames is None else min(len(seq), max_frames)
    grid = path_grid(seq.robot[:n, :2], params, resolution)
    truth = FusedCostmap(params.for_ground_truth(), grid)
    fusions = {r: FusedCostmap(params, grid) for r in detectors}
    detect = {r: (lambda k, fr, d=d: d(seq.paths(k))) for r, d in detectors.items()}
    frames = sequence_frames(seq, ground_truth_detector(seq), range(n))
    for fr, maps in fuse_maps(frames, {_TRUTH: truth, **fusions}, detect, copy=False):
        yield DriveFrame(seq, maps[_TRUTH].index, fr, truth, fusions,
                         {r: maps[r].detections for r in detectors})


def detection_recall(truth: list[Detection], dets: list[Detection],
                     classes: tuple[str, ...]) -> np.ndarray:
    """[len(classes), 2]: per safety class (true instances of at least RECALL_MIN_PIXELS
    pixels matched by a detection of their class, such instances); box IoU >= 0.5, greedy by
    score (:func:`riskmap.experiments.operating_points.match`)."""
    seen = [(mask_box(t.mask), t.safety) for t in truth
            if t.safety in classes and np.count_nonzero(t.mask) >= RECALL_MIN_PIXELS]
    _, hit = match([(d.box or mask_box(d.mask), d.safety, d.score) for d in dets], seen)
    out = np.zeros((len(classes), 2), np.int64)
    for (_, cls), h in zip(seen, hit):
        out[classes.index(cls)] += (int(h), 1)
    return out


class Table3Scorer:
    """Table 3's counts, frame by frame: :meth:`test_frame` for a held-out frame's maps,
    :meth:`drive_frame` for a fused drive's frame (with each run's detection recall);
    :meth:`frame` is the table (:func:`table3_frame` per source)."""

    def __init__(self, params: CostmapParams):
        self.params = params
        self.classes = safety_class_names()
        self.counts: dict[str, dict[str, list[MapCounts]]] = {}
        self.recall: dict[str, list[np.ndarray]] = {}

    def _add(self, source: str, name: str, counts: MapCounts) -> None:
        self.counts.setdefault(source, {}).setdefault(name, []).append(counts)

    def test_frame(self, t: TestFrameMaps) -> None:
        xy = (float(t.camera.position[0]), float(t.camera.position[1]))
        truth = TruthMap(t.truth.semantic, t.truth.obstacles, self.params, xy, self.classes)
        self._add("test frames", CLASSIC, truth.score(t.truth.classic))
        for run, m in t.maps.items():
            self._add("test frames", run, truth.score(m.semantic, m.obstacles))

    def drive_frame(self, d: DriveFrame) -> None:
        xy = (float(d.frame.camera.position[0]), float(d.frame.camera.position[1]))
        truth = TruthMap(d.truth.semantic, d.truth.obstacles(), self.params, xy, self.classes)
        self._add("fused drive", CLASSIC, truth.score(d.truth.classic))
        for run, f in d.maps.items():
            self._add("fused drive", run, truth.score(f.semantic, f.obstacles()))
            self.recall.setdefault(run, []).append(
                detection_recall(d.frame.detections, d.detections[run], self.classes))

    def frame(self, resamples: int = 1000, seed: int = 0) -> pd.DataFrame:
        parts = [table3_frame(c, source, resamples, seed,
                              self.recall if source == "fused drive" else None)
                 for source, c in self.counts.items()]
        return pd.concat(parts, ignore_index=True)


def drive_counts(raw_dirs, detectors: dict, params: CostmapParams, resolution: float = RESOLUTION_M,
                 max_frames: int | None = None, progress=None
                 ) -> tuple[dict[str, list[MapCounts]], dict[str, list[np.ndarray]]]:
    """Rendered drives (one layout folder or a list) fused from the ground truth and from each
    detector's detections, scored per frame and pooled over the drives' frames; with each
    run's per-frame detection recall (:func:`detection_recall`)."""
    raw_dirs = [raw_dirs] if isinstance(raw_dirs, (str, os.PathLike)) else list(raw_dirs)
    scorer = Table3Scorer(params)
    for raw in raw_dirs:
        for d in fused_drive(raw, detectors, params, resolution, max_frames):
            scorer.drive_frame(d)
            if progress is not None:
                progress.update(1)
    return scorer.counts["fused drive"], scorer.recall


# ---------------------------------------------------------------------------- statistics

def _series(counts: list[MapCounts]):
    """Per-frame arrays: coverage [frames, classes, bins, 2], over [frames, bins, 2],
    confusion [frames, bins, n, n] or None."""
    cov = np.stack([c.coverage for c in counts])
    over = np.stack([c.over for c in counts])
    conf = (np.stack([c.confusion for c in counts]) if counts[0].confusion is not None
            else None)
    return cov, over, conf


def lookup_pairs(maps: Iterable[str]) -> list[tuple[str, str]]:
    """(safety run, finer run) pairs of the same variant present in ``maps``."""
    maps = set(maps)
    pairs = []
    for variant in ("plain", "aug"):
        a = f"safety_{variant}"
        for finer in ("individual", "type"):
            b = f"{finer}_{variant}"
            if a in maps and b in maps:
                pairs.append((a, b))
    return pairs


def table3_frame(counts: dict[str, list[MapCounts]], source: str, resamples: int = 1000,
                 seed: int = 0, recall: dict[str, list[np.ndarray]] | None = None
                 ) -> pd.DataFrame:
    """Table 3's long DataFrame: one row per (source, map, metric, class, distance) with the
    pooled value, its 95 % bootstrap interval over frames (``lo``, ``hi``) and ``cells``.

    Metrics: ``coverage`` (per safety class), ``over_cost`` (class "-"), ``coverage_diff``
    and ``over_cost_diff`` (map "A - B", paired over the same resamples), ``confusion``
    (class "true>scored", share of the true class's obstacle cells; no interval) and, with
    ``recall`` (per run, per frame [classes, 2] counts of :func:`detection_recall`),
    ``detection_recall`` per class (distance "all").
    """
    maps = list(counts)
    n = len(counts[maps[0]])
    if n == 0:
        raise CostmapTableError(f"{source}: no frames to score")
    weights = resample_counts(n, resamples, seed) if resamples else None
    classes = counts[maps[0]][0].classes
    names = counts[maps[0]][0].names
    rows = []
    series = {m: _series(counts[m]) for m in maps}

    def add(map_name, metric, cls, b, hits, cells, diff_of=None):
        value = float(pooled(hits, cells))
        samples = pooled(hits, cells, weights) if weights is not None else None
        if diff_of is not None:
            h2, c2 = diff_of
            value -= float(pooled(h2, c2))
            if samples is not None:
                samples = samples - pooled(h2, c2, weights)
        lo, hi = interval(samples) if samples is not None else (math.nan, math.nan)
        rows.append({"source": source, "map": map_name, "metric": metric, "class": cls,
                     "distance": BIN_NAMES[b], "value": value, "lo": lo, "hi": hi,
                     "cells": int(np.asarray(cells).sum()), "frames": n})

    for m in maps:
        cov, over, conf = series[m]
        for b in range(len(BIN_NAMES)):
            for k, cls in enumerate(classes):
                add(m, "coverage", cls, b, cov[:, k, b, 0], cov[:, k, b, 1])
            add(m, "over_cost", "-", b, over[:, b, 0], over[:, b, 1])
            if conf is not None:
                total = conf[:, b].sum(axis=0)
                for i, t in enumerate(names):
                    row = total[i].sum()
                    for j, p in enumerate(names):
                        rows.append({"source": source, "map": m, "metric": "confusion",
                                     "class": f"{t}>{p}", "distance": BIN_NAMES[b],
                                     "value": float(total[i, j] / row) if row else math.nan,
                                     "lo": math.nan, "hi": math.nan, "cells": int(total[i, j]),
                                     "frames": n})
    for m, per_frame in (recall or {}).items():
        r = np.stack(per_frame)  # [frames, classes, 2]
        for k, cls in enumerate(classes):
            add(m, "detection_recall", cls, 0, r[:, k, 0], r[:, k, 1])
    for a, b_run in [*lookup_pairs(maps), *((m, CLASSIC) for m in maps if m != CLASSIC)]:
        ca, oa, _ = series[a]
        cb, ob, _ = series[b_run]
        for b in range(len(BIN_NAMES)):
            for k, cls in enumerate(classes):
                add(f"{a} - {b_run}", "coverage_diff", cls, b, ca[:, k, b, 0], ca[:, k, b, 1],
                    (cb[:, k, b, 0], cb[:, k, b, 1]))
            add(f"{a} - {b_run}", "over_cost_diff", "-", b, oa[:, b, 0], oa[:, b, 1],
                (ob[:, b, 0], ob[:, b, 1]))
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------- formats

NOTE = ("Coverage: share (%) of known cells inside a class's ground-truth margin whose cost is "
        "at least the ground truth's minus 20; over-cost: share (%) of cells free in the "
        "ground truth that cost >= 128; [lo, hi] 95 % bootstrap interval over frames. Every "
        "map keeps every obstacle the depth sees: only margins differ.")


def _fmt(row, interval_: bool = True) -> str:
    if row is None or not math.isfinite(row["value"]):
        return "–"
    v = f"{100 * row['value']:+.1f}" if row["metric"].endswith("_diff") else \
        f"{100 * row['value']:.1f}"
    if interval_ and math.isfinite(row["lo"]):
        return f"{v} [{100 * row['lo']:.1f}, {100 * row['hi']:.1f}]"
    return v


def _pick(df: pd.DataFrame, **match) -> dict | None:
    sel = df
    for k, v in match.items():
        sel = sel[sel[k] == v]
    return None if sel.empty else sel.iloc[0].to_dict()


def _main_rows(df, source, metric_cov="coverage", metric_over="over_cost", maps=None):
    sub = df[df["source"] == source]
    classes = [c for c in dict.fromkeys(sub[sub["metric"] == "coverage"]["class"])]
    maps = maps or list(dict.fromkeys(sub[sub["metric"] == metric_cov]["map"]))
    out = []
    for m in maps:
        cells = [_fmt(_pick(sub, map=m, metric=metric_cov, **{"class": c}, distance="all"))
                 for c in classes]
        cells.append(_fmt(_pick(sub, map=m, metric=metric_over, distance="all")))
        out.append([m, *cells])
    return classes, out


def to_markdown(df: pd.DataFrame) -> str:
    """Table 3 as Markdown: per source the main table, by distance, paired differences and
    the safety run's class confusion."""
    parts = []
    for source in dict.fromkeys(df["source"]):
        sub = df[df["source"] == source]
        frames = int(sub["frames"].iloc[0])
        classes, rows = _main_rows(df, source)
        head = ["map", *(f"{c} coverage" for c in classes), "over-cost"]
        parts.append(f"### Table 3, {source} ({frames} frames)\n")
        parts.append(_md_table(head, rows))
        rec = sub[sub["metric"] == "detection_recall"]
        if not rec.empty:
            def both(m, c, rec=rec, sub=sub):
                r = _fmt(_pick(rec, map=m, **{"class": c}))
                cov = _fmt(_pick(sub, map=m, metric="coverage", distance="all",
                                 **{"class": c}), False)
                return f"{r} / {cov}"

            rrows = [[m, *(both(m, c) for c in classes)] for m in dict.fromkeys(rec["map"])]
            parts.append(f"\nPer-frame detection recall / fused margin coverage ({source}; "
                         f"true instances of >= {RECALL_MIN_PIXELS} px matched by a detection "
                         "of their class, box IoU >= 0.5; the fused map's tracker and label "
                         "persistence carry margins through missed frames):\n")
            parts.append(_md_table(["map", *(f"{c} recall / coverage" for c in classes)], rrows))
        dist = [b for b in BIN_NAMES if b != "all"]
        drows = []
        for m in dict.fromkeys(sub[sub["metric"] == "coverage"]["map"]):
            for c in [*classes, "-"]:
                metric = "over_cost" if c == "-" else "coverage"
                drows.append([m, "over-cost" if c == "-" else f"{c} coverage",
                              *(_fmt(_pick(sub, map=m, metric=metric, **{"class": c},
                                           distance=d)) for d in dist)])
        parts.append(f"\nBy distance from the camera ({source}):\n")
        parts.append(_md_table(["map", "figure", *dist], drows))
        _, diff_rows = _main_rows(df, source, "coverage_diff", "over_cost_diff")
        if diff_rows:
            parts.append(f"\nPaired differences ({source}; safety-trained − lookup (b) from "
                         "the finer run, and each map − classic):\n")
            parts.append(_md_table(["difference", *(f"{c} coverage" for c in classes),
                                    "over-cost"], diff_rows))
        run = next((m for m in ("safety_plain", "safety_aug")
                    if not sub[(sub["map"] == m) & (sub["metric"] == "confusion")].empty), None)
        if run:
            conf = sub[(sub["map"] == run) & (sub["metric"] == "confusion") &
                       (sub["distance"] == "all")]
            names = list(dict.fromkeys(c.split(">")[0] for c in conf["class"]))
            crow = [[t, *(_fmt(_pick(conf, **{"class": f"{t}>{p}"}), False) for p in names)]
                    for t in names]
            parts.append(f"\nClass of obstacle cells, {run} ({source}; rows: ground truth, "
                         "% of its cells):\n")
            parts.append(_md_table(["true \\ scored", *names], crow))
        parts.append("")
    parts.append(NOTE)
    return "\n".join(parts) + "\n"


def _md_table(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _tex(s: str) -> str:
    return (s.replace("_", r"\_").replace("–", "--").replace(" - ", " $-$ ")
            .replace("−", "$-$"))


def tex_number(value: float, signed: bool = False, digits: int = 1) -> str:
    """A figure for LaTeX: a true minus sign (``$-$``), ``+`` before a positive difference
    with ``signed``, and ``0.0``, never ``-0.0``, for what rounds to zero; ``--`` for none."""
    if value is None or not math.isfinite(value):
        return "--"
    text = f"{value:.{digits}f}"
    if float(text) == 0:
        return f"{0:.{digits}f}"
    if text.startswith("-"):
        return "$-$" + text[1:]
    return ("+" if signed else "") + text


def same_figures(a: dict | None, b: dict | None) -> bool:
    """Whether two table figures (``value``, ``lo``, ``hi``; None: absent) print the same:
    equal to 1e-12, or both not finite."""
    if a is None or b is None:
        return a is b
    return all((not math.isfinite(a[k]) and not math.isfinite(b[k]))
               or math.isclose(a[k], b[k], rel_tol=0, abs_tol=1e-12)
               for k in ("value", "lo", "hi"))


def classic_twins(df: pd.DataFrame, source: str) -> list[str]:
    """The maps of ``source`` whose every figure of the main table (each class's coverage
    and the over-cost, over all distances, value and interval) equals the classic map's:
    the LaTeX table folds them into the classic row."""
    sub = df[(df["source"] == source) & (df["distance"] == "all")]
    classes = list(dict.fromkeys(sub[sub["metric"] == "coverage"]["class"]))
    maps = [m for m in dict.fromkeys(sub[sub["metric"] == "coverage"]["map"]) if m != CLASSIC]
    if _pick(sub, map=CLASSIC, metric="coverage") is None:
        return []

    def figures(m):
        return [*(_pick(sub, map=m, metric="coverage", **{"class": c}) for c in classes),
                _pick(sub, map=m, metric="over_cost")]

    classic = figures(CLASSIC)
    return [m for m in maps if all(same_figures(a, b) for a, b in zip(figures(m), classic))]


def latex_label(source: str) -> str:
    """Table 3's ``\\label`` per source: ``tab:costmap-test-frames``,
    ``tab:costmap-fused-drive``."""
    return "tab:costmap-" + "-".join(source.split())


def _tex_rows(df, source, metric_cov, metric_over, maps, signed) -> list[str]:
    """Per map a row of values and under it a ``\\scriptsize`` row of their intervals."""
    sub = df[(df["source"] == source) & (df["distance"] == "all")]
    classes = list(dict.fromkeys(df[(df["source"] == source)
                                    & (df["metric"] == "coverage")]["class"]))
    out = []
    for m, name in maps:
        picks = [*(_pick(sub, map=m, metric=metric_cov, **{"class": c}) for c in classes),
                 _pick(sub, map=m, metric=metric_over)]
        vals = [tex_number(100 * r["value"], signed) if r else "--" for r in picks]
        ints = [f"[{tex_number(100 * r['lo'])}, {tex_number(100 * r['hi'])}]"
                if r and math.isfinite(r["lo"]) else "" for r in picks]
        out.append(" & ".join([name, *vals]) + r" \\")
        if any(ints):
            out.append(" & ".join(["", *(rf"{{\scriptsize {i}}}" for i in ints)]) + r" \\")
    return out


def _head_cell(text: str) -> str:
    return r"\begin{tabular}[b]{@{}c@{}}" + text + r"\end{tabular}"


def to_latex(df: pd.DataFrame, standalone: bool = True) -> str:
    """Table 3 as LaTeX (booktabs): per source a ``table*`` with the main figures per map
    and the paired differences, each value's 95 % interval under it in ``\\scriptsize``,
    true minus signs, a ``\\label`` (:func:`latex_label`) and a caption defining every
    figure. Maps whose every figure equals the classic map's (:func:`classic_twins`) share
    its row, marked ``classic$^{*}$`` and named in the caption; their differences to it
    (all zero) are left out. ``standalone``: a whole document, else the floats only
    (``--fragment``, to ``\\input`` in a paper)."""
    body = []
    for source in dict.fromkeys(df["source"]):
        sub = df[df["source"] == source]
        classes = list(dict.fromkeys(sub[sub["metric"] == "coverage"]["class"]))
        frames = int(sub["frames"].iloc[0])
        twins = classic_twins(df, source)
        same = {CLASSIC, *twins}
        maps = [m for m in dict.fromkeys(sub[sub["metric"] == "coverage"]["map"])
                if m not in twins]
        named = [(m, _tex(m) + (r"$^{*}$" if m == CLASSIC and twins else "")) for m in maps]
        diffs = [m for m in dict.fromkeys(sub[sub["metric"] == "coverage_diff"]["map"])
                 if not set(m.split(" - ")) <= same]
        caption = (
            rf"Costmap against its ground truth, {_tex(source)} ({frames} frames). "
            r"Coverage: share (\%) of the known cells inside a safety class's ground-truth "
            r"margin whose cost is at least the ground truth's minus 20; over-cost: share (\%) "
            r"of the cells free in the ground truth that cost $\geq$128. Below each value, its "
            r"95\,\% bootstrap interval over frames. Differences ``A $-$ B'' (percentage "
            r"points) are paired on the same resamples: each safety-trained run against the "
            r"lookup from the finer run of the same variant, and each map against classic (one "
            r"margin, no detections). Every map keeps every obstacle the depth sees: only the "
            r"margins differ.")
        if twins:
            caption += (r" $^{*}$classic = " + ", ".join(_tex(m) for m in twins)
                        + r": every figure of these maps equals the classic map's, so they "
                        r"share its row; their differences to it, all zero, are left out.")
        ncol = len(classes) + 2
        body += [r"\begin{table*}[t]", r"\centering", r"\small",
                 rf"\caption{{{caption}}}", rf"\label{{{latex_label(source)}}}",
                 r"\setlength{\tabcolsep}{4pt}",
                 r"\begin{tabular}{@{}l" + "c" * (ncol - 1) + "@{}}", r"\toprule",
                 " & ".join(["map", *(_head_cell(rf"{_tex(c)}\\coverage") for c in classes),
                             _head_cell("over-\\\\cost")]) + r" \\", r"\midrule"]
        body += _tex_rows(df, source, "coverage", "over_cost", named, False)
        if diffs:
            body.append(r"\midrule")
            body += _tex_rows(df, source, "coverage_diff", "over_cost_diff",
                              [(m, _tex(m)) for m in diffs], True)
        body += [r"\bottomrule", r"\end{tabular}", r"\end{table*}"]
    floats = "\n".join(body) + "\n"
    return latex_document(floats, margin="1.5cm") if standalone else floats


def table3_outputs(tex_path: str | os.PathLike) -> list[Path]:
    """The Markdown and CSV written beside Table 3's LaTeX file; CostmapTableError when one
    of them would be the LaTeX file itself (checked before the evaluation)."""
    try:
        return beside(tex_path, ".md", ".csv")
    except ValueError as e:
        raise CostmapTableError(str(e)) from None


def write_table3(df: pd.DataFrame, tex_path: str | os.PathLike,
                 standalone: bool = True) -> dict[str, Path]:
    """Table 3 as LaTeX at ``tex_path`` (``standalone``: a whole document, else the floats
    alone), Markdown and CSV beside it (each written atomically)."""
    tex = Path(tex_path)
    md, csv = table3_outputs(tex)
    write_text(csv, df.to_csv(index=False))
    write_text(md, to_markdown(df))
    write_text(tex, to_latex(df, standalone))
    return {"tex": tex, "md": md, "csv": csv}


def log_table3(run, df: pd.DataFrame) -> None:
    """Log Table 3's long DataFrame into a wandb run as ``table3``."""
    import wandb

    def cell(v):
        if isinstance(v, float) and math.isnan(v):
            return None
        return v.item() if hasattr(v, "item") else v

    data = [[cell(v) for v in row] for row in df.itertuples(index=False)]
    run.log({"table3": wandb.Table(columns=[str(c) for c in df.columns], data=data)})
    run.summary["table3_note"] = NOTE


# ---------------------------------------------------------------------------- the sweep

def add_pass_arguments(p) -> None:
    """The options of :func:`sweep_passes`' CLIs (``tools/eval_costmap.py``,
    ``tools/eval_navigation.py``): the datasets, drives, costmap parameters, score threshold,
    resolution, frame limit, bootstrap, wandb and quiet; checked by :func:`check_pass_arguments`."""
    p.add_argument("--datasets", default=None,
                   help="folder holding the dataset (default: <sweep>/datasets when it holds "
                        "it, else $DETECTRON2_DATASETS or ./datasets)")
    p.add_argument("--drive", type=Path, nargs="+", default=None,
                   help="rendered drives to fuse (layout folders with sequence.json, or a "
                        "tools/render_dataset.py --sequence --scenario render's folder)")
    p.add_argument("--drive-runs", nargs="+", default=None, metavar="RUN",
                   help="runs that detect on the drives (default: every finished run)")
    p.add_argument("--params", default=None, help="costmap parameter YAML (or a Nav2 file)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="costmap parameter override, e.g. labels.method=mask")
    p.add_argument("--score-thresh", type=float, default=None,
                   help="one score threshold for every class (default: each run's operating "
                        "points, tools/choose_operating_points.py, else 0.5)")
    p.add_argument("--resolution", type=float, default=RESOLUTION_M, help="cell size in m")
    p.add_argument("--max-frames", type=int, default=None, help="the first N frames only")
    p.add_argument("--bootstrap", type=int, default=1000, metavar="N",
                   help="frame resamples of the intervals (0: none)")
    p.add_argument("--bootstrap-seed", type=int, default=0, metavar="S")
    p.add_argument("--wandb", action="store_true",
                   help="also log the table into the sweep's wandb summary run")
    p.add_argument("--quiet", action="store_true", help="do not print the Markdown table")


def log_into_summary(sweep: str | os.PathLike, log, key: str) -> str:
    """Call ``log(run)`` with the sweep's wandb summary run (started or resumed, then
    finished); the line saying where ``key`` went."""
    run = init_summary_run(sweep)
    try:
        log(run)
        return f"wandb: {key} logged into run {run.id} of group {run.group}"
    finally:
        run.finish()


def check_pass_arguments(args) -> str | None:
    """What is wrong with :func:`add_pass_arguments`' values (a message), or None."""
    if args.score_thresh is not None and not 0 <= args.score_thresh <= 1:
        return "--score-thresh must be in [0, 1]"
    if not 0 < args.resolution < math.inf:
        return "--resolution must be > 0 m"
    bad = resampling_problem(args.bootstrap, args.bootstrap_seed)
    if bad:
        return bad
    if args.bootstrap < 0 or (args.max_frames is not None and args.max_frames < 1):
        return "--bootstrap must be >= 0 and --max-frames >= 1"
    return None


def drive_folders(drives) -> list[Path]:
    """Every drive (layout folder with ``sequence.json``) of ``drives``: layout folders, or
    render folders holding several (a ``--scenario`` render), in the order given."""
    out: list[Path] = []
    for d in [drives] if isinstance(drives, (str, os.PathLike)) else list(drives):
        out += find_sequences(d)
    return out


def sweep_passes(sweep: str | os.PathLike, scorers: list, *,
                 params: CostmapParams | None = None, datasets=None, drive=None,
                 score_thresh: float | None = None, resolution: float = RESOLUTION_M,
                 max_frames: int | None = None, drive_runs: Iterable[str] | None = None,
                 test: bool = True) -> None:
    """One pass over a sweep's held-out test frames (with ``test``) and its rendered drives,
    handing each frame's maps to every scorer (``test_frame(TestFrameMaps)``,
    ``drive_frame(DriveFrame)``): Table 3 and Table 4 share the maps.

    Each run's detections are taken at its operating points, or at ``score_thresh`` for
    every class when given (:func:`~riskmap.engine.operating_points.run_operating_points`);
    ``drive`` is one or more drives (:func:`drive_folders`), ``drive_runs`` (default every
    run) the runs that detect on them. Everything is checked before the first frame."""
    params = CostmapParams() if params is None else params
    runs = sweep_runs(sweep)
    chosen = list(runs) if drive_runs is None else list(drive_runs)
    unknown = [r for r in chosen if r not in runs]
    if unknown:  # before any work
        raise CostmapTableError(f"--drive-runs {' '.join(unknown)}: not a finished run of "
                                f"{sweep}; valid: {', '.join(runs)}")
    drives = drive_folders(drive) if drive is not None else []
    points = {name: run_operating_points(d, score_thresh) for name, d in runs.items()}
    if test:
        datasets = sweep_datasets_root(sweep, datasets)
        frames = test_frames(sweep_dataset(runs), datasets, max_frames)
        dets = {name: saved_detections(d, frames, points[name], datasets)
                for name, d in runs.items()}
        with tqdm(total=len(frames), desc="test frames", unit="frame") as bar:
            for t in test_frame_maps(frames, dets, params, resolution):
                for s in scorers:
                    s.test_frame(t)
                bar.update(1)
    if drives:
        detectors = {r: run_detector(RunPredictor(runs[r], operating_points=points[r]))
                     for r in chosen}
        with tqdm(desc="fused drives", unit="frame") as bar:
            for raw in drives:
                for d in fused_drive(raw, detectors, params, resolution, max_frames):
                    for s in scorers:
                        s.drive_frame(d)
                    bar.update(1)


def evaluate_sweep(sweep: str | os.PathLike, *, params: CostmapParams | None = None,
                   datasets=None, drive=None, score_thresh: float | None = None,
                   resolution: float = RESOLUTION_M, max_frames: int | None = None,
                   resamples: int = 1000, seed: int = 0,
                   drive_runs: Iterable[str] | None = None) -> pd.DataFrame:
    """Table 3 of a sweep's finished runs: the held-out test frames (source
    ``test frames``) and, with ``drive`` (rendered sequences: :func:`drive_folders`), the
    fused drives pooled frame by frame (source ``fused drive``) with ``drive_runs`` (default
    every run) detecting on their images (:func:`sweep_passes`)."""
    params = CostmapParams() if params is None else params
    scorer = Table3Scorer(params)
    sweep_passes(sweep, [scorer], params=params, datasets=datasets, drive=drive,
                 score_thresh=score_thresh, resolution=resolution, max_frames=max_frames,
                 drive_runs=drive_runs)
    return scorer.frame(resamples, seed)
