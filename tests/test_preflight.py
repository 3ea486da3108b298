"""The sweep's preflight: each check fails on its own, naming what is missing, and then
nothing is submitted; a locked run folder refuses a second sweep."""

from __future__ import annotations

import json
import os
import shutil
import socket
from pathlib import Path

import pytest
import torch
from inprocess import REPO, run_tool

from riskmap.config import load_config
from riskmap.data.coco_builder import build_coco
from riskmap.data.synthetic import write_raw_dataset
from riskmap.engine import run_lock
from riskmap.experiments import sweep
from riskmap.experiments.preflight import preflight, preflight_report
from riskmap.utils.process import proc_start

DATASET = load_config(str(REPO / "configs" / "cpu" / "safety_plain.yaml")).RISKMAP.DATASET


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    """A tiny dataset under the CPU preset's name, in every grouping."""
    root = tmp_path_factory.mktemp("datasets")
    raw = write_raw_dataset(root.parent / "raw_pf", 6, width=48, height=32, seed=4)
    build_coco(raw, root / DATASET, split="4,0,2", seed=0, workers=1, progress=False)
    return root


@pytest.fixture()
def datasets(built, tmp_path, monkeypatch) -> Path:
    """A private copy of the built dataset (tests may break it), as DETECTRON2_DATASETS."""
    root = tmp_path / "datasets"
    shutil.copytree(built, root)
    monkeypatch.setenv("DETECTRON2_DATASETS", str(root))
    return root


def _check(tmp_path, *opts, only=("safety_plain",), cluster="local"):
    plan = sweep.plan_sweep("pf", tmp_path / "runs", "cpu", only=list(only), opts=list(opts))
    return plan, preflight(plan.runs, sweep.check_configs(plan), cluster)


def test_a_ready_sweep_passes(datasets, tmp_path):
    plan, findings = _check(tmp_path, only=sweep.run_names())
    assert findings == [] and len(plan.runs) == 6
    assert preflight_report(findings, "local") == "preflight (local): every run can start"


def test_missing_dataset_is_named(tmp_path, monkeypatch):
    monkeypatch.setenv("DETECTRON2_DATASETS", str(tmp_path / "empty"))
    _, findings = _check(tmp_path)
    assert {(f.run, f.check) for f in findings} == {("safety_plain", "datasets")}
    text = " ".join(f.message for f in findings)
    assert f"dataset {DATASET}_safety_train is not built" in text
    assert f"dataset {DATASET}_safety_test is not built" in text and "tools/build_coco.py" in text


def test_empty_dataset_is_named(datasets, tmp_path):
    ann = datasets / DATASET / "annotations" / "safety_test.json"
    doc = json.loads(ann.read_text())
    ann.write_text(json.dumps({**doc, "images": [], "annotations": []}))
    _, findings = _check(tmp_path)
    assert [(f.check, f"{DATASET}_safety_test" in f.message, "no images" in f.message)
            for f in findings] == [("datasets", True, True)]


def test_categories_that_differ_from_the_class_table_are_named(datasets, tmp_path):
    ann = datasets / DATASET / "annotations" / "safety_train.json"
    doc = json.loads(ann.read_text())
    doc["categories"][-1]["name"] = "person"
    ann.write_text(json.dumps(doc))
    _, findings = _check(tmp_path)
    assert [f.check for f in findings] == ["categories"]
    assert "'person'" in findings[0].message and "'human'" in findings[0].message


def test_unreachable_weights_are_named(datasets, tmp_path):
    _, findings = _check(tmp_path, "MODEL.WEIGHTS", str(tmp_path / "no_such.pth"))
    assert [f.check for f in findings] == ["weights"]
    assert "no_such.pth does not exist" in findings[0].message


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")
def test_cuda_without_a_gpu_is_named_for_local_runs_only(datasets, tmp_path):
    _, findings = _check(tmp_path, "MODEL.DEVICE", "cuda")
    assert [f.check for f in findings] == ["device"]
    assert "no CUDA GPU" in findings[0].message
    _, on_slurm = _check(tmp_path, "MODEL.DEVICE", "cuda", cluster="slurm")
    assert on_slurm == []


def test_a_locked_run_folder_is_named_and_the_cli_submits_nothing(datasets, tmp_path,
                                                                  live_process):
    """A live job (here a sleeping process) holds safety_plain's folder: the preflight names it,
    and a second sweep exits 2 with nothing submitted; once the holder is dead it runs past."""
    holder = live_process
    run_dir = tmp_path / "runs" / "pf" / "safety_plain"
    run_lock.acquire(run_dir, run_lock.LockHolder(
        pid=holder.pid, host=socket.gethostname(),
        started=proc_start(holder.pid)))
    _, findings = _check(tmp_path)
    assert [f.check for f in findings] == ["lock"]
    assert f"pid {holder.pid}" in findings[0].message

    res = run_tool("tools/sweep.py", "--preset", "cpu", "--name", "pf", "--runs-dir",
                   tmp_path / "runs", "--cluster", "local", "--only", "safety_plain",
                   cwd=tmp_path, env={**os.environ, "WANDB_MODE": "offline"})
    assert res.returncode == 2, res.stdout + res.stderr
    assert f"safety_plain: lock: run folder {run_dir} is being trained by" in res.stderr
    assert "nothing submitted" in res.stderr and "Traceback" not in res.stderr
    assert sorted(p.name for p in run_dir.iterdir()) == [run_lock.LOCK_FILE]
    assert not (tmp_path / "runs" / "pf" / "submitit").exists()
    holder.kill()
    holder.wait()
    _, findings = _check(tmp_path)
    assert findings == [], "a dead holder's lock is stale"


def test_another_built_dataset_is_suggested_by_its_config_key(datasets, tmp_path):
    """The CPU preset names cpu_demo; with only another dataset built, the message says how
    to train on it."""
    (datasets / DATASET).rename(datasets / "industrial")
    _, findings = _check(tmp_path)
    text = " ".join(f.message for f in findings)
    assert f"dataset {DATASET}_safety_train is not built" in text
    assert "append RISKMAP.DATASET industrial to the command" in text
    plan, findings = _check(tmp_path, "RISKMAP.DATASET", "industrial")
    assert findings == []
