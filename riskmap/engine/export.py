"""A finished run's Mask R-CNN as one TorchScript or ONNX file a robot can run without the
project: detectron2's ``TracingAdapter`` and ``torch.jit.trace`` (or ``torch.onnx.export``).

The exported model takes one image and returns its detections, the same as the run's
``RunPredictor`` (riskmap.engine.predictor) at the same score threshold:

- input ``image``: HxWx3 uint8, BGR (OpenCV's and ROS ``bgr8`` order), at the run's test
  size: shortest edge ``INPUT.MIN_SIZE_TEST``, longest at most ``INPUT.MAX_SIZE_TEST``
  (256x192 for the CPU preset, the renders' own size). The model runs on the image as given;
  ``RunPredictor`` would first resize another size to that (detectron2's
  ``ResizeShortestEdge``), so resize such an image the same way before.
- outputs ``boxes`` (N, 4) float32 ``[x0, y0, x1, y1]`` in input pixels, ``scores`` (N,)
  float32 in (score threshold, 1], ``classes`` (N,) int64 indices into the run's grouping
  (the sidecar JSON lists them with their safety classes) and ``masks`` (N, H, W) bool,
  binarized at the run's ``RISKMAP.MASK_THRESHOLD``; by descending score.

Beside the model, ``<file>.json`` records the input, outputs, classes and thresholds, and
with check images (``export_run(check_images=...)``) what the exported model found on them:
images, detections and the detections whose mask holds no pixel (``check``).
"""

from __future__ import annotations

import logging
import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
import torchvision
from detectron2.checkpoint import DetectionCheckpointer
from detectron2.export import TracingAdapter
from detectron2.layers.mask_ops import _do_paste_mask

from riskmap.engine.predictor import RunPredictor, count_empty_masks
from riskmap.engine.run_files import CONFIG_FILE, check_not_run_input
from riskmap.engine.run_folder import RunFolderError
from riskmap.modeling import build_model
from riskmap.utils.atomic import atomic_path, write_json

FORMATS = ("torchscript", "onnx")
SUFFIXES = {"torchscript": ".ts", "onnx": ".onnx"}
EXPORT_DIR = "export"  # default output folder inside the run folder
INPUT_NAMES = ["image"]
OUTPUT_NAMES = ["boxes", "scores", "classes", "masks"]
# RoiAlign-16 is the first ONNX RoiAlign with the half-pixel offset of detectron2's
# ROIAlignV2 (aligned=True); detectron2's STABLE_ONNX_OPSET_VERSION (11) only approximates it.
ONNX_OPSET = 16

log = logging.getLogger(__name__)


class ExportError(ValueError):
    """A run, a format or an option that cannot be exported; the message names the fix."""


def default_output(run_dir: str | os.PathLike, fmt: str) -> Path:
    """``<run>/export/model.ts`` or ``<run>/export/model.onnx``."""
    return Path(run_dir) / EXPORT_DIR / f"model{SUFFIXES[fmt]}"


def sidecar_path(out: str | os.PathLike) -> Path:
    """The metadata JSON beside an exported model: ``model.ts`` -> ``model.ts.json``."""
    out = Path(out)
    return out.with_name(out.name + ".json")


def _load(run_dir: Path, score_thresh: float) -> RunPredictor:
    if not (run_dir / CONFIG_FILE).is_file():
        raise ExportError(f"{run_dir / CONFIG_FILE} not found: {run_dir} is not a training run "
                          "folder; give the OUTPUT_DIR of a train_net.py run (e.g. "
                          "runs/<sweep>/safety_aug)")
    try:
        return RunPredictor(run_dir, score_thresh=score_thresh)
    except FileNotFoundError as e:
        if e.errno is not None:  # a real file system error: the CLI guard names it
            raise
        raise ExportError(str(e)) from e
    except RunFolderError as e:  # a refused config.yaml, or config and weights disagree
        raise ExportError(str(e)) from None


def _traceable_model(pred: RunPredictor) -> torch.nn.Module:
    """The run's model with torchvision's ROIAlign: ``SparseROIAlign`` (the CPU training
    kernel, riskmap.modeling.roi_align) has the same outputs but sparse tensors, which neither
    TorchScript nor ONNX hold; torchvision's op is ``torchvision::roi_align`` / RoiAlign."""
    cfg = pred.cfg.clone()
    cfg.defrost()
    cfg.RISKMAP.CPU_ROI_ALIGN = "torchvision"
    cfg.freeze()
    model = build_model(cfg)
    model.eval()
    DetectionCheckpointer(model).load(str(pred.weights))
    return model


def paste_masks(masks: torch.Tensor, boxes: torch.Tensor, h: int, w: int,
                threshold: float) -> torch.Tensor:
    """(N, 1, M, M) mask probabilities in their (N, 4) boxes -> (N, h, w) bool, the same as
    detectron2's ``paste_masks_in_image`` on CPU (the predictor's), but traceable.

    detectron2's paste over the whole image (its GPU path: the CPU path loops over the
    masks), then cut to each box +- 1 px, where its CPU path pastes: for boxes wider or taller
    than 420 px the whole-image paste reaches above the threshold one pixel beyond that. The
    function itself is scripted when traced, and its empty branch returns uint8, not bool,
    which ONNX Runtime rejects.
    """
    pasted, _ = _do_paste_mask(masks, boxes, h, w, skip_empty=False)
    x0 = (boxes[:, 0].floor() - 1)[:, None, None]
    y0 = (boxes[:, 1].floor() - 1)[:, None, None]
    x1 = (boxes[:, 2].ceil() + 1)[:, None, None]
    y1 = (boxes[:, 3].ceil() + 1)[:, None, None]
    ys = torch.arange(h, dtype=boxes.dtype)[None, :, None]
    xs = torch.arange(w, dtype=boxes.dtype)[None, None, :]
    inside = (xs >= x0) & (xs < x1) & (ys >= y0) & (ys < y1)
    return (pasted >= threshold) & inside


def _inference(mask_thresh: float, rgb: bool):
    """``TracingAdapter``'s inference function: HxWx3 uint8 BGR image -> flat outputs."""

    def run(model, image: torch.Tensor):
        chw = (image.flip(2) if rgb else image).permute(2, 0, 1)
        h, w = image.shape[0], image.shape[1]
        inst = model.inference([{"image": chw}], do_postprocess=False)[0]
        # As detector_postprocess at the input's own size: clip, drop empty boxes.
        boxes = inst.pred_boxes
        boxes.clip((h, w))
        keep = boxes.nonempty()
        box = boxes.tensor[keep]
        return (box, inst.scores[keep], inst.pred_classes[keep],
                paste_masks(inst.pred_masks[keep], box, h, w, mask_thresh))

    return run


def trace_sample(cfg) -> torch.Tensor:
    """The image the model is traced with: noise at the test size. The trace is not
    specialised to it: any size runs, and any number of detections (none included)."""
    h = cfg.INPUT.MIN_SIZE_TEST
    w = max(h, cfg.INPUT.MAX_SIZE_TEST)
    rng = np.random.default_rng(0)
    return torch.from_numpy(rng.integers(0, 256, (h, w, 3), dtype=np.uint8))


def _metadata(pred: RunPredictor, fmt: str, out: Path, score_thresh: float) -> dict:
    cfg = pred.cfg
    return {
        "format": fmt,
        "file": out.name,
        "run": pred.run_dir.resolve().name,
        "weights": pred.weights.relative_to(pred.run_dir).as_posix(),
        "input": {"name": INPUT_NAMES[0], "shape": "HxWx3", "dtype": "uint8", "channels": "BGR",
                  "min_size_test": cfg.INPUT.MIN_SIZE_TEST,
                  "max_size_test": cfg.INPUT.MAX_SIZE_TEST},
        "outputs": {
            "boxes": "(N, 4) float32 [x0, y0, x1, y1], input pixels",
            "scores": "(N,) float32, descending",
            "classes": "(N,) int64, index into classes",
            "masks": "(N, H, W) bool",
        },
        "grouping": pred.grouping,
        "classes": pred.classes,
        "safety": [pred.safety_of[c] for c in pred.classes],
        "score_thresh": score_thresh,
        "mask_threshold": cfg.RISKMAP.MASK_THRESHOLD,
        "onnx_opset": ONNX_OPSET if fmt == "onnx" else None,
        "torch": torch.__version__,
        "torchvision": torchvision.__version__,
    }


def check_detections(adapter, images: Sequence[np.ndarray]) -> dict:
    """The exported computation (``adapter``: the traced model's inputs and outputs) on
    ``images`` (HxWx3 uint8 BGR): ``{"images", "detections", "empty_masks"}``, the last the
    detections above the score threshold whose mask holds no pixel; a warning when any."""
    detections = empty = 0
    with torch.no_grad():
        for image in images:
            masks = adapter(torch.from_numpy(np.ascontiguousarray(image)))[3]
            detections += len(masks)
            empty += count_empty_masks(masks.numpy())
    if empty:
        log.warning("%d of %d detections on %d check images have an empty mask", empty,
                    detections, len(images))
    return {"images": len(images), "detections": detections, "empty_masks": empty}


def check_request(fmt: str, score_thresh: float) -> None:
    """Raise ExportError for an unknown format or a score threshold outside [0, 1)."""
    if fmt not in FORMATS:
        raise ExportError(f"unknown --format {fmt!r}; valid: {', '.join(FORMATS)}")
    if not 0.0 <= score_thresh < 1.0:
        raise ExportError(f"--score-thresh {score_thresh} must be in [0, 1)")


def export_run(run_dir: str | os.PathLike, fmt: str, out: str | os.PathLike | None = None,
               score_thresh: float = 0.5, check_images: Sequence[np.ndarray] = ()) -> Path:
    """Export run ``run_dir``'s final model to ``out`` (default :func:`default_output`) in
    ``fmt`` ("torchscript" or "onnx"), keeping detections scoring above ``score_thresh``;
    writes the metadata JSON beside it (:func:`sidecar_path`), with ``check_images`` (HxWx3
    uint8 BGR) its ``check`` (:func:`check_detections`). Returns ``out``."""
    check_request(fmt, score_thresh)
    run_dir = Path(run_dir)
    out = Path(out) if out is not None else default_output(run_dir, fmt)
    if out.is_dir():
        raise ExportError(f"--out {out} is a folder; give the path of the model file to write")
    try:
        for path in (out, sidecar_path(out)):
            check_not_run_input(path, run_dir, "--out")
    except ValueError as e:
        raise ExportError(str(e)) from None
    pred = _load(run_dir, score_thresh)
    if pred.cfg.INPUT.FORMAT not in ("BGR", "RGB"):
        raise ExportError(f"{run_dir}: INPUT.FORMAT {pred.cfg.INPUT.FORMAT!r} is not exported "
                          "(only BGR and RGB models)")
    model = _traceable_model(pred)
    image = trace_sample(pred.cfg)
    inference = _inference(pred.cfg.RISKMAP.MASK_THRESHOLD, pred.cfg.INPUT.FORMAT == "RGB")
    adapter = TracingAdapter(model, (image,), inference_func=inference)
    # before any file: a check that fails leaves no model without its sidecar
    check = check_detections(adapter, check_images) if len(check_images) else None
    with warnings.catch_warnings():
        # detectron2's shape asserts and Python-number conversions: constant in this model.
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        # torch deprecates TorchScript (torch.jit.trace, save) in favour of torch.export;
        # detectron2's export and libtorch robot stacks still use it.
        warnings.filterwarnings("ignore", message=r"`torch\.jit\.", category=FutureWarning)
        # The indices are those of kept detections, never negative.
        warnings.filterwarnings("ignore", message="Exporting aten::index operator")
        with atomic_path(out) as tmp:
            if fmt == "torchscript":
                traced = torch.jit.trace(adapter, (image,), check_trace=False)
                torch.jit.save(traced, str(tmp))
            else:
                torch.onnx.export(adapter, (image,), str(tmp), dynamo=False,
                                  opset_version=ONNX_OPSET, input_names=INPUT_NAMES,
                                  output_names=OUTPUT_NAMES,
                                  dynamic_axes={"image": {0: "height", 1: "width"}})
    meta = _metadata(pred, fmt, out, score_thresh)
    if check is not None:
        meta["check"] = check
    write_json(sidecar_path(out), meta, indent=2)
    return out
