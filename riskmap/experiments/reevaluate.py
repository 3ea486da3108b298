"""Evaluate a finished run again from its saved predictions, without running the model.

detectron2's COCOEvaluator saves the test predictions as
``<run>/inference/instances_predictions.pth``. From them this module computes lookup (b)
with and without class-wise NMS after relabelling (``RISKMAP.LOOKUP_NMS_THRESH``), and can
rewrite the run's ``results.json`` and ``inference/evaldata.npz`` (the per-image evaluation
the table's bootstrap intervals need) for runs evaluated before those existed.

The run is opened as every reader opens it (:mod:`riskmap.engine.run_folder`): its
``config.yaml`` read with the safe YAML reader, config, class table, weights and
``results.json`` checked to agree, so a config edited to another grouping is refused rather
than evaluated (and written) as that grouping. A rewrite first keeps the previous
``results.json`` and ``inference/evaldata.npz`` beside them as ``<name>.<UTC time>.bak``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import torch

from riskmap.config import ConfigError, load_config
from riskmap.data.datasets import get_dataset_dicts
from riskmap.engine.bootstrap import EVAL_DATA_FILE, INFERENCE_DIR, PerImageEval, write_eval_data
from riskmap.engine.evaluation import (
    AP50_PREFIX,
    REMAPPED_PREFIX,
    build_results,
    write_results,
)
from riskmap.engine.run_files import CONFIG_FILE, RESULTS_FILE
from riskmap.engine.run_folder import RunFolderError, check_run, read_run_config
from riskmap.engine.training import build_evaluator
from riskmap.utils.atomic import commit_together, write_bytes

PREDICTIONS_FILE = "instances_predictions.pth"
BACKUP_SUFFIX = ".bak"  # <file>.<UTC time>.bak: what a rewrite replaced

__all__ = ["BACKUP_SUFFIX", "PREDICTIONS_FILE", "Evaluation", "RunFolderError", "backup",
           "evaluate_saved", "lookup_comparison", "rewrite_run", "run_config",
           "saved_predictions"]


@dataclass
class Evaluation:
    """One evaluation of saved predictions: detectron2-style results and per-image data."""

    nms_thresh: float
    results: dict
    eval_data: dict[str, PerImageEval]


def run_config(run_dir: str | os.PathLike):
    """The run's config (its ``config.yaml``, as training resolved it), OUTPUT_DIR = run_dir.

    RunFolderError if the file is missing or refused (a Python tag), or if the run's config,
    class table, weights and results.json disagree (:func:`check_run`)."""
    path = Path(run_dir) / CONFIG_FILE
    check_run(run_dir, read_run_config(run_dir))
    try:
        cfg = load_config(str(path))
    except ConfigError as e:
        raise RunFolderError(f"{path}: {e}") from e
    cfg.OUTPUT_DIR = str(run_dir)
    return cfg


def saved_predictions(run_dir: str | os.PathLike) -> list[dict]:
    """The test predictions detectron2 saved in ``<run>/inference/instances_predictions.pth``."""
    path = Path(run_dir) / INFERENCE_DIR / PREDICTIONS_FILE
    if not path.is_file():
        raise RunFolderError(f"{path} not found: evaluate the run first (train_net.py "
                             "--eval-only writes it)")
    try:
        preds = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for a damaged file
        raise RunFolderError(f"{path}: unreadable ({e}); evaluate the run again") from e
    if not isinstance(preds, list) or not all(isinstance(p, dict) and "instances" in p
                                              for p in preds):
        raise RunFolderError(f"{path}: not a list of per-image instance predictions")
    return preds


def evaluate_saved(run_dir: str | os.PathLike, nms_threshs: list[float],
                   predictions: list[dict] | None = None) -> list[Evaluation]:
    """Evaluate the run's saved predictions once per lookup (b) NMS threshold (<= 0: off).

    Datasets are registered from ``$DETECTRON2_DATASETS`` (KeyError with a hint if the
    run's test set or its safety counterpart is not there).
    """
    cfg = run_config(run_dir)
    preds = saved_predictions(run_dir) if predictions is None else predictions
    dataset = cfg.DATASETS.TEST[0]
    # Loading the dataset also sets the dataset -> contiguous class id mapping the
    # evaluator needs (detectron2 stores it in the metadata only then).
    images = {d["image_id"] for d in get_dataset_dicts(dataset)}
    predicted = {p["image_id"] for p in preds}
    if predicted != images:
        raise RunFolderError(
            f"{Path(run_dir) / INFERENCE_DIR / PREDICTIONS_FILE}: predictions for "
            f"{len(predicted)} images, but {dataset} has {len(images)} ({len(predicted - images)} "
            "unknown ids); was the dataset rebuilt after the evaluation? Evaluate the run again")
    out = []
    for t in nms_threshs:
        c = cfg.clone()
        c.RISKMAP.LOOKUP_NMS_THRESH = float(t)
        evaluator = build_evaluator(c, c.DATASETS.TEST[0], output_dir=None)
        results = evaluator.evaluate_predictions(preds)
        out.append(Evaluation(float(t), results, dict(evaluator.eval_data)))
    return out


def backup(path: Path, stamp: str) -> Path | None:
    """Copy ``path`` (if it exists) to ``<path>.<stamp>.bak`` beside it; the copy, or None."""
    if not path.is_file():
        return None
    return write_bytes(path.with_name(f"{path.name}.{stamp}{BACKUP_SUFFIX}"), path.read_bytes())


def rewrite_run(run_dir: str | os.PathLike, evaluation: Evaluation) -> Path:
    """Write ``evaluation`` as the run's evaldata.npz and results.json (other keys kept),
    after keeping the previous ones as ``results.json.<UTC time>.bak`` and
    ``inference/evaldata.npz.<UTC time>.bak`` (:func:`backup`)."""
    cfg = run_config(run_dir)
    old_path = Path(run_dir) / RESULTS_FILE
    npz = Path(run_dir) / INFERENCE_DIR / EVAL_DATA_FILE
    for path in (old_path, npz):  # before any backup or write
        if path.exists() and not path.is_file():
            raise RunFolderError(f"{path} is not a file; move it away to write a new one")
    try:
        old = json.loads(old_path.read_text()) if old_path.is_file() else {}
    except (UnicodeDecodeError, ValueError) as e:
        raise RunFolderError(f"{old_path}: not valid JSON ({e}); move it away to write a new "
                             "one") from None
    if not isinstance(old, dict):
        raise RunFolderError(f"{old_path}: not a JSON object; move it away to write a new one")
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
    backup(old_path, stamp)
    backup(npz, stamp)
    doc = build_results(evaluation.results, run=cfg.RISKMAP.RUN_NAME,
                        grouping=cfg.RISKMAP.GROUPING, augment=cfg.RISKMAP.AUGMENT.ENABLED,
                        dataset=cfg.DATASETS.TEST[0], iterations=old.get("iterations", {}),
                        lookup_nms_thresh=evaluation.nms_thresh)
    # Renamed into place together: a results.json never describes another evaluation than
    # its npz.
    with commit_together():
        write_eval_data(npz, evaluation.eval_data)
        return write_results(run_dir, {**old, **doc})


def lookup_comparison(evaluations: list[Evaluation]) -> list[list]:
    """Rows [label, AP50 per evaluation...] of lookup (b) (bbox): safety classes, their mean,
    pycocotools' AP50 over all classes and the number of relabelled detections evaluated."""
    per = [e.results.get(REMAPPED_PREFIX + "bbox", {}) for e in evaluations]
    classes = sorted({k[len(AP50_PREFIX):] for r in per for k in r if k.startswith(AP50_PREFIX)})
    rows = [[c, *[r.get(AP50_PREFIX + c) for r in per]] for c in classes]
    means = []
    for r in per:
        vals = [r.get(AP50_PREFIX + c) for c in classes]
        vals = [v for v in vals if v is not None and v == v]
        means.append(sum(vals) / len(vals) if vals else None)
    rows.append(["mean of the classes", *means])
    rows.append(["AP50 (pycocotools)", *[r.get("AP50") for r in per]])
    counts = [e.eval_data.get(REMAPPED_PREFIX + "bbox") for e in evaluations]
    rows.append(["detections evaluated", *[None if d is None else int(d.det_score.size)
                                           for d in counts]])
    return rows
