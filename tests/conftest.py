"""Fixtures shared by the test modules."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from slurm_local import LocalSlurmCluster

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def slurm(tmp_path_factory):
    """A real single-node SLURM per test module; its daemons are stopped by pid at the end."""
    cluster = LocalSlurmCluster(tmp_path_factory.mktemp("slurm"))
    cluster.start()
    try:
        yield cluster
    finally:
        cluster.stop()
        assert all(p.poll() is not None for p in cluster.procs.values())


@pytest.fixture()
def live_process():
    """A process that stays alive for the test (a stand-in for a training job)."""
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        yield proc
    finally:
        proc.kill()
        proc.wait()


@pytest.fixture(scope="session")
def tiny_sweep(tmp_path_factory):
    """A sweep folder with one really trained (tiny, CPU) run ``safety_plain``: a synthetic
    raw dataset of 12 images (8 train, 2 validation, 2 test; the raw folder is
    ``<datasets root>/../raw``), its COCO files in ``<root>/datasets``, the run trained for a
    moment and evaluated on the test split (saved predictions). Returns (sweep, datasets
    root)."""
    from riskmap.data.coco_builder import build_coco
    from riskmap.data.synthetic import write_raw_dataset

    root = tmp_path_factory.mktemp("tiny_sweep")
    raw = write_raw_dataset(root / "raw", 12, 96, 96, seed=0)
    build_coco(raw, root / "datasets" / "cpu_demo", split=(8, 2, 2), seed=0, workers=1)
    sweep = root / "sweep"
    env = dict(os.environ, DETECTRON2_DATASETS=str(root / "datasets"), WANDB_MODE="disabled")
    r = subprocess.run(
        [sys.executable, str(REPO / "train_net.py"), "--config-file",
         str(REPO / "configs" / "cpu" / "safety_plain.yaml"), "OUTPUT_DIR",
         str(sweep / "safety_plain"), "RISKMAP.HEADS_EPOCHS", "0.5", "RISKMAP.ALL_EPOCHS",
         "0.0", "RISKMAP.WANDB.ENABLED", "False", "DATALOADER.NUM_WORKERS", "0"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return sweep, root / "datasets"


@pytest.fixture(scope="session")
def scenario_drives(tmp_path_factory):
    """Two tiny real scenario drives (Blender, ``standing`` and ``head_on``, 3 frames each
    at 64x48, 1 sample) as the demo renders them: the render folder."""
    from riskmap.experiments import demo

    s = demo.DemoSettings(out=tmp_path_factory.mktemp("scenario_drives"), width=64,
                          height=48, sequence_frames=3, samples=1,
                          scenarios=("standing", "head_on"))
    return demo.scenarios_phase(s)
