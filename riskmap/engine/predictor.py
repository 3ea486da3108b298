"""Inference with a finished run: its config, final weights and class -> safety lookup.

``RunPredictor(run_dir)`` reads ``run_dir/config.yaml`` (safe YAML) and the last finished
stage's ``model_final.pth``, checked to agree (:mod:`riskmap.engine.run_folder`:
RunFolderError otherwise), and runs on the CPU. ``predict_safety`` gives per detection the mask
(HxW bool, input image pixels), box ``[x0, y0, x1, y1]`` in pixels, score, class of the
run's grouping and its safety class (None: background in the safety grouping, e.g. tools).
A kept detection whose mask has no pixel (a high score, an empty mask after binarization at
``RISKMAP.MASK_THRESHOLD``) is counted: one warning per image with the count,
``last_empty_masks`` (the last image) and ``empty_masks`` (every image so far).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import torch
from detectron2.checkpoint import DetectionCheckpointer
from detectron2.data import transforms as T

from riskmap.classes import load_class_table
from riskmap.engine.operating_points import OperatingPoints, run_operating_points
from riskmap.engine.run_files import CONFIG_FILE
from riskmap.engine.run_folder import RunFolderError, check_run, read_run_config

__all__ = ["RunFolderError", "RunPredictor", "count_empty_masks"]
from riskmap.engine.training import final_weights
from riskmap.modeling import build_model

log = logging.getLogger(__name__)


def count_empty_masks(masks) -> int:
    """How many of ``masks`` ((N, H, W) bool or 0/1, numpy or torch; None: no masks) hold
    no pixel."""
    if masks is None or len(masks) == 0:
        return 0
    m = np.asarray(masks).reshape(len(masks), -1)
    return int((~m.astype(bool).any(axis=1)).sum())


class RunPredictor:
    """Mask R-CNN of a finished run (``run_dir`` = its OUTPUT_DIR) on the CPU.

    ``score_thresh``: the model's test threshold (every class); ``operating_points``: per
    safety class thresholds instead (:mod:`riskmap.engine.operating_points`), applied by
    :meth:`predict_safety` (the model then keeps scores down to their lowest).
    """

    def __init__(self, run_dir: str | os.PathLike, score_thresh: float = 0.5,
                 operating_points: OperatingPoints | None = None):
        self.run_dir = Path(run_dir)
        cfg_file = self.run_dir / CONFIG_FILE
        if not cfg_file.is_file():
            raise FileNotFoundError(f"{cfg_file} not found: {run_dir} is not a training run folder")
        weights = final_weights(self.run_dir)
        if weights is None:
            raise FileNotFoundError(
                f"no heads/ or all/ model_final.pth in {run_dir}: the run has not finished a "
                "stage; train it (train_net.py --resume) first"
            )
        # Safe YAML (a Python tag is refused), then config, class table and weights must
        # agree (RunFolderError otherwise): the outputs are never named by another grouping.
        cfg = read_run_config(self.run_dir)
        check_run(self.run_dir, cfg, weights)
        cfg.MODEL.DEVICE = "cpu"
        cfg.MODEL.WEIGHTS = str(weights)
        self.operating_points = operating_points
        cfg.MODEL.ROI_HEADS.SCORE_THRESH_TEST = (score_thresh if operating_points is None
                                                 else operating_points.lowest)
        cfg.freeze()
        self.cfg = cfg
        self.weights = weights
        table = load_class_table()
        self.grouping = cfg.RISKMAP.GROUPING
        self.classes = list(table.grouping(self.grouping).classes)
        to_safety = table.to_safety(self.grouping)
        self.safety_of: dict[str, str | None] = {c: to_safety[c] for c in self.classes}
        self.model = build_model(cfg)
        self.model.eval()
        DetectionCheckpointer(self.model).load(str(weights))
        self.resize = T.ResizeShortestEdge([cfg.INPUT.MIN_SIZE_TEST] * 2, cfg.INPUT.MAX_SIZE_TEST)
        self.input_format = cfg.INPUT.FORMAT
        #: kept detections whose mask holds no pixel: of the last image, of every image
        self.last_empty_masks = 0
        self.empty_masks = 0
        self.images = 0

    @classmethod
    def for_costmap(cls, run_dir: str | os.PathLike, score_thresh: float | None = None
                    ) -> RunPredictor:
        """The predictor a costmap uses: ``score_thresh`` for every class when given, else the
        run's stored operating points, else a score of 0.5 (:func:`run_operating_points`)."""
        return cls(run_dir, operating_points=run_operating_points(run_dir, score_thresh))

    def __call__(self, image_bgr: np.ndarray):
        """detectron2 Instances (CPU, input image pixels) for one HxWx3 uint8 BGR image."""
        if image_bgr.ndim != 3 or image_bgr.shape[2] != 3 or image_bgr.dtype != np.uint8:
            raise ValueError(f"expected an HxWx3 uint8 BGR image, got {image_bgr.shape} "
                             f"{image_bgr.dtype}")
        image = image_bgr[..., ::-1] if self.input_format == "RGB" else image_bgr
        h, w = image.shape[:2]
        resized = self.resize.get_transform(image).apply_image(image)
        tensor = torch.as_tensor(np.ascontiguousarray(resized.transpose(2, 0, 1)))
        with torch.no_grad():
            out = self.model([{"image": tensor, "height": h, "width": w}])[0]
        return out["instances"].to("cpu")

    def predict_safety(self, image_bgr: np.ndarray) -> list[dict]:
        """Detections as dicts: mask (HxW bool), box [x0,y0,x1,y1] px, score, cls, safety."""
        inst = self(image_bgr)
        masks = inst.pred_masks.numpy() if inst.has("pred_masks") else None
        out = []
        op = self.operating_points
        for i in range(len(inst)):
            cls = self.classes[int(inst.pred_classes[i])]
            if op is not None and float(inst.scores[i]) < op.threshold(self.safety_of[cls]):
                continue
            out.append({
                "mask": masks[i].astype(bool) if masks is not None else None,
                "box": [float(v) for v in inst.pred_boxes.tensor[i].tolist()],
                "score": float(inst.scores[i]),
                "cls": cls,
                "safety": self.safety_of[cls],
            })
        empty = sum(1 for d in out if d["mask"] is not None and not d["mask"].any())
        self.last_empty_masks, self.empty_masks = empty, self.empty_masks + empty
        self.images += 1
        if empty:
            log.warning("%s: %d of %d detections kept (score >= the threshold) have an empty "
                        "mask (no pixel at RISKMAP.MASK_THRESHOLD %g): their boxes mark nothing",
                        self.run_dir.name, empty, len(out), self.cfg.RISKMAP.MASK_THRESHOLD)
        return out
