"""The CPU recipe learns on real renders: fine-tuned from the committed base weights for a few
dozen iterations, the safety model detects on held-out renders far above its untrained start.

Real Blender renders (seed 7: apart from the demo's 0 and the base weights' 1000), the demo's
dataset definition (instances under 144 px dropped), real detectron2 training and COCO
evaluation through train_net.py.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from inprocess import REPO, run_python

CONFIG = REPO / "configs" / "cpu" / "safety_plain.yaml"
DATASET = "learnrender"
COMMON = ["RISKMAP.DATASET", DATASET, "DATALOADER.NUM_WORKERS", "0",
          "RISKMAP.WANDB.ENABLED", "False", "SOLVER.CHECKPOINT_PERIOD", "1000"]


@pytest.fixture(scope="module")
def renders(tmp_path_factory) -> Path:
    """24 renders of 256x192 (16 train, 8 held out), COCO in every grouping."""
    from riskmap import render
    from riskmap.data.coco_builder import build_coco

    root = tmp_path_factory.mktemp("learn")
    raw = root / "raw"
    render.render_dataset(raw, num_images=24, resolution=(256, 192), samples=4, denoise=True,
                          seed=7, images_per_layout=6, progress=False)
    build_coco(raw, root / "datasets" / DATASET, split="16,0,8", seed=0, min_area=144,
               workers=1, progress=False)
    return root / "datasets"


def _run(args, datasets: Path, out: Path) -> dict:
    env = dict(os.environ, DETECTRON2_DATASETS=str(datasets), OMP_NUM_THREADS="2")
    run_python("train_net.py", "--config-file", CONFIG, *args, *COMMON, "OUTPUT_DIR", out,
               env=env, timeout=900, check=True)
    return json.loads((out / "results.json").read_text())


def _ap50(results: dict) -> float:
    return results["bbox"]["AP50"]


def test_recipe_learns_beyond_its_start_on_held_out_renders(renders, tmp_path):
    start = _run(["--eval-only"], renders, tmp_path / "start")
    trained = _run(["RISKMAP.HEADS_EPOCHS", "1", "RISKMAP.ALL_EPOCHS", "8"], renders,
                   tmp_path / "trained")
    assert trained["iterations"] == {"heads": 4, "all": 32}
    before, after = _ap50(start), _ap50(trained)
    # Measured: 3.4 -> 15.0 with the preset (192 px, res3 frozen in stage "all"); 6.6 -> 21.9
    # at 128 px training every layer. An untrained or broken recipe stays near its start.
    assert after >= 12.0 and after >= before + 10.0, (before, after)
