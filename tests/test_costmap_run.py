"""Costmap from a really trained (tiny, CPU) run: the --run path of tools/costmap.py."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A synthetic raw dataset, its COCO files and a Mask R-CNN trained on it for a moment."""
    from riskmap.data.coco_builder import build_coco
    from riskmap.data.synthetic import write_raw_dataset

    root = tmp_path_factory.mktemp("costmap_run")
    raw = write_raw_dataset(root / "raw", 8, 96, 96, seed=0)
    build_coco(raw, root / "datasets" / "cpu_demo", split=(6, 1, 1), seed=0, workers=1)
    run = root / "run"
    env = dict(os.environ, DETECTRON2_DATASETS=str(root / "datasets"), WANDB_MODE="disabled")
    r = subprocess.run(
        [sys.executable, str(REPO / "train_net.py"), "--config-file",
         str(REPO / "configs" / "cpu" / "safety_aug.yaml"), "OUTPUT_DIR", str(run),
         "RISKMAP.HEADS_EPOCHS", "0.5", "RISKMAP.ALL_EPOCHS", "0.0",
         "RISKMAP.WANDB.ENABLED", "False", "DATALOADER.NUM_WORKERS", "0"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return raw, run


def test_cli_from_a_trained_run(tiny_run, tmp_path):
    raw, run = tiny_run
    out = tmp_path / "out"
    frame = lambda s: [str(raw / "images" / f"{s}.png"), str(raw / "depth" / f"{s}.exr"),
                       str(raw / "cameras" / f"{s}.json")]
    img, dep, cam = frame("000001")
    r = subprocess.run(
        [sys.executable, str(REPO / "tools" / "costmap.py"), "--run", str(run), "--image", img,
         "--depth", dep, "--camera", cam, "--out", str(out), "--score-thresh", "0.0",
         "--size", "6", "6", "--prev-frame", *frame("000000")],
        cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    for suffix in ("_semantic.pgm", "_semantic.yaml", "_classic.yaml", "_semantic_costs.npy",
                   "_classic_occupancy.npy", "_comparison.png"):
        assert (out / f"000001{suffix}").is_file(), suffix
    sem = np.load(out / "000001_semantic_costs.npy")
    assert sem.shape == (120, 120) and sem.dtype == np.uint8
    assert "frame 2/2" in r.stderr  # the earlier frame went through the model and the tracker
