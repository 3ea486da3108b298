"""Real detectron2 trainings on tiny synthetic data: learning, wandb, resume, gloo, weights."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest
import torch
from inprocess import REPO, run_python
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tiny_runs import CPU_CONFIG, FAST, read_wandb_records, scratch_batch

from riskmap.config import ConfigError, load_config
from riskmap.engine.training import epochs_to_iterations, stage_iterations


@pytest.fixture()
def env(datasets_root, tmp_path, monkeypatch):
    """Process environment of a training: our datasets, wandb files in tmp, no API key."""
    from riskmap.data.datasets import register_all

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
    return e


def _metrics(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def tensorboard_steps(folder: Path, tag: str) -> list[int]:
    """Steps of ``tag`` in the TensorBoard event files of ``folder`` (one run), as TensorBoard
    shows them (events an interrupted attempt left past a restart purged)."""
    acc = EventAccumulator(str(folder))
    acc.Reload()
    return [e.step for e in acc.Scalars(tag)] if tag in acc.Tags()["scalars"] else []


def test_epochs_to_iterations():
    assert epochs_to_iterations(10, 7500, 2) == 37500
    assert epochs_to_iterations(5, 9, 2) == 23
    assert epochs_to_iterations(1, 8, 16) == 1
    assert epochs_to_iterations(0, 100, 2) == 0


PAPER_CONFIG = REPO / "configs" / "safety_aug.yaml"


def test_iterations_from_steps_per_epoch():
    paper = load_config(str(PAPER_CONFIG))
    # matterport: an epoch is STEPS_PER_EPOCH batches, whatever the training set's size.
    assert paper.RISKMAP.STEPS_PER_EPOCH == 1000
    assert stage_iterations(paper, None) == {"heads": 10000, "all": 5000}
    assert stage_iterations(paper, 7500) == {"heads": 10000, "all": 5000}
    odd = load_config(str(PAPER_CONFIG), ["RISKMAP.STEPS_PER_EPOCH", "7",
                                          "RISKMAP.HEADS_EPOCHS", "1.5", "RISKMAP.ALL_EPOCHS", "0"])
    assert stage_iterations(odd, None) == {"heads": 11, "all": 0}
    # 0 = a full pass: ceil(epochs * images / IMS_PER_BATCH), and then the count is needed.
    cpu = load_config(str(CPU_CONFIG))
    assert cpu.RISKMAP.STEPS_PER_EPOCH == 0 and cpu.SOLVER.IMS_PER_BATCH == 4
    assert stage_iterations(cpu, 10) == {"heads": 3, "all": 15}
    with pytest.raises(ValueError, match="STEPS_PER_EPOCH 0"):
        stage_iterations(cpu, None)
    with pytest.raises(ConfigError, match="STEPS_PER_EPOCH must be >= 0"):
        load_config(str(CPU_CONFIG), ["RISKMAP.STEPS_PER_EPOCH", "-1"])


def test_images_without_annotations_are_not_counted(tmp_path, monkeypatch):
    """An epoch of STEPS_PER_EPOCH 0 passes over the images detectron2 trains on."""
    from riskmap.data.coco_builder import build_coco
    from riskmap.data.datasets import register_all
    from riskmap.data.synthetic import write_raw_dataset
    from riskmap.engine.training import count_training_images, plan_iterations

    # One object per image, a laptop or a human: laptops are background in "safety", so
    # there those images have no annotation, in "individual" every image has one.
    raw = write_raw_dataset(tmp_path / "raw", 12, width=32, height=32, seed=1,
                            instances_per_image=(1, 1), categories=["laptop", "human"],
                            with_depth=False)
    build_coco(raw, tmp_path / "ds" / "emptysynth", split=(12, 0, 0), seed=0, workers=1,
               progress=False)
    monkeypatch.setenv("DETECTRON2_DATASETS", str(tmp_path / "ds"))
    register_all(tmp_path / "ds")
    coco = json.loads((tmp_path / "ds" / "emptysynth" / "annotations" / "safety_train.json")
                      .read_text())
    annotated = {a["image_id"] for a in coco["annotations"]}
    assert len(coco["images"]) == 12 and 0 < len(annotated) < 12, len(annotated)
    opts = ["RISKMAP.DATASET", "emptysynth", "RISKMAP.STEPS_PER_EPOCH", "0",
            "SOLVER.IMS_PER_BATCH", "1", "RISKMAP.HEADS_EPOCHS", "1", "RISKMAP.ALL_EPOCHS", "2"]
    safety = load_config(str(REPO / "configs" / "cpu" / "safety_plain.yaml"), opts)
    assert count_training_images(safety) == len(annotated)
    assert plan_iterations(safety) == {"heads": len(annotated), "all": 2 * len(annotated)}
    individual = load_config(str(CPU_CONFIG), opts)
    assert plan_iterations(individual) == {"heads": 12, "all": 24}
    unfiltered = load_config(str(REPO / "configs" / "cpu" / "safety_plain.yaml"),
                             [*opts, "DATALOADER.FILTER_EMPTY_ANNOTATIONS", "False"])
    assert count_training_images(unfiltered) == 12


def test_amp_config_is_honoured_on_cpu_with_a_warning_where_bf16_is_emulated(monkeypatch,
                                                                            caplog):
    from detectron2.engine import SimpleTrainer

    from riskmap.engine import training

    intel = "processor\t: 0\nflags\t\t: fpu sse2 avx2 avx512f avx512_bf16 amx_bf16 amx_tile\n"
    amd = "processor\t: 0\nflags\t\t: fpu sse2 avx2 fma\n"
    arm = "processor\t: 0\nFeatures\t: fp asimd sve bf16 i8mm\n"
    assert training.cpu_has_native_bf16(intel) and training.cpu_has_native_bf16(arm)
    assert not training.cpu_has_native_bf16(amd) and not training.cpu_has_native_bf16("")
    cfg = load_config(str(REPO / "configs" / "cpu" / "safety_plain.yaml"))
    assert not cfg.SOLVER.AMP.ENABLED and cfg.MODEL.DEVICE == "cpu"  # the presets opt in
    amp = load_config(str(REPO / "configs" / "cpu" / "safety_plain.yaml"),
                      ["SOLVER.AMP.ENABLED", "True"])
    model = torch.nn.Linear(2, 1)
    opt = torch.optim.SGD(model.parameters(), lr=0.1)
    for native in (True, False):
        monkeypatch.setattr(training, "cpu_has_native_bf16", lambda native=native: native)
        caplog.clear()
        assert type(training.build_step_trainer(cfg, model, [], opt)) is SimpleTrainer
        assert type(training.build_step_trainer(amp, model, [], opt)) is \
            training.CPUAutocastTrainer
        warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
        if native:
            assert not warned, warned
        else:
            assert len(warned) == 1 and "emulated" in warned[0] and "bench_train_step" in warned[0]
            assert "SOLVER.AMP.ENABLED False" in warned[0]
        assert training.cpu_amp_opts() == (["SOLVER.AMP.ENABLED", "True"] if native else [])
        assert training.cpu_amp_opts(["SOLVER.AMP.ENABLED", "False"]) == []


def test_paper_preset_stage_configs_follow_matterport():
    """Clipping at global norm 5, a constant lr 1e-3 from the first iteration of each stage."""
    from detectron2.solver import build_lr_scheduler

    from riskmap.engine.training import Trainer, stage_config

    paper = load_config(str(PAPER_CONFIG))
    iterations = stage_iterations(paper, None)
    for stage, freeze in (("heads", 5), ("all", 0)):
        c = stage_config(paper, stage, iterations[stage], "weights.pth")
        assert c.MODEL.BACKBONE.FREEZE_AT == freeze and c.SOLVER.MAX_ITER == iterations[stage]
        clip = c.SOLVER.CLIP_GRADIENTS
        assert (clip.ENABLED, clip.CLIP_TYPE, clip.CLIP_VALUE, clip.NORM_TYPE) == (
            True, "full_model", 5.0, 2.0)
        assert c.SOLVER.WARMUP_ITERS == 0 and c.SOLVER.STEPS == ()
        model = torch.nn.Linear(2, 2)
        optimizer = Trainer.build_optimizer(c, model)
        scheduler = build_lr_scheduler(c, optimizer)
        lrs = []
        for _ in range(3):
            lrs.append(optimizer.param_groups[0]["lr"])
            optimizer.step()
            scheduler.step()
        assert lrs == [0.001] * 3, (stage, lrs)
    # The CPU preset keeps its own schedule: full passes, warm-up, no clipping.
    cpu = stage_config(load_config(str(CPU_CONFIG)), "all", 50, "")
    assert cpu.RISKMAP.STEPS_PER_EPOCH == 0 and cpu.SOLVER.WARMUP_ITERS == 20
    assert not cpu.SOLVER.CLIP_GRADIENTS.ENABLED


def test_stage_all_freezes_what_all_freeze_at_says():
    from riskmap.engine.training import describe_schedule, stage_config

    cfg = load_config(str(CPU_CONFIG), ["RISKMAP.ALL_FREEZE_AT", "3",
                                        "RISKMAP.STEPS_PER_EPOCH", "10"])
    assert stage_config(cfg, "all", 5, "w.pth").MODEL.BACKBONE.FREEZE_AT == 3
    assert stage_config(cfg, "heads", 5, "w.pth").MODEL.BACKBONE.FREEZE_AT == 5
    assert any("stage all: 6 epochs = 60 iterations, FREEZE_AT 3" in line
               for line in describe_schedule(cfg))
    with pytest.raises(ConfigError, match="RISKMAP.ALL_FREEZE_AT.*0 to 5"):
        load_config(str(CPU_CONFIG), ["RISKMAP.ALL_FREEZE_AT", "6"])


def test_full_model_clipping_scales_all_gradients_by_one_global_norm():
    from riskmap.engine.training import Trainer, stage_config

    c = stage_config(load_config(str(PAPER_CONFIG), ["SOLVER.WEIGHT_DECAY", "0.0",
                                                     "SOLVER.MOMENTUM", "0.0"]), "all", 10, "")
    model = torch.nn.Module()
    model.a = torch.nn.Parameter(torch.zeros(1))
    model.b = torch.nn.Parameter(torch.zeros(1))
    optimizer = Trainer.build_optimizer(c, model)
    # Gradients 30 and 40: global norm 50 -> both scaled by 5/50 (per-parameter norm
    # clipping would give 5 and 5, none at all 30 and 40).
    model.a.grad = torch.tensor([30.0])
    model.b.grad = torch.tensor([40.0])
    optimizer.step()
    lr = c.SOLVER.BASE_LR
    assert model.a.item() == pytest.approx(-3.0 * lr) and model.b.item() == pytest.approx(-4.0 * lr)
    # Within the norm nothing changes.
    model.a.grad = torch.tensor([3.0])
    model.b.grad = torch.tensor([0.0])
    optimizer.step()
    assert model.a.item() == pytest.approx(-6.0 * lr)
    with pytest.raises(ConfigError, match="CLIP_TYPE 'global'.*full_model"):
        load_config(str(PAPER_CONFIG), ["SOLVER.CLIP_GRADIENTS.CLIP_TYPE", "global"])


def test_dry_run_schedule_of_the_paper_preset():
    from riskmap.engine.training import describe_schedule

    text = "\n".join(describe_schedule(load_config(str(PAPER_CONFIG))))
    assert "RISKMAP.STEPS_PER_EPOCH 1000 iterations per epoch" in text
    assert "stage heads: 10 epochs = 10000 iterations, FREEZE_AT 5, init https://" in text
    assert "stage all: 5 epochs = 5000 iterations, FREEZE_AT 0, init heads/model_final.pth" in text
    assert text.count("lr 0.001 constant, no warm-up, gradient clipping: L2 norm of all "
                      "gradients together <= 5 (full_model)") == 2


def test_from_scratch_switches_frozen_bn_to_group_norm_and_trains():
    """MODEL.WEIGHTS "" on the paper preset: GroupNorm (logged), a frozen stem still builds, and
    the first iterations give sane finite losses (frozen BN of random weights: total ~100 at
    64 px)."""
    import logging

    from detectron2.layers import FrozenBatchNorm2d
    from detectron2.modeling import build_model
    from detectron2.utils.events import EventStorage

    from riskmap.engine.training import Trainer, stage_config

    records = []
    handler = logging.Handler()
    handler.emit = records.append
    log = logging.getLogger("riskmap.config")
    log.addHandler(handler)
    try:
        cfg = load_config(str(PAPER_CONFIG), ["MODEL.WEIGHTS", "", "MODEL.DEVICE", "cpu"])
        pretrained = load_config(str(PAPER_CONFIG), ["MODEL.DEVICE", "cpu"])
    finally:
        log.removeHandler(handler)
    assert (cfg.MODEL.RESNETS.NORM, cfg.MODEL.FPN.NORM) == ("GN", "GN")
    assert (pretrained.MODEL.RESNETS.NORM, pretrained.MODEL.FPN.NORM) == ("FrozenBN", "")
    (notice,) = [r.getMessage() for r in records]
    assert "MODEL.RESNETS.NORM and MODEL.FPN.NORM" in notice and '"GN"' in notice
    # An explicit trainable norm is kept.
    bn = load_config(str(PAPER_CONFIG), ["MODEL.WEIGHTS", "", "MODEL.RESNETS.NORM", "BN"])
    assert (bn.MODEL.RESNETS.NORM, bn.MODEL.FPN.NORM) == ("BN", "")

    heads = stage_config(cfg, "heads", 2, "")
    torch.manual_seed(0)
    model = build_model(heads)
    bottom_up = model.backbone.bottom_up
    assert not any(isinstance(m, FrozenBatchNorm2d) for m in model.modules())
    assert any(isinstance(m, torch.nn.GroupNorm) for m in bottom_up.modules())
    assert any(isinstance(m, torch.nn.GroupNorm) for m in model.backbone.modules()
               if m not in set(bottom_up.modules()))
    assert not any(p.requires_grad for p in bottom_up.parameters())  # FREEZE_AT 5
    model.train()
    optimizer = Trainer.build_optimizer(heads, model)
    totals = []
    with EventStorage(0):
        for _ in range(2):
            losses = model(scratch_batch())
            total = sum(losses.values())
            assert all(torch.isfinite(v) for v in losses.values()), losses
            totals.append(total.item())
            optimizer.zero_grad()
            total.backward()
            optimizer.step()
    assert max(totals) < 10, totals


def test_misspelt_key_and_unknown_grouping_fail_clearly(tmp_path):
    with pytest.raises(ConfigError, match=r"RISKMAP\.GROUPNG.*did you mean RISKMAP\.GROUPING"):
        load_config(str(CPU_CONFIG), ["RISKMAP.GROUPNG", "type"])
    bad = tmp_path / "bad.yaml"
    bad.write_text(f'_BASE_: "{CPU_CONFIG}"\nRISKMAP:\n  AUGMENT:\n    ENABLD: True\n')
    with pytest.raises(ConfigError, match=r"RISKMAP\.AUGMENT\.ENABLD.*bad\.yaml.*ENABLED"):
        load_config(str(bad))
    with pytest.raises(ConfigError, match="unknown RISKMAP.GROUPING 'typ'.*individual, type"):
        load_config(str(CPU_CONFIG), ["RISKMAP.GROUPING", "typ"])
    with pytest.raises(ConfigError, match="unknown RISKMAP.CLASS_HEAD_INIT 'tiled'.*agnostic"):
        load_config(str(CPU_CONFIG), ["RISKMAP.CLASS_HEAD_INIT", "tiled"])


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
    p = run_python("train_net.py", "--config-file", REPO / "configs" / "safety_plain.yaml",
                   *FAST, "OUTPUT_DIR", tmp_path / "run", env=env, timeout=120)
    assert p.returncode != 0
    assert "model_final_f10217.pkl" in p.stderr
    assert "MODEL.WEIGHTS /path/to/model_final_f10217.pkl" in p.stderr
    # Training from scratch is suggested as it works: with GroupNorm, not frozen BatchNorm.
    assert 'MODEL.WEIGHTS "" to train from scratch' in p.stderr
    assert 'MODEL.RESNETS.NORM and MODEL.FPN.NORM become "GN"' in p.stderr
    assert "Traceback" not in p.stderr


@pytest.mark.parametrize("head_init", ["random", "agnostic"])
def test_coco_heads_are_reinitialized_for_our_class_count(tmp_path, head_init):
    from detectron2.modeling import build_model

    from riskmap.engine.weights import RiskmapCheckpointer

    coco = load_config(str(CPU_CONFIG), ["MODEL.ROI_HEADS.NUM_CLASSES", "80"])
    coco.MODEL.ROI_HEADS.NUM_CLASSES = 80
    src = build_model(coco)
    torch.save({"model": src.state_dict()}, tmp_path / "coco.pth")
    ours = build_model(load_config(str(CPU_CONFIG)))  # 16 individual classes
    before = {k: v.clone() for k, v in ours.state_dict().items()}
    RiskmapCheckpointer(ours, class_head_init=head_init).load(str(tmp_path / "coco.pth"))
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

    from riskmap.engine.training import main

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
    # the CPU preset's class-weighted loss, from the training set's counts
    assert "Box classification loss weighted by class (power 0.5)" in (out / "log.txt").read_text()

    # The offline wandb run holds the training scalars and the evaluation table. finish()
    # only informs wandb's service, which closes the run file later; its teardown waits for
    # that (a process's atexit does the same), else the last records can still be unwritten.
    import wandb

    wandb.teardown()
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
    # A test-only hook (tests/fault_injection.py) kills the process after iteration 7 of "all".
    p = run_python("tests/fault_injection.py", "--kill-after-iter", "7", "--kill-stage", "all",
                   "--", *common, env=env)
    assert p.returncode == -9, p.stderr[-3000:]  # SIGKILL inside stage "all"
    heads_final = out / "heads" / "model_final.pth"
    assert heads_final.is_file() and not (out / "all" / "model_final.pth").exists()
    assert (out / "all" / "last_checkpoint").read_text().strip() == "model_0000005.pth"
    assert not (out / "results.json").exists()
    heads_state = {p.name: p.stat().st_mtime_ns for p in (out / "heads").iterdir()}
    time.sleep(0.01)

    p = run_python("train_net.py", "--resume", *common, env=env, check=True)
    assert "Stage heads: finished earlier" in p.stderr + p.stdout
    assert {p.name: p.stat().st_mtime_ns for p in (out / "heads").iterdir()} == heads_state
    # This process loaded stage all's last checkpoint (iteration index 5) and went on at 6.
    text = p.stderr + p.stdout
    assert f"Loading from {out / 'all' / 'model_0000005.pth'}" in text, text[-3000:]
    assert "Starting training from iteration 6" in text
    assert "Starting training from iteration 0" not in text
    planned = json.loads((out / "results.json").read_text())["iterations"]
    assert planned == {"heads": 4, "all": 12}
    # Each stage's config (what the sweep status reads for "all 7/12").
    from riskmap.experiments.sweep.status import run_progress

    assert run_progress(out) == "all 12/12"
    final = torch.load(out / "all" / "model_final.pth", map_location="cpu", weights_only=False)
    assert final["iteration"] == planned["all"] - 1
    iters = [m["iteration"] for m in _metrics(out / "all" / "metrics.json") if "iteration" in m]
    assert max(iters) == planned["all"] - 1
    # A finished stage keeps only its final weights: the periodic ones served to resume it.
    for stage in ("heads", "all"):
        assert [f.name for f in (out / stage).glob("model_*.pth")] == ["model_final.pth"], stage
    # One TensorBoard stream in the run folder: "all" goes on after heads' 4 iterations, over
    # the kill and the resume (detectron2 writes every 20 iterations and at a stage's end).
    assert tensorboard_steps(out, "total_loss") == [3, 15]
    assert not list(out.glob("*/events.out.tfevents.*"))
    # The resumed part started after the last checkpoint (iteration index 5), not at 0.
    log = (out / "log.txt").read_text()
    assert "Starting training from iteration 6" in log
    # Both processes logged into one wandb run (stable id, resume="allow").
    from riskmap.engine.wandb_writer import run_id

    folders = [d.name for d in (tmp_path / "wandb").glob("wandb/offline-run-*")]
    assert len(folders) == 2, folders
    assert all(f.endswith("-" + run_id(out, "individual_plain")) for f in folders), folders


def test_stage_all_starts_from_heads_and_heads_keeps_the_resnet_frozen(env, tmp_path,
                                                                        monkeypatch):
    """The model at iteration 0 of each stage: "all" holds heads' final weights, and during
    "heads" (FREEZE_AT 5) every ResNet parameter stays put while FPN, RPN and ROI heads learn."""
    from detectron2.engine import default_argument_parser

    from riskmap.engine import training

    starts = {}

    class StartRecorder(training.Trainer):
        def train(self):
            starts[self.stage] = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
            return super().train()

    monkeypatch.setattr(training, "Trainer", StartRecorder)
    out = tmp_path / "stages"
    training.main(default_argument_parser().parse_args([
        "--config-file", str(CPU_CONFIG), *FAST, "RISKMAP.HEADS_EPOCHS", "0.5",
        "RISKMAP.ALL_EPOCHS", "0.25", "RISKMAP.WANDB.ENABLED", "False",
        # no warm-up: at its first factors, two float32 steps can move a weight by less than
        # its rounding step, which would look like a frozen parameter
        "SOLVER.WARMUP_ITERS", "0",
        "SOLVER.CHECKPOINT_PERIOD", "1000", "OUTPUT_DIR", str(out)]))
    assert json.loads((out / "results.json").read_text())["iterations"] == {"heads": 2, "all": 1}
    heads_final = torch.load(out / "heads" / "model_final.pth", map_location="cpu",
                             weights_only=False)["model"]
    assert set(starts) == {"heads", "all"}
    assert set(starts["all"]) == set(heads_final)
    for k, v in heads_final.items():
        assert torch.equal(starts["all"][k], v), k

    params = {n for n, _ in StartRecorder.build_model(load_config(str(CPU_CONFIG)))
              .named_parameters()}
    groups = {"backbone.bottom_up.": [], "backbone.fpn_": [], "proposal_generator.": [],
              "roi_heads.": []}
    for name in params:
        prefix = next((g for g in groups if name.startswith(g)), None)
        assert prefix is not None, name  # every parameter is in one of the four parts
        groups[prefix].append(name)
    assert all(groups.values()), {g: len(v) for g, v in groups.items()}
    for name in groups["backbone.bottom_up."]:
        assert torch.equal(starts["heads"][name], heads_final[name]), name
    for prefix in ("backbone.fpn_", "proposal_generator.", "roi_heads."):
        for name in groups[prefix]:
            assert not torch.equal(starts["heads"][name], heads_final[name]), name

    # --eval-only with the from-scratch command line (MODEL.WEIGHTS "") evaluates the run's
    # final weights, not a random model.
    training.main(default_argument_parser().parse_args([
        "--eval-only", "--config-file", str(CPU_CONFIG), *FAST, "MODEL.WEIGHTS", "",
        "RISKMAP.WANDB.ENABLED", "False", "OUTPUT_DIR", str(out)]))
    assert f"Evaluating weights {out / 'all' / 'model_final.pth'}" in (out / "log.txt").read_text()


def test_two_cpu_processes_over_gloo(env, tmp_path):
    out = tmp_path / "ddp"
    p = run_python("train_net.py", "--num-gpus", "2", "--config-file", CPU_CONFIG, *FAST,
                   "RISKMAP.HEADS_EPOCHS", "1", "RISKMAP.ALL_EPOCHS", "1",
                   "RISKMAP.WANDB.ENABLED", "False", "OUTPUT_DIR", out, env=env, check=True)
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

    from riskmap.engine.training import main
    from riskmap.experiments.curves import run_curves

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
    # detectron2's writer also put them into metrics.json at their iteration, and the lines
    # stay in iteration order (the evaluation's came after the last iteration's).
    logged = [m["iteration"] for m in _metrics(out / "all" / "metrics.json") if "bbox/AP50" in m]
    assert logged == [1]
    for s in ("heads", "all"):
        iters = [m["iteration"] for m in _metrics(out / s / "metrics.json")]
        assert iters == sorted(set(iters)) and iters[-1] == doc["iterations"][s] - 1, (s, iters)
    from riskmap.experiments.sweep.status import format_status, sweep_status

    rows = sweep_status(out.parent)  # what tools/sweep.py --status prints
    assert [(r["run"], r["state"], r["progress"]) for r in rows] == [
        ("individual_plain", "finished", "all 4/4")]
    assert "all 4/4" in format_status(rows)
    # TensorBoard: the evaluations at global iterations 2 and 4 (steps 1 and 3), the losses
    # at each stage's end (steps 1 and 5), on one axis.
    assert tensorboard_steps(out, "bbox/AP50") == [1, 3]
    assert tensorboard_steps(out, "total_loss") == [1, 5]
    c = run_curves(out)
    ap = [(p[0], p[1]) for p in c.ap50]
    assert ap == [(s, e["global_iter"]) for s in ("heads", "all") for e in evals[s]
                  if e["bbox/AP50"] is not None]
    if doc["bbox"]["AP50"] is not None:
        assert c.final_ap50[:2] == (6, pytest.approx(doc["bbox"]["AP50"]))
    assert [p[1] for p in c.loss][-1] == 6 and c.stage_ends == {"heads": 2, "all": 6}


def test_resumed_stage_writes_no_iteration_twice(tmp_path):
    """A stage resumed at iteration 6 after an attempt that logged up to 7: metrics.json drops
    the old lines from 6 on, TensorBoard purges the old steps from 6 + offset on."""
    from detectron2.utils.events import EventStorage

    from riskmap.engine.training import MetricsWriter, RunTensorboardWriter

    def attempt(start: int, stop: int, value: float):
        writers = [MetricsWriter(tmp_path / "all" / "metrics.json", window_size=1),
                   RunTensorboardWriter(str(tmp_path), step_offset=4, window_size=1)]
        for w in writers:
            w.start_at(start)
        with EventStorage(start) as storage:
            for it in range(start, stop):
                storage.iter = it
                storage.put_scalar("total_loss", value + it)
                if it == start:  # an evaluation's scalar, written with the next iteration's
                    storage.put_scalar("bbox/AP50", 50.0, smoothing_hint=False)
                if it % 2:
                    for w in writers:
                        w.write()
        for w in writers:
            w.close()

    (tmp_path / "all").mkdir()
    attempt(0, 8, 0.0)
    attempt(6, 12, 100.0)
    rows = _metrics(tmp_path / "all" / "metrics.json")
    assert [r["iteration"] for r in rows] == [0, 1, 3, 5, 6, 7, 9, 11]
    assert [r.get("total_loss") for r in rows] == [None, 1, 3, 5, None, 107, 109, 111]
    acc = EventAccumulator(str(tmp_path))
    acc.Reload()
    assert [(e.step, e.value) for e in acc.Scalars("total_loss")] == [
        (5, 1), (7, 3), (9, 5), (11, 107), (13, 109), (15, 111)]
    assert [e.step for e in acc.Scalars("bbox/AP50")] == [4, 10]


def test_eval_period_must_not_be_negative():
    with pytest.raises(ConfigError, match="TEST.EVAL_PERIOD must be >= 0"):
        load_config(str(CPU_CONFIG), ["TEST.EVAL_PERIOD", "-1"])
