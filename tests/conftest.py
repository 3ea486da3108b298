"""Fixtures shared by the test modules."""

import os

import pytest
from inprocess import REPO, run_python, start_python
from slurm_local import LocalSlurmCluster
from tiny_runs import CATEGORIES, DATASET

from riskmap.data.coco_builder import build_coco
from riskmap.data.synthetic import write_raw_dataset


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
    proc = start_python("-c", "import time; time.sleep(120)")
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
    root = tmp_path_factory.mktemp("tiny_sweep")
    raw = write_raw_dataset(root / "raw", 12, 96, 96, seed=0)
    build_coco(raw, root / "datasets" / "cpu_demo", split=(8, 2, 2), seed=0, workers=1)
    sweep = root / "sweep"
    env = dict(os.environ, DETECTRON2_DATASETS=str(root / "datasets"), WANDB_MODE="disabled")
    run_python("train_net.py", "--config-file", REPO / "configs" / "cpu" / "safety_plain.yaml",
               "OUTPUT_DIR", sweep / "safety_plain", "RISKMAP.HEADS_EPOCHS", "0.5",
               "RISKMAP.ALL_EPOCHS", "0.0", "RISKMAP.WANDB.ENABLED", "False",
               "DATALOADER.NUM_WORKERS", "0", env=env, check=True)
    return sweep, root / "datasets"


@pytest.fixture(scope="session")
def scenario_drives(tmp_path_factory):
    """Two tiny real scenario drives (Blender, ``standing`` and ``head_on``, 3 frames each
    at 64x48, 1 sample) as the demo renders them: the render folder."""
    # Imported here: the demo pulls in torch and detectron2, which most test runs never need.
    from riskmap.experiments import demo

    s = demo.DemoSettings(out=tmp_path_factory.mktemp("scenario_drives"), width=64,
                          height=48, sequence_frames=3, samples=1,
                          scenarios=("standing", "head_on"))
    return demo.scenarios_phase(s)


@pytest.fixture(scope="module")
def datasets_root(tmp_path_factory):
    """A synthetic dataset (8 train, 2 test images of 96x64 px) in every grouping, named
    :data:`tiny_runs.DATASET`: the datasets root (its raw renders in ``<root>/../raw``)."""
    root = tmp_path_factory.mktemp("datasets")
    raw = write_raw_dataset(root.parent / "raw", 10, width=96, height=64, seed=3,
                            instances_per_image=(1, 3), categories=CATEGORIES, with_depth=False)
    build_coco(raw, root / DATASET, split=(8, 0, 2), seed=0, workers=1, progress=False)
    return root
