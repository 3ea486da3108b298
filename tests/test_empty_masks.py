"""Detections above the score threshold whose mask holds no pixel: counted by RunPredictor
(a warning per image), printed by ``tools/costmap.py --run``, recorded by the export's check.

The tiny run's mask probabilities sit about 0.5: binarized at 0.9 (a copy of the run with
``RISKMAP.MASK_THRESHOLD: 0.9``) every mask is empty, at the run's own 0.4 none is; each count
is checked against one made independently from the raw outputs."""

import json
import logging
import re
import shutil

import cv2
import numpy as np
import pytest
import torch
import torchvision  # noqa: F401  (registers the ops the TorchScript calls)
from inprocess import run_tool

from riskmap.engine.export import export_run, sidecar_path
from riskmap.engine.predictor import RunPredictor, count_empty_masks

SCORE = 0.05  # the tiny run scores about 0.08 at best


def raw_empty(masks) -> int:
    """The independent count: masks (N, H, W) whose pixel sum is 0."""
    return sum(int(np.asarray(m).sum() == 0) for m in masks)


@pytest.fixture(scope="module")
def runs(tiny_sweep, tmp_path_factory):
    """(the run, its copy binarizing masks at 0.9, the raw renders' paths)."""
    sweep, datasets = tiny_sweep
    run = sweep / "safety_plain"
    strict = tmp_path_factory.mktemp("strict") / "safety_plain"
    shutil.copytree(run, strict)
    cfg = strict / "config.yaml"
    text, n = re.subn(r"(\n\s+MASK_THRESHOLD:) [0-9.]+", r"\1 0.9", cfg.read_text())
    assert n == 1
    cfg.write_text(text)
    images = sorted((datasets.parent / "raw" / "images").glob("*.png"))[:3]
    return run, strict, images


def test_count_empty_masks_counts_masks_without_a_pixel():
    masks = np.zeros((3, 4, 5), bool)
    masks[1, 2, 3] = True
    assert count_empty_masks(masks) == 2 and count_empty_masks(torch.from_numpy(masks)) == 2
    assert count_empty_masks(np.zeros((0, 4, 5), bool)) == 0 and count_empty_masks(None) == 0


@pytest.mark.parametrize("which", ["strict", "own"])
def test_the_predictor_counts_empty_masks_per_image_and_in_total(runs, which, caplog):
    run, strict, images = runs
    pred = RunPredictor(strict if which == "strict" else run, score_thresh=SCORE)
    per_image = [raw_empty(pred(cv2.imread(str(p))).pred_masks.numpy()) for p in images]
    assert sum(per_image) > 0 if which == "strict" else sum(per_image) == 0
    with caplog.at_level(logging.WARNING, logger="riskmap.engine.predictor"):
        for path, expected in zip(images, per_image, strict=True):
            dets = pred.predict_safety(cv2.imread(str(path)))
            assert pred.last_empty_masks == expected == sum(not d["mask"].any() for d in dets)
    assert pred.empty_masks == sum(per_image) and pred.images == len(images)
    warned = [r for r in caplog.records if "empty mask" in r.getMessage()]
    assert len(warned) == sum(1 for n in per_image if n)  # once per image that has some


def test_costmap_run_prints_the_empty_mask_count_once(runs, tmp_path):
    run, strict, images = runs
    raw = images[0].parent.parent
    stem = images[0].stem
    expected = raw_empty(RunPredictor(strict, score_thresh=SCORE)(
        cv2.imread(str(images[0]))).pred_masks.numpy())
    args = ("--image", images[0], "--depth", raw / "depth" / f"{stem}.exr",
            "--camera", raw / "cameras" / f"{stem}.json", "--score-thresh", SCORE,
            "--size", "6", "6")
    r = run_tool("tools/costmap.py", "--run", strict, *args, "--out", tmp_path / "a")
    assert r.returncode == 0, r.stderr
    lines = [line for line in r.stderr.splitlines() if "empty mask" in line]
    assert lines == [f"warning: {expected} detections kept on 1 frames have an empty mask "
                     "(no pixel): they mark no margin"], r.stderr
    r = run_tool("tools/costmap.py", "--run", run, *args, "--out", tmp_path / "b")
    assert r.returncode == 0 and "empty mask" not in r.stderr + r.stdout


def test_the_exports_check_counts_the_exported_models_empty_masks(runs, tmp_path):
    _, strict, paths = runs
    images = [cv2.imread(str(p)) for p in paths]
    out = export_run(strict, "torchscript", tmp_path / "model.ts", score_thresh=SCORE,
                     check_images=images)
    model = torch.jit.load(str(out))
    with torch.no_grad():
        masks = [model(torch.from_numpy(image))[3].numpy() for image in images]
    check = json.loads(sidecar_path(out).read_text())["check"]
    assert check == {"images": 3, "detections": sum(len(m) for m in masks),
                     "empty_masks": sum(raw_empty(m) for m in masks)}
    assert check["empty_masks"] > 0
