"""Real detectron2 trainings on tiny synthetic data: learning, wandb, resume, gloo, weights."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from riskmap.config import ConfigError, load_config
from riskmap.training import epochs_to_iterations

REPO = Path(__file__).resolve().parent.parent
CPU_CONFIG = REPO / "configs" / "cpu" / "individual_plain.yaml"
DATASET = "tinysynth"
CATEGORIES = ["human", "rack", "door"]
# Small and quick: 64 px images, batch 2, wandb offline.
FAST = ["RISKMAP.DATASET", DATASET, "INPUT.MIN_SIZE_TRAIN", "(64,)", "INPUT.MAX_SIZE_TRAIN",
        "96", "INPUT.MIN_SIZE_TEST", "64", "INPUT.MAX_SIZE_TEST", "96", "SOLVER.IMS_PER_BATCH",
        "2", "DATALOADER.NUM_WORKERS", "0", "RISKMAP.WANDB.MODE", "offline"]


@pytest.fixture(scope="module")
def datasets_root(tmp_path_factory):
    """A synthetic dataset (8 train, 2 test images of 96x64 px) in every grouping."""
    from riskmap.coco_builder import build_coco
    from riskmap.synthetic import write_raw_dataset

    root = tmp_path_factory.mktemp("datasets")
    raw = write_raw_dataset(root.parent / "raw", 10, width=96, height=64, seed=3,
                            instances_per_image=(1, 3), categories=CATEGORIES, with_depth=False)
    build_coco(raw, root / DATASET, split=(8, 0, 2), seed=0, workers=1, progress=False)
    return root


@pytest.fixture()
def env(datasets_root, tmp_path, monkeypatch):
    """Process environment of a training: our datasets, wandb files in tmp, no API key."""
    from riskmap.datasets import register_all

    monkeypatch.setenv("DETECTRON2_DATASETS", str(datasets_root))
    monkeypatch.setenv("WANDB_DIR", str(tmp_path / "wandb"))
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("FVCORE_CACHE", str(tmp_path / "fvcore_cache"))
    (tmp_path / "wandb").mkdir()
    register_all(datasets_root)
    e = dict(os.environ)
    # wandb.init in this process leaves its service address here; a training subprocess
    # must start its own service, as it would outside the tests.
    e.pop("WANDB_SERVICE", None)
    e["PYTHONPATH"] = str(REPO) + os.pathsep + e.get("PYTHONPATH", "")
    return e


def _train_net(args, env, check=True, timeout=600):
    p = subprocess.run([sys.executable, str(REPO / "train_net.py"), *args], env=env,
                       capture_output=True, text=True, timeout=timeout, cwd=REPO)
    if check and p.returncode != 0:
        raise AssertionError(f"train_net.py failed ({p.returncode}):\n{p.stderr[-4000:]}")
    return p


def _metrics(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def read_wandb_records(run_file: Path) -> list:
    """Every protobuf Record of an offline ``run-<id>.wandb`` file (wandb's log format).

    The file: a 7-byte header, then 32 KiB blocks of records, each with a 7-byte header
    (crc32, length, type: 1 full, 2 first, 3 middle, 4 last).
    """
    from wandb.proto import wandb_internal_pb2 as pb

    data = run_file.read_bytes()
    assert data[:4] == b":W&B", f"{run_file} is not a wandb log"
    block, pos, buf, records = 32768, 7, b"", []
    while pos + 7 <= len(data):
        left = block - pos % block
        if left < 7:
            pos += left
            continue
        _, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
        pos += 7
        if length == 0 and kind == 0:
            pos += left - 7
            continue
        buf += data[pos:pos + length]
        pos += length
        if kind in (1, 4):
            r = pb.Record()
            r.ParseFromString(buf)
            records.append(r)
            buf = b""
    return records


def test_epochs_to_iterations():
    assert epochs_to_iterations(10, 7500, 2) == 37500
    assert epochs_to_iterations(5, 9, 2) == 23
    assert epochs_to_iterations(1, 8, 16) == 1
    assert epochs_to_iterations(0, 100, 2) == 0


def test_misspelt_key_and_unknown_grouping_fail_clearly(tmp_path):
    with pytest.raises(ConfigError, match=r"RISKMAP\.GROUPNG.*did you mean RISKMAP\.GROUPING"):
        load_config(str(CPU_CONFIG), ["RISKMAP.GROUPNG", "type"])
    bad = tmp_path / "bad.yaml"
    bad.write_text(f'_BASE_: "{CPU_CONFIG}"\nRISKMAP:\n  AUGMENT:\n    ENABLD: True\n')
    with pytest.raises(ConfigError, match=r"RISKMAP\.AUGMENT\.ENABLD.*bad\.yaml.*ENABLED"):
        load_config(str(bad))
    with pytest.raises(ConfigError, match="unknown RISKMAP.GROUPING 'typ'.*individual, type"):
        load_config(str(CPU_CONFIG), ["RISKMAP.GROUPING", "typ"])


def test_configs_differ_only_in_grouping_and_augmentation():
    import yaml

    for base, folder in (("Base-Industrial-MaskRCNN.yaml", "configs"),
                         ("Base-CPU-MaskRCNN.yaml", "configs/cpu")):
        for g in ("individual", "type", "safety"):
            for a in ("plain", "aug"):
                doc = yaml.safe_load((REPO / folder / f"{g}_{a}.yaml").read_text())
                assert doc == {"_BASE_": base, "RISKMAP": {
                    "GROUPING": g, "AUGMENT": {"ENABLED": a == "aug"}}}
                cfg = load_config(str(REPO / folder / f"{g}_{a}.yaml"))
                assert cfg.DATASETS.TRAIN == (f"{cfg.RISKMAP.DATASET}_{g}_train",)
                assert cfg.DATASETS.TEST == (f"{cfg.RISKMAP.DATASET}_{g}_test",)
    paper = load_config(str(REPO / "configs" / "safety_aug.yaml"))
    assert paper.MODEL.ROI_HEADS.NUM_CLASSES == 3 and paper.SOLVER.BASE_LR == 0.001
    assert paper.SOLVER.IMS_PER_BATCH == 2 and paper.SOLVER.MOMENTUM == 0.9
    assert (paper.RISKMAP.HEADS_EPOCHS, paper.RISKMAP.ALL_EPOCHS) == (10, 5)
    assert paper.INPUT.MAX_SIZE_TRAIN == 1280 and paper.MODEL.RESNETS.DEPTH == 50
    assert paper.OUTPUT_DIR == str(Path("runs") / "safety_aug")


def test_offline_model_zoo_weights_fail_fast_with_the_override(env, tmp_path):
    p = _train_net(["--config-file", str(REPO / "configs" / "safety_plain.yaml"),
                    *FAST, "OUTPUT_DIR", str(tmp_path / "run")], env, check=False, timeout=120)
    assert p.returncode != 0
    assert "model_final_f10217.pkl" in p.stderr
    assert "MODEL.WEIGHTS /path/to/model_final_f10217.pkl" in p.stderr
    assert "Traceback" not in p.stderr


def test_coco_heads_are_reinitialized_for_our_class_count(tmp_path):
    from detectron2.modeling import build_model

    from riskmap.weights import RiskmapCheckpointer

    coco = load_config(str(CPU_CONFIG), ["MODEL.ROI_HEADS.NUM_CLASSES", "80"])
    coco.MODEL.ROI_HEADS.NUM_CLASSES = 80
    src = build_model(coco)
    torch.save({"model": src.state_dict()}, tmp_path / "coco.pth")
    ours = build_model(load_config(str(CPU_CONFIG)))  # 16 individual classes
    before = {k: v.clone() for k, v in ours.state_dict().items()}
    RiskmapCheckpointer(ours).load(str(tmp_path / "coco.pth"))
    after = ours.state_dict()
    heads = ("roi_heads.box_predictor.cls_score", "roi_heads.box_predictor.bbox_pred",
             "roi_heads.mask_head.predictor")
    for k, v in after.items():
        if k.startswith(heads):
            assert torch.equal(v, before[k]), k  # left at the fresh initialization
            assert v.shape[0] in (17, 16 * 4, 16), k
        elif v.dtype.is_floating_point and "num_batches" not in k:
            assert torch.equal(v, src.state_dict()[k]), k


def test_learns_from_scratch_and_logs_to_wandb(env, tmp_path):
    """Data, masks, losses and evaluation are wired right: AP50 >= 50 on the training images."""
    from detectron2.engine import default_argument_parser

    from riskmap.training import main

    out = tmp_path / "learn"
    args = default_argument_parser().parse_args([
        "--config-file", str(CPU_CONFIG), *FAST, "RISKMAP.EVAL_SPLIT", "train",
        "RISKMAP.HEADS_EPOCHS", "15", "RISKMAP.ALL_EPOCHS", "25", "SOLVER.CHECKPOINT_PERIOD",
        "1000", "OUTPUT_DIR", str(out)])
    main(args)
    doc = json.loads((out / "results.json").read_text())
    assert doc["grouping"] == "individual" and doc["augment"] is False
    assert doc["iterations"] == {"heads": 60, "all": 100}
    per_class = doc["bbox"]["per_class_AP50"]
    assert len(per_class) == 16  # every individual class, null where it has no objects
    assert doc["bbox"]["AP50"] >= 50, doc["bbox"]
    assert set(doc["lookup_mean"]) == {"static", "dynamic", "human"}
    assert doc["lookup_remapped"]["bbox"]["AP50"] is not None
    assert (out / "heads" / "model_final.pth").is_file()
    assert (out / "all" / "model_final.pth").is_file()

    # The offline wandb run holds the training scalars and the evaluation table.
    runs = list((tmp_path / "wandb").glob("wandb/offline-run-*/run-*.wandb"))
    assert len(runs) == 1
    keys, config = set(), {}
    for r in read_wandb_records(runs[0]):
        kind = r.WhichOneof("record_type")
        if kind == "history":
            keys |= {i.key or "/".join(i.nested_key) for i in r.history.item}
        elif kind in ("run", "config"):  # the run record holds the initial config
            items = r.run.config.update if kind == "run" else r.config.update
            config.update({i.key: i.value_json for i in items})
    for k in ("total_loss", "loss_mask", "lr", "time", "global_iter", "eval/bbox/AP50"):
        assert k in keys, (k, sorted(keys))
    assert any(k.startswith("eval/per_class_AP50") for k in keys)
    assert json.loads(config["grouping"]) == "individual"
    assert json.loads(config["augment"]) is False
    assert "stage" in config
    tables = list(runs[0].parent.glob("files/media/table/eval/per_class_AP50*.table.json"))
    assert len(tables) == 1
    table = json.loads(tables[0].read_text())
    assert table["columns"] == ["task", "classes", "class", "AP50"]
    rows = {(r[0], r[1], r[2]): r[3] for r in table["data"]}
    assert rows[("bbox", "model", "human")] == pytest.approx(per_class["human"])
    assert ("bbox", "remapped", "static") in rows

    # --eval-only evaluates the run's final weights again and rewrites the same results.
    (out / "results.json").unlink()
    main(default_argument_parser().parse_args([
        "--eval-only", "--config-file", str(CPU_CONFIG), *FAST, "RISKMAP.EVAL_SPLIT", "train",
        "RISKMAP.WANDB.ENABLED", "False", "OUTPUT_DIR", str(out)]))
    again = json.loads((out / "results.json").read_text())
    assert again["bbox"]["AP50"] == pytest.approx(doc["bbox"]["AP50"])
    for k, v in doc["lookup_mean"].items():
        assert again["lookup_mean"][k] == (None if v is None else pytest.approx(v)), k


def test_resume_after_kill_in_stage_all(env, tmp_path):
    out = tmp_path / "resume"
    common = ["--config-file", str(CPU_CONFIG), *FAST, "RISKMAP.HEADS_EPOCHS", "1",
              "RISKMAP.ALL_EPOCHS", "3", "SOLVER.CHECKPOINT_PERIOD", "3",
              "OUTPUT_DIR", str(out)]
    p = _train_net([*common, "RISKMAP.KILL_AFTER_ITER", "7"], env, check=False)
    assert p.returncode == -9, p.stderr[-3000:]  # SIGKILL inside stage "all"
    heads_final = out / "heads" / "model_final.pth"
    assert heads_final.is_file() and not (out / "all" / "model_final.pth").exists()
    assert (out / "all" / "last_checkpoint").read_text().strip() == "model_0000005.pth"
    assert not (out / "results.json").exists()
    heads_state = {p.name: p.stat().st_mtime_ns for p in (out / "heads").iterdir()}
    time.sleep(0.01)

    p = _train_net(["--resume", *common], env)
    assert "Stage heads: finished earlier" in p.stderr + p.stdout
    assert {p.name: p.stat().st_mtime_ns for p in (out / "heads").iterdir()} == heads_state
    assert "Resuming from" in p.stderr + p.stdout or "Loading from" in p.stderr + p.stdout
    planned = json.loads((out / "results.json").read_text())["iterations"]
    assert planned == {"heads": 4, "all": 12}
    final = torch.load(out / "all" / "model_final.pth", map_location="cpu", weights_only=False)
    assert final["iteration"] == planned["all"] - 1
    iters = [m["iteration"] for m in _metrics(out / "all" / "metrics.json") if "iteration" in m]
    assert max(iters) == planned["all"] - 1
    # The resumed part started after the last checkpoint (iteration index 5), not at 0.
    log = (out / "log.txt").read_text()
    assert "Starting training from iteration 6" in log
    # Both processes logged into one wandb run (stable id, resume="allow").
    from riskmap.wandb_writer import run_id

    folders = [d.name for d in (tmp_path / "wandb").glob("wandb/offline-run-*")]
    assert len(folders) == 2, folders
    assert all(f.endswith("-" + run_id(out, "individual_plain")) for f in folders), folders


def test_two_cpu_processes_over_gloo(env, tmp_path):
    out = tmp_path / "ddp"
    p = _train_net(["--num-gpus", "2", "--config-file", str(CPU_CONFIG), *FAST,
                    "RISKMAP.HEADS_EPOCHS", "1", "RISKMAP.ALL_EPOCHS", "1",
                    "RISKMAP.WANDB.ENABLED", "False", "OUTPUT_DIR", str(out)], env)
    text = (out / "log.txt").read_text()
    assert "World size: 2" in text
    doc = json.loads((out / "results.json").read_text())
    assert doc["iterations"] == {"heads": 4, "all": 4}
    final = torch.load(out / "all" / "model_final.pth", map_location="cpu", weights_only=False)
    assert final["iteration"] == 3
    assert p.returncode == 0


def test_eval_period_writes_periodic_ap50_for_the_curves(env, tmp_path):
    """TEST.EVAL_PERIOD 2 over 2 + 4 iterations: evaluations after 2 (heads) and 4 (all), none
    after 6 (the final evaluation, results.json, covers it); the curves read all three."""
    from detectron2.engine import default_argument_parser

    from riskmap.curves import run_curves
    from riskmap.training import main

    out = tmp_path / "sweep" / "individual_plain"
    main(default_argument_parser().parse_args([
        "--config-file", str(CPU_CONFIG), *FAST, "RISKMAP.HEADS_EPOCHS", "0.5",
        "RISKMAP.ALL_EPOCHS", "1", "TEST.EVAL_PERIOD", "2", "TEST.DETECTIONS_PER_IMAGE", "10",
        "SOLVER.CHECKPOINT_PERIOD", "1000", "RISKMAP.WANDB.ENABLED", "False",
        "OUTPUT_DIR", str(out)]))
    doc = json.loads((out / "results.json").read_text())
    assert doc["iterations"] == {"heads": 2, "all": 4}
    evals = {s: _metrics(out / s / "evaluations.json") for s in ("heads", "all")}
    assert [(e["iteration"], e["global_iter"]) for e in evals["heads"]] == [(1, 2)]
    assert [(e["iteration"], e["global_iter"]) for e in evals["all"]] == [(1, 4)]
    for e in (*evals["heads"], *evals["all"]):
        # None: a model this young may detect nothing (COCOeval has no AP then).
        assert e["bbox/AP50"] is None or 0 <= e["bbox/AP50"] <= 100
        assert "segm/AP50" in e and "safety_bbox/AP50" in e
    # detectron2's writer also put them into metrics.json at their iteration.
    logged = [m["iteration"] for m in _metrics(out / "all" / "metrics.json") if "bbox/AP50" in m]
    assert logged == [1]
    c = run_curves(out)
    ap = [(p[0], p[1]) for p in c.ap50]
    assert ap == [(s, e["global_iter"]) for s in ("heads", "all") for e in evals[s]
                  if e["bbox/AP50"] is not None]
    if doc["bbox"]["AP50"] is not None:
        assert c.final_ap50[:2] == (6, pytest.approx(doc["bbox"]["AP50"]))
    assert [p[1] for p in c.loss][-1] == 6 and c.stage_ends == {"heads": 2, "all": 6}


def test_eval_period_must_not_be_negative():
    with pytest.raises(ConfigError, match="TEST.EVAL_PERIOD must be >= 0"):
        load_config(str(CPU_CONFIG), ["TEST.EVAL_PERIOD", "-1"])
