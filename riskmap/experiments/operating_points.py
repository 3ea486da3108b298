"""Risk-aware operating points: each safety class's score threshold, chosen on the validation
split (never used by Table 2, 3 or 4) by an asymmetric cost, and the coverage / over-cost a
costmap gets along the thresholds (``tools/choose_operating_points.py``).

Criterion. On the ``<dataset>_safety_val`` images the run detects with a low threshold; its
detections (the finer runs' classes looked up to safety classes) are matched to the true
instances of the same safety class greedily by score (box IoU >= :data:`MATCH_IOU`, COCO's
rule), so a detection's match does not depend on the threshold. At threshold ``t`` of class
``c``: misses ``FN(t)`` (true instances without a match >= t) and false detections ``FP(t)``
(unmatched detections >= t) cost ``C_miss(c)·FN(t) + C_false(c)·FP(t)``; the lowest-cost
``t`` of :data:`THRESHOLDS` wins (ties: the higher). A missed person costs more than a false
one (:data:`COSTS`: 5 : 1 for people, 2 : 1 for dynamic obstacles, 1 : 1 for static ones),
i.e. the Bayes decision that keeps a detection when its chance of being right exceeds
``C_false / (C_false + C_miss)``: 1/6 for a person, 1/3 for a pallet or door, 1/2 for a rack.
A class without a true instance on the split keeps the default (0.5).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from riskmap.classes import SAFETY
from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.params import RESOLUTION_M, CostmapParams, safety_class_names
from riskmap.costmap.pipeline.frame import (
    costmap_from_frame,
    detections_from_run,
    ground_truth_frame,
    read_image,
)
from riskmap.costmap.pipeline.scoring import TruthMap, pooled
from riskmap.data.coco_builder import AnnotationFileError, read_annotation_file
from riskmap.data.datasets import discover
from riskmap.data.names import DatasetName
from riskmap.engine.operating_points import (
    DEFAULT_SCORE,
    OperatingPoints,
    write_operating_points,
)
from riskmap.engine.predictor import RunPredictor
from riskmap.utils.atomic import atomic_path
from riskmap.utils.colors import safety_colors

MATCH_IOU = 0.5
# (cost of a miss, cost of a false detection) per safety class; other classes 1 : 1.
COSTS = {"human": (5.0, 1.0), "dynamic": (2.0, 1.0), "static": (1.0, 1.0)}
THRESHOLDS = tuple(float(t) for t in np.round(np.arange(0.05, 0.951, 0.05), 2))
# The model keeps detections down to this score for the choice (below every candidate).
LOW_SCORE = 0.05
# Thresholds of the coverage / over-cost figure (fewer: each is a costmap per frame).
CURVE_THRESHOLDS = tuple(float(t) for t in np.round(np.arange(0.05, 0.951, 0.1), 2))


class OperatingPointError(ValueError):
    """A run or dataset that operating points cannot be chosen on; names the file."""


@dataclass(frozen=True)
class ValImage:
    """A validation image: its file, raw folder, stem and true (box XYXY px, safety) pairs."""

    image: Path
    raw_dir: Path
    stem: str
    truth: list[tuple[tuple[float, float, float, float], str]]


def val_images(dataset: str, root=None) -> list[ValImage]:
    """The safety grouping's validation images of ``dataset`` with their true boxes."""
    name = DatasetName(dataset, SAFETY, "val").name
    info = discover(root).get(name)
    if info is None:
        raise OperatingPointError(f"dataset {name} not found under {root or '$DETECTRON2_DATASETS'}"
                                  "; pass --datasets with the folder that holds it")
    try:
        coco = read_annotation_file(info["json_file"])
    except AnnotationFileError as e:
        raise OperatingPointError(str(e)) from None
    if not coco["images"]:
        raise OperatingPointError(f"{info['json_file']}: the validation split is empty; build "
                                  "the dataset with validation images (tools/build_coco.py "
                                  "--split TRAIN,VAL,TEST with VAL > 0)")
    names = {c["id"]: c["name"] for c in coco["categories"]}
    truth: dict[int, list] = {i["id"]: [] for i in coco["images"]}
    for a in coco["annotations"]:
        x, y, w, h = a["bbox"]
        truth[a["image_id"]].append(((x, y, x + w, y + h), names[a["category_id"]]))
    out = []
    for img in sorted(coco["images"], key=lambda i: i["file_name"]):
        path = (Path(info["image_root"]) / img["file_name"]).resolve()
        out.append(ValImage(path, path.parent.parent, path.stem, truth[img["id"]]))
    return out


def box_iou(a, b) -> float:
    """IoU of two XYXY boxes (pixels)."""
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    if w <= 0 or h <= 0:
        return 0.0
    inter = w * h
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def match_detections(dets: list[tuple[tuple, str, float]], truth: list[tuple[tuple, str]]
                     ) -> list[bool]:
    """Per detection (box, safety, score) whether it matches a true instance of its class:
    greedily by descending score, each true instance once, box IoU >= MATCH_IOU."""
    return match(dets, truth)[0]


def match(dets: list[tuple[tuple, str, float]], truth: list[tuple[tuple, str]]
          ) -> tuple[list[bool], list[bool]]:
    """(per detection, per true instance) whether matched, as :func:`match_detections`."""
    order = sorted(range(len(dets)), key=lambda i: -dets[i][2])
    used: set[int] = set()
    hit = [False] * len(dets)
    for i in order:
        box, cls, _ = dets[i]
        best, best_iou = None, MATCH_IOU
        for j, (tbox, tcls) in enumerate(truth):
            if j in used or tcls != cls:
                continue
            iou = box_iou(box, tbox)
            if iou >= best_iou:
                best, best_iou = j, iou
        if best is not None:
            used.add(best)
            hit[i] = True
    return hit, [j in used for j in range(len(truth))]


@dataclass(frozen=True)
class ClassCurve:
    """One class's counts along :data:`THRESHOLDS`: true positives, false detections, misses,
    the cost, the true instances and the chosen threshold."""

    thresholds: tuple[float, ...]
    tp: np.ndarray
    fp: np.ndarray
    fn: np.ndarray
    cost: np.ndarray
    instances: int
    chosen: float

    def as_dict(self) -> dict:
        return {"instances": self.instances, "chosen": self.chosen,
                "curve": [{"t": t, "tp": int(a), "fp": int(b), "fn": int(c), "cost": float(d)}
                          for t, a, b, c, d in zip(self.thresholds, self.tp, self.fp, self.fn,
                                                   self.cost)]}


def choose_class(scores: np.ndarray, hits: np.ndarray, instances: int, costs: tuple[float, float],
                 thresholds=THRESHOLDS) -> ClassCurve:
    """The lowest-cost threshold of one class from its detections' ``scores`` and match
    flags ``hits`` over ``instances`` true instances (ties: the higher threshold)."""
    miss, false = costs
    t = np.asarray(thresholds)
    keep = scores[None, :] >= t[:, None]
    tp = (keep & hits[None, :]).sum(axis=1)
    fp = (keep & ~hits[None, :]).sum(axis=1)
    fn = instances - tp
    cost = miss * fn + false * fp
    if instances == 0:
        chosen = DEFAULT_SCORE
    else:
        best = np.flatnonzero(cost == cost.min())
        chosen = float(t[best[-1]])
    return ClassCurve(tuple(thresholds), tp, fp, fn, cost.astype(float), instances, chosen)


def run_detections(run_dir: Path, images: list[ValImage]) -> list[list[tuple]]:
    """Per image, the run's detections (box, safety, score) down to :data:`LOW_SCORE`;
    classes that are background in the safety grouping dropped."""
    predictor = RunPredictor(run_dir, score_thresh=LOW_SCORE)
    out = []
    for img in images:
        dets = detections_from_run(predictor, read_image(img.image))
        out.append([(d.box, d.safety, d.score) for d in dets])
    return out


def choose_operating_points(run_dir: str | os.PathLike, images: list[ValImage],
                            costs: dict[str, tuple[float, float]] | None = None,
                            detections: list[list[tuple]] | None = None) -> OperatingPoints:
    """The run's operating points on ``images`` (the validation split), with the curves and
    the criterion in ``info``; ``detections`` (from :func:`run_detections`) saves a pass."""
    costs = {**COSTS, **(costs or {})}
    dets = run_detections(Path(run_dir), images) if detections is None else detections
    classes = safety_class_names()
    thresholds, curves = {}, {}
    for cls in classes:
        scores, hits, instances = [], [], 0
        for img, ds in zip(images, dets):
            truth = [t for t in img.truth if t[1] == cls]
            mine = [d for d in ds if d[1] == cls]
            instances += len(truth)
            scores += [d[2] for d in mine]
            hits += match_detections(mine, truth)
        curve = choose_class(np.array(scores, float), np.array(hits, bool), instances,
                             costs.get(cls, (1.0, 1.0)))
        thresholds[cls] = curve.chosen
        curves[cls] = curve.as_dict()
    info = {"criterion": "min C_miss * misses + C_false * false detections over the "
                         "validation split (box IoU >= 0.5, greedy by score)",
            "costs": {c: {"miss": costs.get(c, (1.0, 1.0))[0],
                          "false": costs.get(c, (1.0, 1.0))[1]} for c in classes},
            "split": "val", "images": len(images), "classes": curves}
    return OperatingPoints(thresholds, DEFAULT_SCORE, info)


def coverage_curves(images: list[ValImage], detections: list[list], params: CostmapParams,
                    thresholds=CURVE_THRESHOLDS, size_m: float = 20.0,
                    resolution: float = RESOLUTION_M) -> dict[str, np.ndarray]:
    """Per safety class, (coverage, over-cost) (fractions) of the single-frame costmap along
    ``thresholds`` (every class at the same threshold), pooled over the images: the class's
    margin coverage against the ground truth and the share of truly free cells its own layer
    costs >= 128 (:class:`~riskmap.costmap.pipeline.scoring.TruthMap`). ``detections``: per image
    the :class:`~riskmap.costmap.types.Detection` s down to the lowest threshold."""
    classes = safety_class_names()
    cov = np.zeros((len(thresholds), len(classes), 2))
    over = np.zeros((len(thresholds), len(classes), 2))
    truth_params = params.for_ground_truth()
    for img, dets in zip(images, detections):
        camera, depth, truth_dets = ground_truth_frame(img.raw_dir, img.stem)
        xy = (float(camera.position[0]), float(camera.position[1]))
        grid = GridSpec.centred(*xy, size_m, size_m, resolution)
        gt = costmap_from_frame(truth_dets, depth, camera, params=truth_params, grid=grid)
        truth = TruthMap(gt.semantic, gt.obstacles, params, xy, classes)
        for i, t in enumerate(thresholds):
            m = costmap_from_frame([d for d in dets if d.score >= t], depth, camera,
                                   params=params, grid=grid)
            counts = truth.score(m.semantic, m.obstacles)
            cov[i, :, 0] += counts.coverage[:, 0, 0]
            cov[i, :, 1] += counts.coverage[:, 0, 1]
            hits, cells = truth.class_over(m.obstacles)
            over[i, :, 0] += hits
            over[i, :, 1] += cells
    return {c: np.stack([pooled(cov[:, k, 0, None], cov[:, k, 1, None]),
                         pooled(over[:, k, 0, None], over[:, k, 1, None])], axis=1)
            for k, c in enumerate(classes)}


def write_figure(path: str | os.PathLike, curves: dict[str, np.ndarray],
                 points: OperatingPoints, title: str = "",
                 thresholds=CURVE_THRESHOLDS) -> Path:
    """Coverage against over-cost per class along the thresholds, the chosen one marked."""
    colours = safety_colors()
    fig, axes = plt.subplots(1, len(curves), figsize=(3.4 * len(curves), 3.4), dpi=120,
                             squeeze=False)
    t = np.asarray(thresholds)
    for ax, (cls, xy) in zip(axes[0], curves.items()):
        colour = colours.get(cls, (0.3, 0.3, 0.3))
        ax.plot(100 * xy[:, 1], 100 * xy[:, 0], "-o", ms=3, color=colour)
        k = int(np.argmin(np.abs(t - points.threshold(cls))))
        ax.plot(100 * xy[k, 1], 100 * xy[k, 0], "*", ms=13, color=colour, mec="black",
                label=f"chosen: {points.threshold(cls):g}")
        for j in (0, len(t) - 1):
            ax.annotate(f"{t[j]:.2f}", (100 * xy[j, 1], 100 * xy[j, 0]), fontsize=7,
                        xytext=(3, 3), textcoords="offset points")
        ax.set_title(cls, fontsize=9)
        ax.set_xlabel("over-cost of its layer (% of free cells)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("margin coverage (%)", fontsize=8)
    fig.suptitle(title or "coverage against over-cost per class (validation split)",
                 fontsize=9)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path


def choose_for_runs(runs: dict[str, Path], images: list[ValImage], *,
                    figure_runs=(), params: CostmapParams | None = None,
                    progress=None) -> dict[str, dict]:
    """Choose and store each run's operating points; for ``figure_runs`` also draw
    ``<run>/operating_points.png``. Returns per run its thresholds and written files."""
    params = CostmapParams() if params is None else params
    out = {}
    for name, run in runs.items():
        predictor = RunPredictor(run, score_thresh=LOW_SCORE)
        full = [detections_from_run(predictor, read_image(img.image)) for img in images]
        dets = [[(d.box, d.safety, d.score) for d in ds] for ds in full]
        points = choose_operating_points(run, images, detections=dets)
        files = [write_operating_points(run, points)]
        if name in figure_runs:
            curves = coverage_curves(images, full, params)
            files.append(write_figure(run / "operating_points.png", curves, points,
                                      f"{name}: coverage against over-cost (validation, "
                                      f"{len(images)} images)"))
        out[name] = {"thresholds": points.thresholds, "files": files}
        if progress is not None:
            progress.update(1)
    return out
