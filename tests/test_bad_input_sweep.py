"""One or two regression tests per class of fault that tests/fault_sweep.py found: the
guard's file-system faults, number options out of range, readers that did not validate
(laser points, annotation files, stats.csv, metrics.json, job records, bags, images, a
``last_checkpoint``), frame files of different sizes, outputs that would replace an input or
collide with one written beside them, a commit that renamed part of its outputs, settings
checked before long work. The contract: one ``error:`` line naming the file or option,
exit 2, no traceback, nothing written."""

from __future__ import annotations

import argparse
import errno
import json
import math
import os
import re
import shutil
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from inprocess import load_tool, run_python, run_tool
from scenes import write_frame, write_sequence
from tiny_runs import CATEGORIES, CPU_CONFIG, DATASET, FAST

from riskmap.costmap.io.bag import BagError, read_costmap_bag
from riskmap.costmap.params import CostmapParamError, load_params
from riskmap.data.coco_builder import AnnotationFileError, read_annotation_file
from riskmap.data.datasets import check_annotations, discover
from riskmap.data.exr import write_exr
from riskmap.data.stats import plot_stats
from riskmap.engine.operating_points import OperatingPointsError, read_operating_points
from riskmap.engine.run_files import check_not_run_input
from riskmap.engine.training import check_launch_arguments
from riskmap.engine.weights import RiskmapCheckpointer
from riskmap.experiments.base_weights import BaseSettings
from riskmap.experiments.cluster import resource_problem
from riskmap.experiments.sweep.plan import SweepError
from riskmap.experiments.sweep.status import sweep_status
from riskmap.experiments.tables import ResultsError
from riskmap.experiments.tables.results import collect_results
from riskmap.render.settings import RenderError, RenderSettings
from riskmap.utils import atomic
from riskmap.utils.cli import EXIT_ERROR, number_problem, repo_path, run_guarded
from riskmap.utils.image import ImageReadError, read_rgb, worker_message

COSTMAP = "tools/costmap.py"


def one_error_line(r, *words: str) -> str:
    """Exit 2, one ``error:`` line (argparse's usage may come first) holding ``words``."""
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr + r.stdout, r.stderr[-2000:]
    lines = [x for x in r.stderr.splitlines() if re.match(r"(?:[\w.-]+: )?error: ", x)]
    assert len(lines) == 1, r.stderr[-2000:]
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


@pytest.fixture()
def frame(tmp_path):
    raw = tmp_path / "raw"
    write_frame(raw, "000000")
    return raw


def gt(raw: Path, out: Path, *extra) -> list:
    return [COSTMAP, "--ground-truth", raw, "--stem", "000000", "--out", out, *extra]


# ---------------------------------------------------------------------------- the guard

def test_the_guard_names_a_link_loop_a_long_name_and_a_missing_path(capsys):
    for code, words in ((errno.ELOOP, "points back to itself"),
                        (errno.ENAMETOOLONG, "too long"), (errno.ENOENT, "no such file")):
        def main(code=code):
            raise OSError(code, os.strerror(code), "/x/y")
        assert run_guarded(main) == EXIT_ERROR
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("error: /x/y") and words in err, err


def test_an_output_folder_behind_a_link_loop_is_one_error_line(frame, tmp_path):
    os.symlink("loop", tmp_path / "loop")
    one_error_line(run_tool(*gt(frame, tmp_path / "loop" / "cm")), "loop")
    one_error_line(run_tool(*gt(frame, tmp_path / "cm", "--name", "n" * 300)), "--name")
    assert not (tmp_path / "cm").exists()


# ---------------------------------------------------------------------------- numbers

def test_number_problem_names_the_option_and_its_range():
    assert number_problem("--dt", 0.1, above=0.0) is None
    assert number_problem("--dt", None, above=0.0) is None
    assert number_problem("--dt", math.nan, above=0.0) == "--dt nan: must be a finite number > 0"
    assert number_problem("--size", [5.0, -5.0], above=0.0) == "--size 5 -5: must be > 0"
    assert "<= 1" in number_problem("--score-thresh", 2.0, low=0.0, high=1.0)


@pytest.mark.parametrize("option", [("--dt", "nan"), ("--robot", "0", "0", "inf"),
                                    ("--human", "0", "0", "200", "0"), ("--resolution", "0")])
def test_number_options_out_of_range_are_refused_before_any_work(frame, tmp_path, option):
    out = tmp_path / "cm"
    one_error_line(run_tool(*gt(frame, out, *option)), option[0])
    assert not out.exists()


def test_render_and_pretraining_settings_are_checked_before_any_render(tmp_path):
    for bad, word in ((dict(focal_mm=0.0), "--focal-mm"), (dict(width=200000), "--resolution"),
                      (dict(seed=-1), "--seed"), (dict(threads=-2), "--threads")):
        with pytest.raises(RenderError, match=word):
            RenderSettings(out=tmp_path / "r", num_images=1, **bad)
    (tmp_path / "sky.exr").write_bytes(b"not an exr at all")
    with pytest.raises(RenderError, match="--hdri"):
        RenderSettings(out=tmp_path / "r", num_images=1, hdri=tmp_path / "sky.exr")
    with pytest.raises(ValueError, match="--test-images"):
        BaseSettings(work=tmp_path / "w", out=tmp_path / "b.pth", images=4, test_images=10)
    args = argparse.Namespace(gpus_per_run=None, cpus_per_run=0, mem_gb=None, timeout_min=60,
                              max_parallel=None, signal_delay_s=120)
    assert "--cpus-per-run 0" in resource_problem(args, "run")
    assert not any(tmp_path.glob("r*")) and not (tmp_path / "w").exists()


def test_training_launch_arguments_are_checked():
    args = argparse.Namespace(config_file="", num_gpus=1, num_machines=1, machine_rank=0)
    with pytest.raises(ValueError, match="--config-file is required"):
        check_launch_arguments(args)
    with pytest.raises(ValueError, match="--machine-rank 3"):
        check_launch_arguments(argparse.Namespace(config_file="c.yaml", num_gpus=1,
                                                  num_machines=1, machine_rank=3))


# ---------------------------------------------------------------------------- readers

def test_a_laser_file_that_is_not_points_is_one_error_line(frame, tmp_path):
    laser = tmp_path / "l.npy"
    np.save(laser, np.array([{"x": 1}], dtype=object), allow_pickle=True)
    one_error_line(run_tool(*gt(frame, tmp_path / "cm", "--laser", laser)), "l.npy")


def _coco_doc() -> dict:
    return {"images": [{"id": 1, "file_name": "images/000000.png", "height": 8, "width": 8}],
            "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [0, 0, 2, 2]}],
            "categories": [{"id": 1, "name": "human"}]}


@pytest.mark.parametrize("fault, words", [
    (b"\x00\x82garbage", "not readable JSON"),
    (b'{"images": [', "not readable JSON"),
    ("list", "no list 'images'"),
    ("bbox", "annotations[0].bbox must be 4 finite numbers"),
    ("image_id", "names image 7"),
])
def test_annotation_file_faults_name_the_file(tmp_path, fault, words):
    path = tmp_path / "safety_val.json"
    doc = _coco_doc()
    if fault == "list":
        doc["images"] = {"1": doc["images"][0]}
    elif fault == "bbox":
        doc["annotations"][0]["bbox"] = [0, 0, "wide", 2]
    elif fault == "image_id":
        doc["annotations"][0]["image_id"] = 7
    path.write_bytes(fault if isinstance(fault, bytes) else json.dumps(doc).encode())
    with pytest.raises(AnnotationFileError) as e:
        read_annotation_file(path)
    assert str(path) in str(e.value) and words in str(e.value), str(e.value)
    doc = _coco_doc()
    path.write_text(json.dumps(doc))
    assert read_annotation_file(path) == doc


def test_a_damaged_annotation_file_is_found_and_named_before_a_job(tmp_path):
    from riskmap.data.coco_builder import build_coco
    from riskmap.data.synthetic import write_raw_dataset

    raw = write_raw_dataset(tmp_path / "raw", 4, 32, 32, seed=0, categories=CATEGORIES)
    build_coco(raw, tmp_path / "datasets" / "tiny", split=(2, 1, 1), seed=0, workers=1,
               progress=False)
    ann = tmp_path / "datasets" / "tiny" / "annotations"
    check_annotations(["tiny_safety_train"], tmp_path / "datasets")
    (ann / "safety_train.json").write_bytes(b"\x00\xff not json")
    found = discover(tmp_path / "datasets")  # still listed: its loader names it
    assert "safety_train.json" in found["tiny_safety_train"]["error"]
    with pytest.raises(AnnotationFileError, match="safety_train.json"):
        check_annotations(["tiny_safety_train"], tmp_path / "datasets")
    next((raw / "images").glob("*.png")).unlink()
    with pytest.raises(AnnotationFileError, match="images are missing"):
        check_annotations(["tiny_safety_val", "tiny_safety_test"], tmp_path / "datasets")


def test_training_on_a_damaged_annotation_file_is_one_error_line_and_no_run(datasets_root,
                                                                            tmp_path):
    root = tmp_path / "datasets"
    shutil.copytree(datasets_root, root)
    shutil.copytree(datasets_root.parent / "raw", tmp_path / "raw")
    (root / DATASET / "annotations" / "individual_train.json").write_text('{"images": [')
    env = dict(os.environ, DETECTRON2_DATASETS=str(root), WANDB_MODE="disabled")
    r = run_python("train_net.py", "--config-file", CPU_CONFIG, *FAST, "OUTPUT_DIR",
                   tmp_path / "run", env=env)
    one_error_line(r, "individual_train.json", "rebuild the dataset")
    assert not (tmp_path / "run").exists()


def test_stats_params_and_operating_points_faults_name_the_file(tmp_path):
    csv = tmp_path / "stats.csv"
    csv.write_bytes(b"\x00\x82\xff")
    with pytest.raises(ValueError, match="stats.csv"):
        plot_stats(csv, tmp_path / "fig4.png")
    params = tmp_path / "p.yaml"
    params.write_text("classic:\n  cost_scaling_factor: -3\n")
    with pytest.raises(CostmapParamError, match=f"{params}: class 'classic'"):
        load_params(params)
    (tmp_path / "run" / "operating_points.json").mkdir(parents=True)
    with pytest.raises(OperatingPointsError, match="not a file"):
        read_operating_points(tmp_path / "run")
    assert not (tmp_path / "fig4.png").exists()


def test_metrics_and_job_records_that_do_not_read_are_named(tmp_path):
    sweep = tmp_path / "sweep"
    (sweep / "safety_plain" / "heads").mkdir(parents=True)
    (sweep / "safety_plain" / "heads" / "metrics.json").write_bytes(b"\x00\x82\xff\n")
    r = run_tool("tools/plot_curves.py", sweep, "--out", tmp_path / "c" / "curves.png")
    one_error_line(r, "metrics.json")
    assert not (tmp_path / "c").exists()
    (sweep / "safety_plain" / "job.json").write_bytes(b"\x00\x82\xff")
    rows = sweep_status(sweep)
    assert rows[0]["state"].startswith("unreadable") and "job.json" in rows[0]["state"]
    with pytest.raises(SweepError, match="not found"):
        sweep_status(tmp_path / "none")


def test_a_bag_whose_metadata_is_binary_is_a_bag_error(tmp_path):
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "metadata.yaml").write_bytes(b"\x00\x82\xff\xfe")
    with pytest.raises(BagError, match="unreadable"):
        read_costmap_bag(tmp_path / "bag")


def _bomb(path: Path, side: int) -> None:
    """A small PNG whose header claims side x side pixels."""
    def chunk(kind, data):
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", side, side,
                                                                        8, 2, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b""))


def test_an_image_bomb_and_a_worker_error_are_one_line(tmp_path):
    _bomb(tmp_path / "b.png", 100000)
    with pytest.raises(ImageReadError) as e:
        read_rgb(tmp_path / "b.png")
    assert "b.png" in str(e.value) and "\n" not in str(e.value)
    worker = ImageReadError("Caught ImageReadError in DataLoader worker process 0.\nOriginal "
                            "Traceback (most recent call last):\n  File \"x.py\", line 1\n"
                            "riskmap.utils.image.ImageReadError: /d/a.png: cannot decode")
    assert worker_message(worker) == "/d/a.png: cannot decode"


def test_a_last_checkpoint_that_is_not_text_is_ignored(tmp_path):
    import torch

    (tmp_path / "last_checkpoint").write_bytes(b"\x00\x82\xff")
    ckpt = RiskmapCheckpointer(torch.nn.Linear(1, 1), save_dir=str(tmp_path))
    assert ckpt.get_checkpoint_file() == "" and ckpt.resume_candidates() == []


# ---------------------------------------------------------------------------- frames

def test_an_index_of_another_size_than_its_camera_is_refused(frame, tmp_path):
    write_exr(frame / "index" / "000000.exr", {"index": np.zeros((10, 12), np.float32)})
    one_error_line(run_tool(*gt(frame, tmp_path / "cm")), "index/000000.exr", "12x10")
    assert not (tmp_path / "cm").exists()


# ---------------------------------------------------------------------------- outputs

def test_an_output_onto_an_input_is_refused_before_any_work(tmp_path):
    seq = write_sequence(tmp_path / "seq" / "layout_0000")
    image = seq / "images" / "000000.png"
    before = image.read_bytes()
    r = run_tool(COSTMAP, "--sequence", seq, "--ground-truth", "--out", tmp_path / "o",
                 "--strip", image)
    one_error_line(r, "--strip", "000000.png")
    assert image.read_bytes() == before and not (tmp_path / "o").exists()
    run = tmp_path / "run"
    (run / "heads").mkdir(parents=True)
    (run / "config.yaml").write_text("RISKMAP: {}\n")
    (run / "heads" / "model_final.pth").write_bytes(b"weights")
    for out in (run / "config.yaml", run / "heads" / "model_final.pth"):
        with pytest.raises(ValueError, match="a file of the run"):
            check_not_run_input(out, run, "--out")
    check_not_run_input(run / "export" / "model.ts", run, "--out")


def test_outputs_that_collide_or_are_folders_write_nothing(tmp_path):
    sweep = tmp_path / "sweep"
    (sweep / "safety_plain").mkdir(parents=True)
    doc = {"run": "safety_plain", "grouping": "safety", "augment": False,
           "bbox": {"AP50": 40.0, "per_class_AP50": {"human": 40.0}}}
    (sweep / "safety_plain" / "results.json").write_text(json.dumps(doc))
    r = run_tool("tools/make_tables.py", sweep, "--out", tmp_path / "t" / "t2.md",
                 "--bootstrap", "0")
    one_error_line(r, "--out", "t2.md")
    assert not (tmp_path / "t").exists()
    (tmp_path / "b.txt").mkdir()
    with pytest.raises(IsADirectoryError), atomic.commit_together():
        atomic.write_text(tmp_path / "a.txt", "a")
        atomic.write_text(tmp_path / "b.txt", "b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.txt", "sweep"]


def test_table2_refuses_an_ap_beyond_100_and_a_class_of_no_grouping(tmp_path):
    path = tmp_path / "safety_plain" / "results.json"
    path.parent.mkdir()
    for per_class, words in (({"human": 250.0}, "not a finite number in 0..100"),
                             ({"unicorn": 5.0}, "not a class of grouping 'safety'")):
        path.write_text(json.dumps({"run": "safety_plain", "grouping": "safety",
                                    "augment": False,
                                    "bbox": {"AP50": 40.0, "per_class_AP50": per_class}}))
        with pytest.raises(ResultsError, match=words):
            collect_results(tmp_path)


def test_a_tools_default_config_is_found_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    default = load_tool("tools/bench_train_step.py").CONFIG
    assert not Path(default).exists() and Path(repo_path(default)).is_file()
    assert repo_path("nope.yaml") == "nope.yaml"  # for its reader to name
