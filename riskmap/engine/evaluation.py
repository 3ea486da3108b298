"""COCO evaluation with per-class AP50, "safety class by lookup" and the results.json file.

All AP values are percent (0-100), computed by the official pycocotools COCOeval. AP50 per
class is read from COCOeval's precision array at IoU index 0 (IoU 0.5), area "all" and the
last maxDets (100): the mean over the 101 recall thresholds, as COCO does for AP.

"Safety class by lookup" for models of the individual / type groupings, two ways:
(a) ``lookup_mean``: per safety class, the mean of its member classes' AP50 (the paper's
    Table 2 rows); (b) ``RiskmapEvaluator(safety_dataset=...)``: predictions relabelled to
    safety classes through the class table and evaluated against the safety ground truth of
    the same images (what a robot gets). Relabelling can turn one object seen as two
    member classes (a "rack" and a "shelf" box) into two detections of one safety class, one
    of them a false positive; class-wise NMS over the relabelled detections
    (``lookup_nms_thresh``, box IoU, as the model's own test-time NMS) keeps the best one.

With an ``output_dir`` the evaluator also writes ``evaldata.npz`` there: the per-image
evaluation that riskmap.engine.bootstrap resamples for confidence intervals.
"""

from __future__ import annotations

import contextlib
import copy
import io
import itertools
import logging
import math
import os
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from detectron2.data import MetadataCatalog
from detectron2.evaluation import COCOEvaluator
from detectron2.utils import comm
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval
from torchvision.ops import batched_nms

from riskmap.classes import SAFETY, load_class_table
from riskmap.data.names import DatasetName
from riskmap.engine.bootstrap import (
    EVAL_DATA_FILE,
    INFERENCE_DIR,  # noqa: F401 (re-exported for riskmap.engine.training)
    PerImageEval,
    check_layout,
    write_eval_data,
)
from riskmap.engine.run_files import RESULTS_FILE
from riskmap.utils.atomic import write_json

logger = logging.getLogger(__name__)

TASKS = ("bbox", "segm")
# Prefix of the per-class AP50 keys inside detectron2-style flat result dicts.
AP50_PREFIX = "AP50-"
# Result-dict key of the remapped (lookup b) evaluation of one task.
REMAPPED_PREFIX = "safety_"


def per_class_ap50(coco_eval: COCOeval) -> dict[str, float]:
    """Class name -> AP50 in percent (NaN where the class has no ground truth).

    Raises riskmap.engine.bootstrap.LayoutError if IoU 0.5, area "all" or maxDets 100 are not at
    the indices read here.
    """
    check_layout(coco_eval.params)
    precision = coco_eval.eval["precision"]  # [IoU, recall, class, area, maxDets]
    cats = coco_eval.cocoGt.cats
    out = {}
    for k, cat_id in enumerate(coco_eval.params.catIds):
        p = precision[0, :, k, 0, -1]
        p = p[p > -1]
        out[cats[cat_id]["name"]] = float(np.mean(p) * 100) if p.size else float("nan")
    return out


def summary(coco_eval: COCOeval | None, class_names: list[str]) -> dict[str, float]:
    """Flat dict: AP, AP50, AP75 and ``AP50-<class>`` (percent; NaN without predictions)."""
    if coco_eval is None:
        res = {"AP": math.nan, "AP50": math.nan, "AP75": math.nan}
        res.update({AP50_PREFIX + n: math.nan for n in class_names})
        return res
    res = {m: float(coco_eval.stats[i] * 100) for i, m in enumerate(("AP", "AP50", "AP75"))}
    res.update({AP50_PREFIX + n: v for n, v in per_class_ap50(coco_eval).items()})
    return res


def run_cocoeval(coco_gt: COCO, results: list[dict], iou_type: str,
                 img_ids: list[int] | None = None) -> COCOeval | None:
    """The official COCOeval on COCO-format ``results`` (None when there are none)."""
    if not results:
        return None
    results = copy.deepcopy(results)
    if iou_type == "segm":
        # Without "bbox", loadRes takes a detection's area from its mask (as detectron2 does).
        for r in results:
            r.pop("bbox", None)
    with contextlib.redirect_stdout(io.StringIO()):
        coco_dt = coco_gt.loadRes(results)
        ev = COCOeval(coco_gt, coco_dt, iou_type)
        if img_ids is not None:
            ev.params.imgIds = img_ids
        ev.evaluate()
        ev.accumulate()
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        ev.summarize()
    logger.info("COCOeval %s:\n%s", iou_type, out.getvalue())
    return ev


def lookup_mean(per_class: dict[str, float | None], grouping: str) -> dict[str, float | None]:
    """Safety class -> mean AP50 of its member classes of ``grouping`` (lookup (a)).

    Members without a value (None/NaN: no test objects) are left out; None if none is left.
    """
    out: dict[str, float | None] = {}
    for safety, members in load_class_table().safety_members(grouping).items():
        vals = [per_class.get(m) for m in members]
        vals = [v for v in vals if v is not None and not math.isnan(v)]
        out[safety] = float(np.mean(vals)) if vals else None
    return out


def remap_to_safety(results: list[dict], grouping: str, class_names: list[str],
                    safety_gt: COCO, image_id_map: dict[int, int]) -> list[dict]:
    """Relabel COCO-format ``results`` of ``grouping`` to the safety dataset's categories.

    ``results`` carry 0-based contiguous ``category_id`` of ``class_names``; predictions of
    classes that are background in the safety grouping are dropped; image ids are mapped
    into ``safety_gt`` by ``image_id_map``.
    """
    to_safety = load_class_table().to_safety(grouping)
    safety_ids = {c["name"]: c["id"] for c in safety_gt.loadCats(safety_gt.getCatIds())}
    out = []
    for r in results:
        target = to_safety[class_names[r["category_id"]]]
        if target is None:
            continue
        r = dict(r, category_id=safety_ids[target], image_id=image_id_map[r["image_id"]])
        out.append(r)
    return out


def class_nms(results: list[dict], iou_thresh: float) -> list[dict]:
    """COCO-format ``results`` after NMS per image and ``category_id`` (box IoU, xywh boxes).

    A detection overlapping a higher-scored one of the same class by IoU > ``iou_thresh`` is
    dropped (torchvision's batched_nms, as detectron2's test-time NMS); ``iou_thresh`` <= 0
    keeps everything. The kept detections keep their order.
    """
    if iou_thresh <= 0 or not results:
        return list(results)

    by_image: dict[int, list[int]] = defaultdict(list)
    for j, r in enumerate(results):
        by_image[r["image_id"]].append(j)
    keep: list[int] = []
    for idx in by_image.values():
        boxes = torch.tensor([results[j]["bbox"] for j in idx], dtype=torch.float32)
        boxes[:, 2:] += boxes[:, :2]
        scores = torch.tensor([results[j]["score"] for j in idx], dtype=torch.float32)
        classes = torch.tensor([results[j]["category_id"] for j in idx])
        keep.extend(idx[i] for i in batched_nms(boxes, scores, classes, iou_thresh).tolist())
    return [results[j] for j in sorted(keep)]


def safety_dataset_name(dataset_name: str) -> str | None:
    """The safety dataset holding the same images as ``dataset_name`` (None for safety)."""
    name = DatasetName.parse(dataset_name)
    if name.grouping == SAFETY:
        return None
    return replace(name, grouping=SAFETY).name


def image_id_map_by_file(src: COCO, dst: COCO) -> dict[int, int]:
    """Image id in ``src`` -> id of the image with the same file_name in ``dst``."""
    by_name = {im["file_name"]: im["id"] for im in dst.dataset["images"]}
    out = {}
    for im in src.dataset["images"]:
        if im["file_name"] not in by_name:
            raise KeyError(
                f"image {im['file_name']} of the evaluated dataset is missing from the safety "
                "ground truth; build both groupings from the same raw data and split"
            )
        out[im["id"]] = by_name[im["file_name"]]
    return out


class RiskmapEvaluator(COCOEvaluator):
    """detectron2's COCOEvaluator (official pycocotools) + per-class AP50 + lookup (b).

    Results per task hold ``AP``, ``AP50``, ``AP75``, detectron2's ``AP-<class>`` and our
    ``AP50-<class>``; with ``safety_dataset`` also tasks ``safety_bbox`` / ``safety_segm``:
    the remapped predictions evaluated against that dataset's ground truth.
    """

    def __init__(self, dataset_name: str, output_dir: str | None = None,
                 safety_dataset: str | None = None, distributed: bool = True,
                 lookup_nms_thresh: float = 0.5):
        super().__init__(dataset_name, tasks=TASKS, distributed=distributed,
                         output_dir=output_dir, use_fast_impl=False)
        self._safety_dataset = safety_dataset
        self.lookup_nms_thresh = float(lookup_nms_thresh)
        # Evaluation key (bbox, segm, safety_bbox, safety_segm) -> per-image evaluation.
        self.eval_data: dict[str, PerImageEval] = {}

    def evaluate(self, img_ids=None):
        self.eval_data = {}
        res = super().evaluate(img_ids)
        if self._output_dir and comm.is_main_process():
            # Also without predictions: an old file must not outlive its evaluation.
            write_eval_data(Path(self._output_dir) / EVAL_DATA_FILE, self.eval_data)
        return res

    def evaluate_predictions(self, predictions: list[dict]) -> dict:
        """Evaluate saved ``predictions`` (detectron2's instances_predictions.pth content)."""
        self._predictions = copy.deepcopy(predictions)  # evaluation relabels them in place
        return self.evaluate()

    def _derive_coco_results(self, coco_eval, iou_type, class_names=None):
        res = super()._derive_coco_results(coco_eval, iou_type, class_names=class_names)
        res.update({k: v for k, v in summary(coco_eval, class_names or []).items()
                    if k.startswith(AP50_PREFIX)})
        if coco_eval is not None:
            self.eval_data[iou_type] = PerImageEval.from_cocoeval(coco_eval)
        return res

    def _eval_predictions(self, predictions, img_ids=None):
        # Contiguous ids, before the parent relabels them in place to dataset ids.
        contiguous = copy.deepcopy(list(itertools.chain(*[x["instances"] for x in predictions])))
        super()._eval_predictions(predictions, img_ids=img_ids)
        if self._safety_dataset:
            self._eval_remapped(contiguous)

    def _eval_remapped(self, results: list[dict]) -> None:
        meta = MetadataCatalog.get(self._safety_dataset)
        with contextlib.redirect_stdout(io.StringIO()):
            safety_gt = COCO(meta.json_file)
        id_map = image_id_map_by_file(self._coco_api, safety_gt)
        remapped = remap_to_safety(results, self._metadata.grouping,
                                   list(self._metadata.thing_classes), safety_gt, id_map)
        remapped = class_nms(remapped, self.lookup_nms_thresh)
        safety_names = [c["name"] for c in safety_gt.loadCats(safety_gt.getCatIds())]
        for task in TASKS:
            ev = run_cocoeval(safety_gt, remapped, task, img_ids=sorted(id_map.values()))
            self._results[REMAPPED_PREFIX + task] = summary(ev, safety_names)
            if ev is not None:
                self.eval_data[REMAPPED_PREFIX + task] = PerImageEval.from_cocoeval(ev)


def _task_entry(flat: dict[str, float]) -> dict:
    return {
        "AP": flat.get("AP"),
        "AP50": flat.get("AP50"),
        "AP75": flat.get("AP75"),
        "per_class_AP50": {k[len(AP50_PREFIX):]: v for k, v in flat.items()
                           if k.startswith(AP50_PREFIX)},
    }


def _nan_to_none(obj):
    if isinstance(obj, float) and math.isnan(obj):
        return None
    if isinstance(obj, dict):
        return {k: _nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_nan_to_none(v) for v in obj]
    return obj


def build_results(eval_results: dict, *, run: str, grouping: str, augment: bool, dataset: str,
                  iterations: dict[str, int], lookup_nms_thresh: float | None = None) -> dict:
    """The results.json document (contract 5) from RiskmapEvaluator's results.

    ``lookup_nms_thresh``: the IoU threshold of lookup (b)'s class-wise NMS (<= 0: off),
    recorded as ``lookup_remapped.nms_thresh``.
    """
    doc = {"run": run, "grouping": grouping, "augment": bool(augment), "dataset": dataset}
    for task in TASKS:
        doc[task] = _task_entry(eval_results.get(task, {}))
    if grouping != SAFETY:
        doc["lookup_mean"] = lookup_mean(doc["bbox"]["per_class_AP50"], grouping)
        remapped: dict = {"nms_thresh": lookup_nms_thresh}
        for task in TASKS:
            entry = _task_entry(eval_results.get(REMAPPED_PREFIX + task, {}))
            remapped[task] = {"AP50": entry["AP50"], "per_class_AP50": entry["per_class_AP50"]}
        doc["lookup_remapped"] = remapped
    doc["iterations"] = dict(iterations)
    return _nan_to_none(doc)


def write_results(run_dir: str | os.PathLike, doc: dict) -> Path:
    """Write ``run_dir/results.json`` atomically (its presence marks a finished run)."""
    path = Path(run_dir) / RESULTS_FILE
    write_json(path, doc, indent=1)
    return path
