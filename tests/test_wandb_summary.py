"""The sweep's wandb summary run as ``make demo`` ends it, read back from its real offline
files: Tables 2 (boxes, masks), 3 and 4, the gallery, the costmap and navigation figures, the
drive video as a wandb.Video, and a config of the sweep's settings (preset, images, seeds,
CPU kind and precision)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pandas as pd
from tiny_runs import offline_runs

from riskmap.engine.training import cpu_kind
from riskmap.experiments.demo import COSTMAP_RUN, DemoSettings, summary_phase
from riskmap.experiments.tables.summary import precision, sweep_settings


def table2(note: str) -> pd.DataFrame:
    df = pd.DataFrame({"grouping": ["safety", "safety"], "section": ["class", "average"],
                       "class": ["human", "all"], "plain": [30.0, 25.0], "aug": [35.0, 28.0]})
    df.attrs["note"] = note
    return df


def png(path, colour) -> str:
    cv2.imwrite(str(path), np.full((24, 32, 3), colour, np.uint8))
    return str(path)


def mp4(path) -> str:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 5, (32, 24))
    for k in range(5):
        writer.write(np.full((24, 32, 3), 40 * k, np.uint8))
    writer.release()
    assert path.stat().st_size > 0
    return str(path)


def sweep_folder(tmp_path):
    sweep = tmp_path / "sweep"
    for run, seed in (("safety_plain", 3), ("safety_aug", 5)):
        (sweep / run).mkdir(parents=True)
        (sweep / run / "config.yaml").write_text(
            f"SEED: {seed}\nRISKMAP:\n  WANDB:\n    PROJECT: riskmap-test\n    GROUP: sweep\n")
    (sweep / "sweep.json").write_text(json.dumps({
        "name": "sweep", "preset": "cpu", "cluster": "local",
        "runs": ["safety_plain", "safety_aug"], "opts": [], "seeds": None}))
    return sweep


def test_sweep_settings_read_the_preset_runs_seeds_and_precision(tmp_path):
    sweep = sweep_folder(tmp_path)
    got = sweep_settings(sweep)
    assert got["preset"] == "cpu" and got["runs"] == ["safety_plain", "safety_aug"]
    assert got["seeds"] == [3, 5] and got["cpu_kind"] == cpu_kind([])
    assert got["precision"] == precision(cpu_kind([])) and got["precision"] in ("fp32", "bf16")
    data = json.loads((sweep / "sweep.json").read_text())
    (sweep / "sweep.json").write_text(json.dumps({**data, "seeds": [0, 1],
                                                  "opts": ["SOLVER.AMP.ENABLED", "False"]}))
    got = sweep_settings(sweep)
    assert got["seeds"] == [0, 1] and (got["cpu_kind"], got["precision"]) == ("float32", "fp32")
    (sweep / "sweep.json").write_text(json.dumps({**data, "opts": ["SOLVER.AMP.ENABLED",
                                                                   "True"]}))
    assert sweep_settings(sweep)["precision"] == "bf16"


def test_the_demos_summary_run_holds_every_table_figure_the_video_and_the_settings(
        tmp_path, monkeypatch):
    sweep = sweep_folder(tmp_path)
    monkeypatch.delenv("WANDB_DIR", raising=False)
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("WANDB_MODE", "offline")
    s = DemoSettings(out=sweep)
    outputs = {"gallery": png(tmp_path / "gallery.png", 200),
               f"costmap_{COSTMAP_RUN}_figure": png(tmp_path / "costmap.png", 100),
               "table4_example": png(tmp_path / "example.png", 50),
               f"costmap_drive_{COSTMAP_RUN}_video": mp4(tmp_path / "drive.mp4")}
    frames = {"table3": pd.DataFrame({"map": ["classic"], "metric": ["coverage"],
                                      "value": [97.0]}),
              "table4": pd.DataFrame({"map": ["classic"], "metric": ["success"],
                                      "value": [92.4]})}
    line = summary_phase(s, {"frame": table2("boxes"), "mask_frame": table2("masks")}, None,
                         frames, outputs)
    assert line and "table3" in line and "drive_video" in line
    (doc,) = offline_runs(sweep)["summary"]
    assert doc["group"] == "sweep" and doc["job_type"] == "summary"
    assert {"table2", "table2_mask", "table3", "table4", "gallery", "costmap_figure",
            "navigation_example", "drive_video"} <= {k.split("/")[0] for k in doc["history"]}
    files = doc["file"].parent / "files" / "media"
    assert list(files.glob("videos/drive_video_*.mp4")), sorted(files.rglob("*"))
    assert list(files.glob("images/gallery_*.png"))
    config = doc["config"]
    kind = cpu_kind(s.sweep_opts)
    assert config["preset"] == s.preset and config["images"] == s.images
    assert config["seed"] == s.seed and config["seeds"] == [3, 5]
    assert config["cpu_kind"] == kind and config["precision"] == precision(kind)
    assert config["runs"] == ["safety_plain", "safety_aug"]
