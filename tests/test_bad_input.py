"""Every bad input and every fault ends cleanly (issue 24), run against the real CLIs.

Each row of CASES: the command, the exit status, words its one ``error:`` line must hold, and
the output path that must be as it was before (not created, or unchanged). No row may print
a traceback. Faults that need more than a command line (a full disk on a small tmpfs, Ctrl-C,
a kill while a checkpoint is written) are the tests after the table.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from inprocess import run_python, start_python

# The tiny dataset and quick training options of the training tests (64 px, batch 2).
from tiny_runs import CATEGORIES, CPU_CONFIG, DATASET, FAST

from riskmap.data.coco_builder import DEFAULT_MIN_AREA

IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


@dataclass(frozen=True)
class Case:
    """One bad command: ``{name}`` in args and ``out`` are paths under the test's folder."""

    id: str
    issue: str  # the case's number in issue 24
    args: tuple[str, ...]
    words: tuple[str, ...]
    out: str  # must be unchanged (or still absent) afterwards
    rc: int = 2


DEMO = ("tools/demo.py", "--out", "{w}/demo", "--images", "8", "--width", "96", "--height", "54",
        "--samples", "2")
TRAIN = ("train_net.py", "--config-file", str(CPU_CONFIG), *FAST)
COSTMAP = ("tools/costmap.py", "--run", "{w}/no_run", "--image", "{w}/frame.png",
           "--camera", "{w}/camera.json", "--out", "{w}/cm")

CASES = [
    # 1. the demo: every option checked before it renders
    Case("demo_split_mixed", "1", (*DEMO, "--split", "0.5,0,0.5"),
         ("--split", "mixes counts and fractions"), "{w}/demo"),
    Case("demo_split_too_many", "1", (*DEMO, "--split", "100,0,0"),
         ("--split 100,0,0", "--images is 8"), "{w}/demo"),
    Case("demo_people_min_over_max", "1", (*DEMO, "--split", "6,0,2", "--people", "5,2"),
         ("--people", "MIN <= MAX"), "{w}/demo"),
    Case("demo_people_not_numbers", "1", (*DEMO, "--split", "6,0,2", "--people", "abc"),
         ("--people 'abc'", "MIN,MAX"), "{w}/demo"),
    Case("demo_no_images", "1", (*DEMO, "--images", "0"), ("--images", ">= 1"), "{w}/demo"),
    Case("demo_negative_width", "1", (*DEMO, "--split", "6,0,2", "--width", "-96"),
         ("--width", ">= 8"), "{w}/demo"),
    Case("demo_min_area", "1", (*DEMO, "--split", "6,0,2", "--min-area", "-5"),
         ("--min-area -5",), "{w}/demo"),
    Case("demo_bad_override", "1", (*DEMO, "--split", "6,0,2", "SOLVER.NOPE", "3"),
         ("SOLVER.NOPE",), "{w}/demo"),
    Case("demo_out_is_a_file", "1,3", ("tools/demo.py", "--out", "{w}/a_file", "--images", "8",
                                       "--split", "6,0,2"),
         ("a_file", "not a folder"), "{w}/a_file"),
    # 3. a file where a folder is needed
    Case("build_out_is_a_file", "3", ("tools/build_coco.py", "--src", "{w}/raw", "--out",
                                      "{w}/a_file"), ("a_file", "not a folder"), "{w}/a_file"),
    Case("build_annotations_is_a_file", "3", ("tools/build_coco.py", "--src", "{w}/raw",
                                              "--out", "{w}/ann_file_ds"),
         ("annotations", "not a folder"), "{w}/ann_file_ds"),
    Case("train_output_dir_is_a_file", "3", (*TRAIN, "OUTPUT_DIR", "{w}/a_file"),
         ("a_file", "not a folder"), "{w}/a_file"),
    Case("train_output_dir_under_a_file", "3", (*TRAIN, "OUTPUT_DIR", "{w}/a_file/run"),
         ("a_file", "is a file where a folder is needed"), "{w}/a_file"),
    Case("render_out_is_a_file", "3", ("tools/render_dataset.py", "--out", "{w}/a_file",
                                       "--num-images", "1", "--resolution", "64x48",
                                       "--samples", "1", "--no-progress"),
         ("a_file", "not a folder"), "{w}/a_file"),
    # 5. a config file that is not YAML
    Case("train_yaml_syntax", "5", ("train_net.py", "--config-file", "{w}/broken.yaml",
                                    "OUTPUT_DIR", "{w}/run_yaml"),
         ("broken.yaml", "line 3", "not valid YAML"), "{w}/run_yaml"),
    # 7. nonsense numbers
    Case("build_negative_workers", "7", ("tools/build_coco.py", "--src", "{w}/raw", "--out",
                                         "{w}/ds_w", "--workers", "-3"),
         ("--workers -3", "1 or more"), "{w}/ds_w"),
    Case("build_negative_min_area", "7", ("tools/build_coco.py", "--src", "{w}/raw", "--out",
                                          "{w}/ds_a", "--min-area", "-5"),
         ("--min-area -5",), "{w}/ds_a"),
    # 9. a cut JPEG in a gallery
    Case("gallery_truncated_jpeg", "9", ("tools/gallery.py", "--images", "{w}/photos", "--runs",
                                         "{w}/no_run", "--out", "{w}/gal/g.png"),
         ("cut.jpg", "truncated"), "{w}/gal"),
    # 10. early errors leave nothing behind
    Case("train_missing_weights", "10", (*TRAIN, "MODEL.WEIGHTS", "/nope.pth",
                                         "OUTPUT_DIR", "{w}/run_weights"),
         ("MODEL.WEIGHTS", "/nope.pth"), "{w}/run_weights"),
    Case("train_unregistered_dataset", "10", (*TRAIN, "RISKMAP.DATASET", "nosuch",
                                              "OUTPUT_DIR", "{w}/run_ds"),
         ("nosuch_individual_train", "not registered", "build_coco"), "{w}/run_ds"),
    Case("render_fake_blend", "10,11", ("tools/render_dataset.py", "--out", "{w}/render_fake",
                                        "--scene", "{w}/fake.blend", "--num-images", "1",
                                        "--no-progress"),
         ("fake.blend", "not a Blender file"), "{w}/render_fake"),
    # 11. messages that name the file and the fix
    Case("costmap_depth_size", "11", (*COSTMAP, "--depth", "{w}/depth_small.npy"),
         ("depth_small.npy", "camera.json", "10x8 px"), "{w}/cm"),
    Case("costmap_truth_depth_size", "11", ("tools/costmap.py", "--ground-truth",
                                            "{w}/gt_raw/layout_0000", "--stem", "000000",
                                            "--out", "{w}/cm"),
         ("depth/000000.exr", "cameras/000000.json", "10x8 px"), "{w}/cm"),
    Case("costmap_not_a_bag", "11", ("tools/costmap.py", "--from-rosbag", "{w}/raw", "--run",
                                     "{w}/no_run", "--out", "{w}/cm"),
         ("--from-rosbag", "not a ROS 2 bag", "metadata.yaml", "--sequence"), "{w}/cm"),
    Case("costmap_params_yaml", "11", (*COSTMAP, "--depth", "{w}/depth.npy", "--params",
                                       "{w}/broken.yaml"), ("broken.yaml", "not valid YAML"),
         "{w}/cm"),
    # tools/export_model.py (issue 23, item 5); a run without model_final.pth: test_export
    Case("export_no_run", "-", ("tools/export_model.py", "{w}/no_run", "--out", "{w}/exp/m.ts"),
         ("no_run/config.yaml", "not a training run folder"), "{w}/exp"),
    Case("export_unknown_format", "-", ("tools/export_model.py", "{w}/empty", "--format", "tflite",
                                        "--out", "{w}/exp/m.ts"),
         ("--format 'tflite'", "torchscript, onnx"), "{w}/exp"),
    Case("export_out_under_a_file", "-", ("tools/export_model.py", "{w}/empty", "--out",
                                          "{w}/a_file/m.ts"),
         ("a_file", "not a folder"), "{w}/a_file"),
    # covered elsewhere too, here for the one-line rule
    Case("build_split_mixed", "-", ("tools/build_coco.py", "--src", "{w}/raw", "--out",
                                    "{w}/ds_s", "--split", "0.5,1,0"), ("mixes",), "{w}/ds_s"),
    Case("render_no_images", "-", ("tools/render_dataset.py", "--out", "{w}/render_0",
                                   "--num-images", "0"), ("--num-images",), "{w}/render_0"),
    Case("tables_empty_folder", "8", ("tools/make_tables.py", "{w}/empty", "--out",
                                      "{w}/tables/t.tex", "--bootstrap", "0"),
         ("empty", "run folder"), "{w}/tables"),
    Case("tables_raw_folder", "8", ("tools/make_tables.py", "{w}/raw", "--out",
                                    "{w}/tables/t.tex", "--bootstrap", "0"),
         ("raw", "run folder"), "{w}/tables"),
]
# 8: make_tables on a folder that is no sweep: needs a ResultsError from
# riskmap/experiments/tables/results.py (not changed here); kept as the failing command.


def snapshot(path: Path) -> dict | None:
    """Every entry under ``path`` with its size and mtime; None when ``path`` is absent."""
    if not os.path.lexists(path):
        return None
    if path.is_file():
        s = path.stat()
        return {".": (s.st_size, s.st_mtime_ns)}
    return {str(p.relative_to(path)): (p.stat().st_size if p.is_file() else -1,
                                        p.stat().st_mtime_ns) for p in sorted(path.rglob("*"))}


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """The inputs of every row: a tiny raw dataset and its COCO build, broken files."""
    from PIL import Image

    from riskmap.data.coco_builder import build_coco
    from riskmap.data.synthetic import camera_json, write_raw_dataset

    w = tmp_path_factory.mktemp("bad_input")
    write_raw_dataset(w / "raw", 10, width=96, height=64, seed=3, instances_per_image=(1, 3),
                      categories=CATEGORIES, with_depth=False)
    build_coco(w / "raw", w / "datasets" / DATASET, split=(8, 0, 2), seed=0, workers=1,
               progress=False)
    (w / "a_file").write_text("not a folder\n")
    (w / "ann_file_ds").mkdir()
    (w / "ann_file_ds" / "annotations").write_text("not a folder\n")
    (w / "broken.yaml").write_text("RISKMAP:\n  GROUPING: [safety\n")
    (w / "fake.blend").write_text("this is no blend file\n")
    (w / "photos").mkdir()
    rng = np.random.default_rng(0)
    Image.fromarray((rng.random((64, 96, 3)) * 255).astype(np.uint8)).save(w / "photos" / "a.jpg")
    data = (w / "photos" / "a.jpg").read_bytes()
    (w / "photos" / "cut.jpg").write_bytes(data[: len(data) // 3])
    Image.fromarray(np.zeros((48, 64, 3), np.uint8)).save(w / "frame.png")
    (w / "camera.json").write_text(json.dumps(camera_json(64, 48)))
    np.save(w / "depth.npy", np.full((48, 64), 3.0, np.float32))
    np.save(w / "depth_small.npy", np.full((8, 10), 3.0, np.float32))
    (w / "empty").mkdir()
    from riskmap.data.exr import write_exr

    gt = w / "gt_raw" / "layout_0000"  # a frame whose depth is not its camera's size
    for sub in ("cameras", "depth", "index"):
        (gt / sub).mkdir(parents=True)
    (gt / "scene.json").write_text(json.dumps({"instances": {}}))
    (gt / "cameras" / "000000.json").write_text(json.dumps(camera_json(64, 48)))
    write_exr(gt / "depth" / "000000.exr", {"depth": np.full((8, 10), 3.0, np.float32)})
    write_exr(gt / "index" / "000000.exr", {"index": np.zeros((8, 10), np.float32)})
    return w


def cli_env(w: Path) -> dict:
    env = dict(os.environ)
    env.update(DETECTRON2_DATASETS=str(w / "datasets"), WANDB_DIR=str(w / "wandb"),
               FVCORE_CACHE=str(w / "fvcore"), WANDB_MODE="offline")
    env.pop("WANDB_API_KEY", None)
    env.pop("WANDB_SERVICE", None)
    return env


def fill(case: Case, w: Path) -> tuple[list[str], Path]:
    return [a.format(w=w) for a in case.args], Path(case.out.format(w=w))


def check(case: Case, proc: subprocess.CompletedProcess, before, out: Path) -> None:
    err = proc.stderr
    assert "Traceback" not in err + proc.stdout, err[-3000:]
    assert proc.returncode == case.rc, f"rc {proc.returncode}:\n{err[-3000:]}"
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1, err[-3000:]
    for word in case.words:
        assert word in lines[0], f"{word!r} not in {lines[0]!r}"
    assert snapshot(out) == before, f"{out} changed"


@pytest.fixture(scope="module")
def results(world):
    """Every row's process, run two at a time (each CLI start imports torch, a few seconds)."""
    rows = {}
    with ThreadPoolExecutor(2) as pool:
        for case in CASES:
            args, out = fill(case, world)
            before = snapshot(out)
            rows[case.id] = (pool.submit(run_python, *args, env=cli_env(world)), before, out)
    return {k: (f.result(), before, out) for k, (f, before, out) in rows.items()}


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(case, results):
    proc, before, out = results[case.id]
    check(case, proc, before, out)


@pytest.mark.skipif(IS_ROOT, reason="root may write anywhere: no permission is ever denied")
def test_permission_denied(world, tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    case = Case("perm", "guard", ("tools/build_coco.py", "--src", "{w}/raw", "--out",
                                  str(locked / "ds")), ("permission denied", "locked"),
                str(locked))
    args, out = fill(case, world)
    before = snapshot(out)
    check(case, run_python(*args, env=cli_env(world)), before, out)


def test_the_guard_maps_every_fault_to_one_line(capsys):
    """The shared guard itself, for faults a test cannot cause as root (permission denied)."""
    import errno

    from riskmap.utils.cli import EXIT_ERROR, EXIT_INTERRUPTED, run_guarded

    def raising(e):
        def main():
            raise e
        return main

    for e, words in [(PermissionError(errno.EACCES, "Permission denied", "/x/y"),
                      "permission denied: /x/y"),
                     (OSError(errno.EDQUOT, "Disk quota exceeded", "/q/f"), "quota"),
                     (OSError(errno.ENOSPC, "No space left", "/d/f"), "disk is full writing /d/f"),
                     (IsADirectoryError(errno.EISDIR, "Is a directory", "/d"), "is a folder"),
                     (RuntimeError("wrapped"), "disk is full")]:
        if isinstance(e, RuntimeError):  # a library's wrapper around the write that failed
            e.__cause__ = OSError(errno.ENOSPC, "No space left", "/w/f")
        assert run_guarded(raising(e)) == EXIT_ERROR
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("error: ") and words in err, err
    assert run_guarded(raising(KeyboardInterrupt())) == EXIT_INTERRUPTED
    err = capsys.readouterr().err
    assert err.startswith("interrupted") and "resume" not in err  # nothing to resume
    assert run_guarded(raising(KeyboardInterrupt()), resumable=True) == EXIT_INTERRUPTED
    assert "rerun the same command to resume" in capsys.readouterr().err
    with pytest.raises(ValueError):  # a bug stays a traceback
        run_guarded(raising(ValueError("bug")))


# -- a full disk ----------------------------------------------------------------------------


@pytest.fixture()
def small_tmpfs(tmp_path):
    """Mounts small tmpfs file systems under tmp_path (skips where mounting is not allowed)."""
    mounts = []

    def mount(name: str, size_kib: int, *options: str) -> Path:
        d = tmp_path / name
        d.mkdir()
        opts = ",".join([f"size={size_kib}k", *options])
        p = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(d)],
                           capture_output=True, text=True)
        if p.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({p.stderr.strip() or p.returncode}): the "
                        "full-disk cases need root or CAP_SYS_ADMIN")
        mounts.append(d)
        return d

    yield mount
    for d in reversed(mounts):
        subprocess.run(["umount", "-l", str(d)], check=False)


def _fill_up(folder: Path) -> None:
    """Fill ``folder``'s file system: a filler file grows until ENOSPC."""
    fd = os.open(folder / "filler", os.O_WRONLY | os.O_CREAT)
    try:
        while True:
            os.write(fd, b"\0" * 4096)
    except OSError:
        pass
    finally:
        os.close(fd)


def _pages(folder: Path) -> int:
    return sum(-(-p.stat().st_size // 4096) for p in folder.rglob("*") if p.is_file())


def test_full_disk_build_coco(world, small_tmpfs):
    """Issue 24 case 2: COCO onto a full disk, at its first write and half-way through the
    annotations: one line naming the file, exit 2, no annotations/, no empty folder, no temp
    file; only the per-image cache (complete lines) stays, which the rerun resumes from."""
    full = small_tmpfs("full", 64)
    _fill_up(full)
    case = Case("full", "2", ("tools/build_coco.py", "--src", "{w}/raw", "--out",
                              str(full / "ds"), "--workers", "1"),
                ("disk is full", str(full / "ds")), str(full / "ds"))
    args, out = fill(case, world)
    check(case, run_python(*args, env=cli_env(world)), None, out)

    # How much a build needs, measured on the real disk: room for the cache, half the rest.
    ref = world / "ds_ref"
    run_python("tools/build_coco.py", "--src", world / "raw", "--out", ref, "--workers", "1",
               env=cli_env(world), check=True)
    cache_pages = _pages(ref / ".build_cache")
    rest = _pages(ref) - cache_pages
    half = small_tmpfs("half", 4 * (cache_pages + rest // 2))
    proc = run_python("tools/build_coco.py", "--src", world / "raw", "--out", half / "ds",
                      "--workers", "1", env=cli_env(world))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert "disk is full" in proc.stderr
    left = sorted(str(p.relative_to(half / "ds")) for p in (half / "ds").rglob("*"))
    assert left == [".build_cache", f".build_cache/images_minarea{DEFAULT_MIN_AREA}.jsonl"], left
    # Space freed, the same command finishes, identical to the build on the real disk.
    big = small_tmpfs("big", 4096)
    run_python("tools/build_coco.py", "--src", world / "raw", "--out", big / "ds", "--workers",
               "1", env=cli_env(world), check=True)
    for f in (ref / "annotations").iterdir():  # image paths are relative to each folder
        a, b = json.loads(f.read_text()), json.loads((big / "ds/annotations" / f.name).read_text())
        assert a["annotations"] == b["annotations"] and len(a["images"]) == len(b["images"])


def test_read_only_file_system(world, small_tmpfs):
    ro = small_tmpfs("ro", 64, "ro")
    case = Case("ro", "guard", ("tools/build_coco.py", "--src", "{w}/raw", "--out",
                                str(ro / "ds"), "--workers", "1"),
                ("read-only file system", str(ro)), str(ro))
    args, out = fill(case, world)
    before = snapshot(out)
    check(case, run_python(*args, env=cli_env(world)), before, out)


# -- Ctrl-C ---------------------------------------------------------------------------------


def test_ctrl_c_build_coco_with_workers(tmp_path, world):
    """Issue 24 case 6: Ctrl-C (SIGINT to the process group, as a terminal sends it) during a
    two-process build: exit 130, one line, no traceback from any process; the rerun resumes."""
    from riskmap.data.synthetic import write_raw_dataset

    # About a second of work for two processes: Ctrl-C comes at its first cached image.
    raw = write_raw_dataset(tmp_path / "raw", 400, width=320, height=240, seed=1,
                            categories=CATEGORIES, with_depth=False)
    out = tmp_path / "ds"
    proc = start_python("tools/build_coco.py", "--src", raw, "--out", out, "--workers", "2",
                        env=cli_env(world), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                        text=True, start_new_session=True)
    cache = out / ".build_cache"
    deadline = time.monotonic() + 120
    # Ctrl-C once the first image is cached (a complete file, not an atomic write's
    # ".<name>.tmp<pid>"): then there is work that must survive it.
    def cached() -> bool:
        # a non-empty cache file: it is created empty at the first result, before the write
        return cache.is_dir() and any(not p.name.startswith(".") and p.stat().st_size > 0
                                      for p in cache.iterdir())

    while not cached() and proc.poll() is None:
        assert time.monotonic() < deadline, "the build did not start"
        time.sleep(0.002)
    try:
        os.killpg(proc.pid, signal.SIGINT)
    except ProcessLookupError:
        pass  # finished already: skipped below
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the build finished before Ctrl-C reached it")
    assert proc.returncode == 130, err[-3000:]
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-3000:]
    assert [line for line in err.splitlines() if line.startswith("interrupted")], err
    assert not (out / "annotations").exists() and cached()
    p = run_python("tools/build_coco.py", "--src", raw, "--out", out, "--workers", "1",
                   env=cli_env(world))
    assert p.returncode == 0 and (out / "annotations" / "safety_train.json").is_file()


# -- checkpoints ----------------------------------------------------------------------------


def test_kill_while_saving_a_checkpoint_then_resume_past_a_truncated_one(world, tmp_path):
    """Issue 24 case 4: SIGKILL half-way through writing a checkpoint leaves no truncated
    model_*.pth behind last_checkpoint; a truncated last checkpoint is skipped, named, and the
    run resumes from the newest one that loads."""
    import torch

    out = tmp_path / "run"
    common = ["--config-file", str(CPU_CONFIG), *FAST, "RISKMAP.WANDB.ENABLED", "False",
              "RISKMAP.HEADS_EPOCHS", "0",
              "RISKMAP.ALL_EPOCHS", "1", "SOLVER.CHECKPOINT_PERIOD", "1", "OUTPUT_DIR", str(out)]
    p = run_python("tests/fault_injection.py", "--kill-in-save", "3", "--", *common,
                   env=cli_env(world))
    assert p.returncode == -signal.SIGKILL, p.stderr[-3000:]
    stage = out / "all"
    assert (stage / "last_checkpoint").read_text().strip() == "model_0000001.pth"
    assert sorted(f.name for f in stage.glob("model_*.pth")) == ["model_0000000.pth",
                                                                 "model_0000001.pth"]
    for f in stage.glob("model_*.pth"):
        torch.load(f, map_location="cpu", weights_only=False)  # each complete
    assert list(stage.glob(".model_0000002.pth.tmp*"))  # the cut write, under a temp name

    last = stage / "model_0000001.pth"
    last.write_bytes(last.read_bytes()[:1000])  # a last checkpoint cut short (case 4)
    p = run_python("train_net.py", "--resume", *common, env=cli_env(world))
    text = p.stdout + p.stderr
    assert p.returncode == 0 and "Traceback" not in text, text[-3000:]
    assert f"Skipped checkpoint {last}" in text and "does not load" in text
    assert f"Loading from {stage / 'model_0000000.pth'}" in text
    assert "Starting training from iteration 1" in text
    assert (out / "results.json").is_file()
    assert not list(stage.glob(".model_*.tmp*"))
