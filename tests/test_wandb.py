"""wandb as a user of the offline run files sees it: a training run's config and summary, and
the one ``wandb/`` tree of a sweep's runs and its summary run (no wandb server, no mocks)."""

from __future__ import annotations

import json

import pytest
from tiny_runs import CPU_CONFIG, offline_runs

from riskmap.config import load_config


def test_training_run_config_and_final_summary(tmp_path, monkeypatch):
    """A run of a sweep logs into the sweep's wandb/ tree with the whole config (every
    RISKMAP key, SEED, the model); the final evaluation replaces a periodic evaluation's
    bbox/AP50 in the summary, and lookup (a) is logged beside lookup (b)."""
    from detectron2.utils.events import EventStorage

    from riskmap.engine.wandb_writer import WandbWriter, init_wandb, log_evaluation

    monkeypatch.delenv("WANDB_DIR", raising=False)
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("WANDB_MODE", "offline")
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "sweep.json").write_text("{}")
    cfg = load_config(str(CPU_CONFIG), ["SEED", "7", "OUTPUT_DIR", str(sweep / "type_plain"),
                                        "RISKMAP.GROUPING", "type"])
    run = init_wandb(cfg)
    with EventStorage(start_iter=1) as storage:  # what PeriodicEvaluation puts there
        storage.iter = 1
        storage.put_scalars(**{"bbox/AP50": 20.05, "total_loss": 1.5}, smoothing_hint=False)
        WandbWriter(run).write()
    final = {"bbox": {"AP": 10.0, "AP50": 23.93, "AP75": 5.0, "AP50-shelves": 40.0,
                      "AP50-trolleys": 20.0, "AP50-human": 30.0, "AP50-door": 10.0},
             "safety_bbox": {"AP50": 25.0, "AP50-static": 33.0, "AP50-human": 30.0}}
    log_evaluation(run, final, step=6)
    run.finish()

    runs = offline_runs(sweep)
    assert list(runs) == ["train"] and len(runs["train"]) == 1, runs  # in the sweep's tree
    doc = runs["train"][0]
    config, summary = doc["config"], doc["summary"]
    assert config["SEED"] == 7 and config["grouping"] == "type"
    for key in ("ALL_FREEZE_AT", "CLASS_WEIGHT_POWER", "DATASET", "STEPS_PER_EPOCH", "WANDB"):
        assert config["RISKMAP"][key] == json.loads(json.dumps(cfg.RISKMAP[key])), key
    assert set(config["RISKMAP"]) == set(cfg.RISKMAP)  # every RISKMAP key
    assert config["MODEL"]["META_ARCHITECTURE"] == cfg.MODEL.META_ARCHITECTURE
    assert config["MODEL"]["RESNETS"]["DEPTH"] == cfg.MODEL.RESNETS.DEPTH
    assert summary["bbox/AP50"] == pytest.approx(23.93)  # not the periodic 20.05
    assert summary["eval/bbox/AP50"] == pytest.approx(23.93)
    # lookup (a): the mean of the member classes (static: shelves, trolleys), (b) remapped
    assert summary["eval/lookup_mean/static"] == pytest.approx(30.0)
    assert summary["eval/safety_bbox/AP50"] == pytest.approx(25.0)
    tables = list(doc["file"].parent.glob("files/media/table/eval/per_class_AP50*.table.json"))
    rows = {(r[0], r[1], r[2]): r[3] for r in json.loads(tables[0].read_text())["data"]}
    assert rows[("bbox", "lookup_mean", "static")] == pytest.approx(30.0)
    assert rows[("bbox", "remapped", "static")] == pytest.approx(33.0)
