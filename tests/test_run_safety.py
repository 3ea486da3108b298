"""Run folders and config files from elsewhere: every YAML is read safely (a Python tag is one
``error:`` line and runs nothing), a run whose config, class table and weights disagree is
refused by every reader, ``reevaluate --write`` keeps a backup, and Table 2 refuses AP values
that are not numbers."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from inprocess import REPO, load_tool, run_tool
from scenes import write_frame

from riskmap.classes import load_class_table
from riskmap.config import ConfigError, load_config, read_config_file
from riskmap.engine.run_folder import RunFolderError, check_run, open_run, read_run_config
from riskmap.experiments.tables import ResultsError
from riskmap.experiments.tables.results import collect_results
from riskmap.utils.cli import run_guarded

TAG = "!!python/object/apply:os.system"


def assert_refused(r, marker: Path | None = None, *words: str) -> str:
    """Exit 2, one ``error:`` line on stderr holding ``words``, no traceback, no marker file."""
    assert r.returncode == 2, (r.returncode, r.stdout[-1000:], r.stderr[-3000:])
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr[-3000:]
    for w in words:
        assert w in lines[0], (w, lines[0])
    if marker is not None:
        assert not marker.exists(), "the python tag ran"
    return lines[0]


# ------------------------------------------------------------------------ safe YAML

@pytest.fixture()
def tagged_run(tmp_path):
    """A run folder ``<tmp>/sweep/safety_plain`` whose config.yaml holds a python tag that
    would create ``<tmp>/MARKER``; its other files exist (never read that far)."""
    marker = tmp_path / "MARKER"
    run = tmp_path / "sweep" / "safety_plain"
    for d in ("heads", "inference"):
        (run / d).mkdir(parents=True)
    (run / "config.yaml").write_text(
        f'RISKMAP:\n  GROUPING: safety\n  RUN_NAME: {TAG} ["touch {marker}"]\n')
    (run / "heads" / "model_final.pth").write_bytes(b"never loaded")
    (run / "inference" / "instances_predictions.pth").write_bytes(b"never loaded")
    results = {"run": "safety_plain", "grouping": "safety", "augment": False,
               "bbox": {"AP50": 42.2, "per_class_AP50": {"human": 42.2}}}
    (run / "results.json").write_text(json.dumps(results))
    return run, marker


def test_the_python_tag_really_runs_under_an_unsafe_loader(tagged_run):
    """The file of these tests is a real attack: PyYAML's unsafe loader creates the marker
    (checked here directly, without the project); the project's reader does not."""
    run, marker = tagged_run
    with pytest.raises(ConfigError, match="python tag .* refused"):
        read_config_file(run / "config.yaml")
    assert not marker.exists()
    yaml.unsafe_load((run / "config.yaml").read_text())  # noqa: S506  (the attack itself)
    assert marker.exists()


def test_every_reader_of_a_run_refuses_a_python_tag(tagged_run, tmp_path):
    run, marker = tagged_run
    why = ("python tag", "refused", str(run / "config.yaml"))
    assert_refused(run_tool("tools/export_model.py", run, "--out", tmp_path / "m.ts"),
                   marker, *why)
    images = tmp_path / "images"
    images.mkdir()
    cv2.imwrite(str(images / "a.png"), np.zeros((48, 64, 3), np.uint8))
    assert_refused(run_tool("tools/gallery.py", "--images", images, "--runs", run, "--out",
                            tmp_path / "g.png"), marker, *why)
    raw = tmp_path / "raw"
    write_frame(raw, "000000")
    assert_refused(run_tool("tools/costmap.py", "--run", run, "--image", raw / "images" /
                            "000000.png", "--depth", raw / "depth" / "000000.exr", "--camera",
                            raw / "cameras" / "000000.json", "--out", tmp_path / "cm",
                            "--score-thresh", "0.5", "--size", "4", "4"), marker, *why)
    assert_refused(run_tool("tools/reevaluate.py", run), marker, *why)
    assert_refused(run_tool("tools/reevaluate.py", run, "--write"), marker, *why)
    assert_refused(run_tool("tools/eval_costmap.py", run.parent, "--out",
                            tmp_path / "t3.tex"), marker, *why)
    assert json.loads((run / "results.json").read_text())["bbox"]["AP50"] == 42.2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["images", "raw", "sweep"]


def test_a_python_tag_in_a_config_file_or_its_base_is_refused_by_training(tmp_path, capsys):
    marker = tmp_path / "MARKER"
    base = tmp_path / "base.yaml"
    base.write_text(f'_BASE_: "{REPO / "configs" / "cpu" / "safety_plain.yaml"}"\n'
                    f'SOLVER:\n  BASE_LR: {TAG} ["touch {marker}"]\n')
    config = tmp_path / "configs" / "run.yaml"
    config.parent.mkdir()
    config.write_text('_BASE_: "../base.yaml"\nRISKMAP:\n  HEADS_EPOCHS: 0.1\n')
    cli = load_tool("train_net.py").cli
    for f in (base, config):
        assert run_guarded(cli, ["--config-file", str(f), "OUTPUT_DIR",
                                 str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        m = re.match(r"error: (.+), line 3: python tag tag:yaml.org,2002:python/object/apply:"
                     "os.system refused", err[0])
        assert len(err) == 1 and m and Path(m[1]).resolve() == base.resolve(), err
        assert not marker.exists() and not (tmp_path / "out").exists()


def test_the_safe_reader_resolves_bases_as_detectron2_does(tmp_path):
    """A preset (with its _BASE_) read safely is the config detectron2's own reader gives."""
    cfg = load_config(str(REPO / "configs" / "cpu" / "type_aug.yaml"))
    assert cfg.RISKMAP.GROUPING == "type" and cfg.RISKMAP.AUGMENT.ENABLED
    assert cfg.MODEL.ROI_HEADS.NUM_CLASSES == load_class_table().grouping("type").num_classes
    base = yaml.safe_load((REPO / "configs" / "cpu" / "Base-CPU-MaskRCNN.yaml").read_text())
    assert cfg.SOLVER.BASE_LR == base["SOLVER"]["BASE_LR"]  # from the _BASE_ file
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("_BASE_: b.yaml\n")
    b.write_text("_BASE_: a.yaml\n")
    with pytest.raises(ConfigError, match="include it again"):
        read_config_file(a)
    b.write_text("SOLVER: [1, 2]\n")
    a.write_text("_BASE_: b.yaml\nSOLVER:\n  BASE_LR: 0.1\n")
    with pytest.raises(ConfigError, match="cannot inherit key 'SOLVER'"):
        read_config_file(a)


def test_no_unsafe_yaml_loader_remains():
    pattern = re.compile(r"unsafe_load|yaml\.load\(|full_load|merge_from_file|"
                         r"load_yaml_with_base|UnsafeLoader|FullLoader|yaml\.Loader\b")
    files = [*(REPO / "riskmap").rglob("*.py"), *(REPO / "tools").glob("*.py"),
             REPO / "train_net.py"]
    found = [f"{f.relative_to(REPO)}:{i}" for f in files
             for i, line in enumerate(f.read_text().splitlines(), 1) if pattern.search(line)]
    assert not found, found


# ------------------------------------------------------------ consistent runs

@pytest.fixture()
def run_copy(tiny_sweep, tmp_path):
    """A copy of the tiny trained run ``safety_plain`` (final weights, predictions, results;
    no intermediate checkpoints) and the datasets root."""
    sweep, datasets = tiny_sweep
    run = tmp_path / "sweep" / "safety_plain"
    shutil.copytree(sweep / "safety_plain", run,
                    ignore=shutil.ignore_patterns("model_0*.pth", "events.out.*", "wandb"))
    return run, datasets


def regroup(run: Path, grouping: str, *, all_keys: bool) -> int:
    """Edit the run's config.yaml to ``grouping``: RISKMAP.GROUPING alone, or with it the
    keys derived from it (NUM_CLASSES, dataset names), as a careful hand edit would."""
    path = run / "config.yaml"
    cfg = yaml.safe_load(path.read_text())
    old = cfg["RISKMAP"]["GROUPING"]
    cfg["RISKMAP"]["GROUPING"] = grouping
    n = load_class_table().grouping(grouping).num_classes
    if all_keys:
        cfg["MODEL"]["ROI_HEADS"]["NUM_CLASSES"] = n
        for key in ("TRAIN", "TEST"):
            cfg["DATASETS"][key] = [d.replace(f"_{old}_", f"_{grouping}_")
                                    for d in cfg["DATASETS"][key]]
    path.write_text(yaml.safe_dump(cfg))
    return n


def test_the_trained_run_itself_opens(run_copy):
    run, _ = run_copy
    cfg, weights = open_run(run)
    assert cfg.RISKMAP.GROUPING == "safety" and weights.name == "model_final.pth"


def test_a_run_relabelled_to_another_grouping_is_refused_by_every_reader(run_copy, tmp_path):
    run, datasets = run_copy
    n_safety = load_class_table().grouping("safety").num_classes
    n_type = regroup(run, "type", all_keys=True)
    results = (run / "results.json").read_bytes()
    why = (str(run), "'type'", f"({n_type} classes in the class table)",
           f"classify {n_safety} classes", "restore the grouping")
    assert_refused(run_tool("tools/export_model.py", run, "--out", tmp_path / "m.ts"), None, *why)
    images = datasets.parent / "raw" / "images"
    assert_refused(run_tool("tools/gallery.py", "--images", images, "--runs", run, "--out",
                            tmp_path / "g.png", "--max-images", "1"), None, *why)
    env = dict(os.environ, DETECTRON2_DATASETS=str(datasets))
    assert_refused(run_tool("tools/reevaluate.py", run, "--write", env=env), None, *why)
    assert (run / "results.json").read_bytes() == results  # not rewritten, no backup
    assert not list(run.rglob("*.bak"))
    assert not (tmp_path / "m.ts").exists() and not (tmp_path / "g.png").exists()


def test_a_config_edited_to_another_grouping_alone_is_refused(run_copy, tmp_path):
    run, _ = run_copy
    regroup(run, "type", all_keys=False)
    n_safety = load_class_table().grouping("safety").num_classes
    assert_refused(run_tool("tools/export_model.py", run, "--out", tmp_path / "m.ts"), None,
                   "'type'", f"MODEL.ROI_HEADS.NUM_CLASSES is {n_safety}")
    assert_refused(run_tool("tools/reevaluate.py", run), None, "'type'")


def test_results_of_another_grouping_are_refused(run_copy):
    run, _ = run_copy
    doc = json.loads((run / "results.json").read_text())
    (run / "results.json").write_text(json.dumps({**doc, "grouping": "type"}))
    with pytest.raises(RunFolderError, match="results.json was evaluated as grouping 'type'"):
        check_run(run, read_run_config(run))


def test_reevaluate_write_keeps_the_previous_results_as_a_backup(run_copy):
    run, datasets = run_copy
    old_results = (run / "results.json").read_bytes()
    npz = run / "inference" / "evaldata.npz"
    old_npz = npz.read_bytes() if npz.is_file() else None
    env = dict(os.environ, DETECTRON2_DATASETS=str(datasets))
    r = run_tool("tools/reevaluate.py", run, "--write", env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    backups = sorted(run.glob("results.json.*.bak"))
    assert len(backups) == 1 and backups[0].read_bytes() == old_results
    if old_npz is not None:
        npz_backups = sorted(npz.parent.glob("evaldata.npz.*.bak"))
        assert len(npz_backups) == 1 and npz_backups[0].read_bytes() == old_npz
    assert json.loads((run / "results.json").read_text())["grouping"] == "safety"
    second = (run / "results.json").read_bytes()
    assert run_tool("tools/reevaluate.py", run, "--write", env=env).returncode == 0
    backups = sorted(run.glob("results.json.*.bak"))
    assert len(backups) == 2 and backups[1].read_bytes() == second  # the first one kept
    assert "--write" in run_tool("tools/reevaluate.py", "--help").stdout
    assert ".bak" in run_tool("tools/reevaluate.py", "--help").stdout


# ------------------------------------------------------------ Table 2's AP values

def write_results(sweep: Path, run: str, **bbox) -> Path:
    grouping = run.rsplit("_", 1)[0]
    path = sweep / run / "results.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"run": run, "grouping": grouping, "augment": run.endswith("_aug"),
           "bbox": {"AP50": 40.0, "per_class_AP50": {"human": 40.0, "static": None}, **bbox}}
    path.write_text(json.dumps(doc).replace('"__nan__"', "NaN"))
    return path


@pytest.mark.parametrize("value, shown", [("42.2", '"42.2"'), ("__nan__", "NaN"),
                                          (True, "true")])
def test_table2_refuses_ap_values_that_are_not_numbers(tmp_path, value, shown):
    sweep = tmp_path / "sweep"
    write_results(sweep, "safety_aug")
    bad = write_results(sweep, "safety_plain", per_class_AP50={"human": value, "static": 1.0})
    with pytest.raises(ResultsError, match=re.escape(f"{bad}: bbox.per_class_AP50.human is "
                                                     f"{shown}")):
        collect_results(sweep)
    r = run_tool("tools/make_tables.py", sweep, "--out", tmp_path / "t2.tex", "--bootstrap", "0")
    assert_refused(r, None, str(bad), "bbox.per_class_AP50.human")
    assert not (tmp_path / "t2.tex").exists()


def test_table2_takes_null_and_numbers(tmp_path):
    sweep = tmp_path / "sweep"
    write_results(sweep, "safety_aug")
    res = collect_results(sweep)
    assert res.results["safety_aug"]["bbox"]["per_class_AP50"] == {"human": 40.0, "static": None}
