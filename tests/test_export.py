"""tools/export_model.py: a really trained (tiny) run exported as TorchScript and as ONNX, run
with torch.jit.load and onnxruntime on renders, gives the run's own RunPredictor detections."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import onnxruntime
import pytest
import torch
import torchvision  # noqa: F401  (registers the roi_align and nms ops the TorchScript calls)
from detectron2.layers.mask_ops import paste_masks_in_image

# The tiny dataset (conftest's datasets_root: 96x64 renders) and its quick training options
# (tested at 64 px: the renders' own size).
from inprocess import load_tool
from tiny_runs import CPU_CONFIG, FAST

from riskmap.engine.export import paste_masks, sidecar_path
from riskmap.engine.predictor import RunPredictor

TOOL = "tools/export_model.py"
# After one iteration the individual grouping's 13 classes score about 0.08 at best, none
# above the predictor's default 0.5: both sides use 0.05 here.
SCORE_THRESH = 0.05
# Detections per image (detectron2's top-k after NMS), few to keep the test short.
MAX_DETECTIONS = 10
# Scores within this of the threshold may fall on either side of it (float rounding).
SCORE_MARGIN = 1e-4


@pytest.fixture(scope="module")
def trained_run(datasets_root, tmp_path_factory):
    """A CPU run trained for one iteration of stage heads on the tiny dataset, keeping at most
    MAX_DETECTIONS per image."""
    run = tmp_path_factory.mktemp("export") / "run"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DETECTRON2_DATASETS", str(datasets_root))
        mp.setenv("WANDB_MODE", "disabled")
        rc = load_tool("train_net.py").cli([
            "--config-file", str(CPU_CONFIG), *FAST, "OUTPUT_DIR", str(run),
            "RISKMAP.HEADS_EPOCHS", "0.25", "RISKMAP.ALL_EPOCHS", "0.0",
            "RISKMAP.WANDB.ENABLED", "False", "TEST.DETECTIONS_PER_IMAGE", str(MAX_DETECTIONS)])
    assert rc == 0 and (run / "heads" / "model_final.pth").is_file()
    return run


@pytest.fixture(scope="module")
def renders(datasets_root):
    paths = sorted((datasets_root.parent / "raw" / "images").glob("*.png"))
    assert len(paths) == 10
    return [cv2.imread(str(p), cv2.IMREAD_COLOR) for p in paths]


def export(run, fmt, out) -> int:
    return load_tool(TOOL).main([str(run), "--format", fmt, "--out", str(out),
                                  "--score-thresh", str(SCORE_THRESH)])


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return torchvision.ops.box_iou(torch.as_tensor(a), torch.as_tensor(b)).numpy()


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    union = (a | b).sum()
    return float((a & b).sum() / union) if union else 1.0


def assert_same_detections(ref: dict, got: dict) -> int:
    """Each detection clear of the threshold on one side has its twin on the other: same
    class, box IoU > 0.99, mask IoU > 0.99, score within 1e-4. Returns the count."""
    for a, b in ((ref, got), (got, ref)):
        clear = np.flatnonzero(a["scores"] > SCORE_THRESH + SCORE_MARGIN)
        if not len(clear):
            continue
        assert len(b["boxes"]), "the other side has no detection"
        iou = box_iou(a["boxes"][clear], b["boxes"])
        for row, i in enumerate(clear):
            j = int(np.argmax(np.where(b["classes"] == a["classes"][i], iou[row], -1)))
            assert b["classes"][j] == a["classes"][i] and iou[row, j] > 0.99, (i, iou[row])
            assert abs(b["scores"][j] - a["scores"][i]) < SCORE_MARGIN
            assert b["masks"][j].shape == a["masks"][i].shape
            assert mask_iou(a["masks"][i], b["masks"][j]) > 0.99, i
    assert np.all(np.diff(got["scores"]) <= 0), "scores not in descending order"
    return int((ref["scores"] > SCORE_THRESH + SCORE_MARGIN).sum())


def predictions(run, images) -> list[dict]:
    pred = RunPredictor(run, score_thresh=SCORE_THRESH)
    out = []
    for image in images:
        inst = pred(image)
        out.append({"boxes": inst.pred_boxes.tensor.numpy(), "scores": inst.scores.numpy(),
                    "classes": inst.pred_classes.numpy(), "masks": inst.pred_masks.numpy()})
    return out


def as_detections(outputs) -> dict:
    boxes, scores, classes, masks = (np.asarray(o) for o in outputs)
    assert boxes.dtype == np.float32 and classes.dtype == np.int64 and masks.dtype == bool
    return {"boxes": boxes, "scores": scores, "classes": classes, "masks": masks}


@pytest.fixture(scope="module")
def reference(trained_run, renders):
    return predictions(trained_run, renders)


def test_torchscript_export_gives_the_runs_detections(trained_run, renders, reference,
                                                      tmp_path):
    out = tmp_path / "robot" / "model.ts"
    assert export(trained_run, "torchscript", out) == 0
    model = torch.jit.load(str(out))
    compared = 0
    with torch.no_grad():
        for image, ref in zip(renders, reference):
            got = as_detections(t.numpy() for t in model(torch.from_numpy(image)))
            assert got["masks"].shape[1:] == image.shape[:2]
            compared += assert_same_detections(ref, got)
    assert compared >= 10, compared  # the comparison is not vacuous
    meta = json.loads(sidecar_path(out).read_text())
    pred = RunPredictor(trained_run)
    assert meta["classes"] == pred.classes and len(meta["safety"]) == len(pred.classes)
    assert meta["input"]["channels"] == "BGR" and meta["input"]["min_size_test"] == 64
    assert meta["score_thresh"] == SCORE_THRESH and meta["mask_threshold"] == \
        pred.cfg.RISKMAP.MASK_THRESHOLD
    assert meta["run"] == "run" and meta["weights"] == "heads/model_final.pth"


def test_onnx_export_gives_the_runs_detections(trained_run, renders, reference, tmp_path):
    out = tmp_path / "model.onnx"
    assert export(trained_run, "onnx", out) == 0
    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["image"]
    assert [o.name for o in session.get_outputs()] == ["boxes", "scores", "classes", "masks"]
    compared = 0
    for image, ref in zip(renders, reference):
        compared += assert_same_detections(ref, as_detections(session.run(None,
                                                                          {"image": image})))
    assert compared >= 10, compared
    # Any size runs (the image is not resized: a larger one gives masks of its size).
    big = cv2.resize(renders[0], (160, 120))
    assert session.run(None, {"image": big})[3].shape[1:] == (120, 160)


def test_a_run_without_final_weights_is_one_clear_error(trained_run, tmp_path, capsys):
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    shutil.copy(trained_run / "config.yaml", unfinished / "config.yaml")
    assert export(unfinished, "torchscript", tmp_path / "m.ts") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "model_final.pth" in err[0], err
    assert export(trained_run, "torchscript", tmp_path) == 2  # --out is a folder
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "is a folder" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["unfinished"]


def test_pasted_masks_are_detectron2s_cpu_masks_to_the_pixel():
    """The traceable paste against detectron2's (the predictor's) on CPU, with boxes up to
    the width where a whole-image paste spills over the +- 1 px that detectron2 pastes."""
    g = torch.Generator().manual_seed(0)
    h, w = 600, 800
    masks = torch.rand((6, 1, 28, 28), generator=g)
    masks[:, :, :, [0, -1]] = 1.0  # edges that are sure: what spills
    boxes = torch.tensor([[10.3, 20.7, 60.2, 90.9], [0.0, 0.0, 800.0, 600.0],
                          [100.5, 50.2, 650.8, 580.1], [700.2, 10.0, 799.9, 30.4],
                          [5.0, 5.0, 6.0, 6.0], [200.0, 300.0, 750.0, 320.0]])
    for thresh in (0.4, 0.5):
        want = paste_masks_in_image(masks[:, 0], boxes, (h, w), threshold=thresh)
        got = paste_masks(masks, boxes, h, w, thresh)
        assert got.dtype == torch.bool and torch.equal(got, want), thresh
    assert paste_masks(masks[:0], boxes[:0], h, w, 0.4).shape == (0, h, w)
