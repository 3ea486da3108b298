"""Every command of the README, run in order on a tiny demo.

The commands are those a reader would type (tests/docs_commands.shell_commands: the ```bash
lines and the inline spans that are commands). Each runs in one scratch folder, the working
folder of them all, so that the README's relative outputs (``datasets/industrial``, ``seq/``,
``costmap/``, ``fused/``, ``gallery.png``) are the scratch folder's own; the tiny demo is its
``runs/demo``, made by the README's own ``.venv/bin/python tools/demo.py`` with TINY_DEMO's
sizes (12 renders of 64x48 px, six runs trained for one iteration, one 3-frame scenario drive).
SUBSTITUTIONS map the README's paths and sizes to it; CASES says, per command, how it runs here
(a tool in this process, make, make's dry run, or only what it reads checked), what it must
leave, and which commands it reads the outputs of (those run first). A README command without
a case fails :func:`test_every_readme_command_has_a_case`.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import distribution
from importlib.util import find_spec
from pathlib import Path

import imageio.v2 as imageio
import pandas as pd
import pytest
import yaml
from docs_commands import ASSIGNMENT, shell_commands
from inprocess import REPO, run_python, run_tool
from PIL import Image
from tiny_runs import offline_runs

import riskmap
from riskmap.config import load_config
from riskmap.engine.run_files import run_names
from riskmap.experiments import demo as demo_lib
from riskmap.experiments.real_photos import PHOTOS

README = REPO / "README.md"
DEMO = "runs/demo"
# The README's `make demo` at the smallest size that still has every part: 12 renders of
# 64x48 px (6 train, 3 validation for the operating points, 3 held out), objects of 16 px and
# more kept (the default 144 px is 12x12 at the demo's 256x192), half an epoch of stage
# "heads" and none of "all" (one iteration a run), one 3-frame drive, wandb offline.
TINY_DEMO = (
    "--images", "12", "--width", "64", "--height", "48", "--samples", "1", "--split", "6,3,3",
    "--min-area", "16", "--gallery-images", "2", "--sequence-frames", "3",
    "--scenarios", "standing",
    "RISKMAP.HEADS_EPOCHS", "0.5", "RISKMAP.ALL_EPOCHS", "0", "DATALOADER.NUM_WORKERS", "0",
    "INPUT.MIN_SIZE_TRAIN", "(48,)", "INPUT.MAX_SIZE_TRAIN", "64", "INPUT.MIN_SIZE_TEST", "48",
    "INPUT.MAX_SIZE_TEST", "64", "RISKMAP.WANDB.MODE", "offline",
)
# (README, here, why), applied to every command in this order, each where it stands as a
# whole word or path prefix. {image}, {depth}, {camera}: the tiny demo's first held-out
# render; {repo}: the repository. Kept verbatim: datasets/industrial, seq/, photos/ (two
# held-out renders of the tiny demo), costmap/, fused/, gallery.png (the scratch folder's).
SUBSTITUTIONS = (
    ("runs/paper", DEMO, "the paper's sweep: the tiny demo's six runs"),
    ("--num-images 10000", "--num-images 4", "step 1: 4 renders (one layout)"),
    ("--resolution 1280x720", "--resolution 64x48", "the tiny demo's render size"),
    ("--samples 600", "--samples 1", "one Cycles sample"),
    ("--split 7500,1000,1500", "--split 2,1,1", "4 renders: 2 train, 1 validation, 1 test"),
    ("--num-images 30", "--num-images 2", "scenario drives of 2 frames each"),
    ("--resolution 640x480", "--resolution 64x48", "the drives at the tiny demo's size"),
    ("--samples 16", "--samples 1", "one Cycles sample"),
    ("X.png", "{image}", "one held-out render of the tiny demo: its colour image"),
    ("X.exr", "{depth}", "its depth EXR"),
    ("X.json", "{camera}", "its camera"),
    ("DIR", "photos/", "the demo's gallery call on photos/"),
    ("configs", "{repo}/configs", "the repository's presets (the commands run elsewhere)"),
    ("--name cpu", "--name demo", "the demo's CPU runs: the tiny demo's, all six finished"),
    ("--shards 40", "--shards 2", "2 shards of the 4 renders"),
)
MAKE_UP_TO_DATE = ("-o", ".venv/.installed")  # make: the set-up counts as done, not re-run


def _word(old: str) -> re.Pattern:
    """``old`` as a whole word or the start of a path (``runs/paper`` in runs/paper/x)."""
    return re.compile(rf"(?<![\w./-]){re.escape(old)}(?![\w-])")


def substitute(command: str, values: dict[str, str]) -> str:
    """``command`` with SUBSTITUTIONS applied and their placeholders filled from ``values``."""
    for old, new, _ in SUBSTITUTIONS:
        command = _word(old).sub(lambda _m, new=new: new.format(**values), command)
    return command


def test_substitutions_replace_whole_words_and_path_prefixes():
    values = {"image": "a.png", "depth": "a.exr", "camera": "a.json", "repo": "/r"}
    got = substitute("x --run runs/paper/safety_aug --image X.png --out runs/paper_old "
                     "--config-file configs/safety_aug.yaml --resolution 640x4800", values)
    assert got == ("x --run runs/demo/safety_aug --image a.png --out runs/paper_old "
                   "--config-file /r/configs/safety_aug.yaml --resolution 640x4800")


# ---------------------------------------------------------------------------- the checks

@dataclass
class Outcome:
    """What a README command did: exit status, stdout, stderr, and what its ``prepare`` kept."""

    returncode: int
    stdout: str
    stderr: str
    prepared: object = None


def _tail(r: Outcome) -> str:
    return f"stdout:\n{r.stdout[-3000:]}\nstderr:\n{r.stderr[-3000:]}"


def _lines(r: Outcome) -> list[str]:
    return r.stdout.strip().splitlines()


def check_make_demo(ctx, r):
    """`make demo` runs `.venv/bin/python tools/demo.py` (as the README says): the command
    that made the tiny demo."""
    assert _lines(r) == [DEMO_CMD]


def check_make_test(ctx, r):
    assert _lines(r)[-1].startswith(".venv/bin/python -m pytest ;"), r.stdout
    assert "bash tools/install_system_deps.sh" in _lines(r)


def check_make_test_args(ctx, r):
    assert ".venv/bin/python -m pytest -k builder;" in _lines(r)[-1], r.stdout


def check_demo(ctx, r):
    """What the README says `make demo` writes: renders, COCO datasets, six runs, Table 2 of
    boxes and masks, curves, galleries, operating points, the drive, Tables 3 and 4, the
    costmap figure, the drive video."""
    out = ctx.work / DEMO
    summary = json.loads((out / "demo_summary.json").read_text())
    assert summary["unfinished_runs"] == []
    assert len(list((out / "raw").glob("layout_*/images/*.png"))) == 12
    for grouping in ("individual", "type", "safety"):
        for split in ("train", "val", "test"):
            assert (out / "datasets" / "cpu_demo" / "annotations"
                    / f"{grouping}_{split}.json").is_file()
    for run in run_names():
        assert (out / run / "results.json").is_file(), run
        assert (out / run / "operating_points.json").is_file(), run
    for name in ("table2", "table2_mask", "table3", "table4"):
        assert all((out / f"{name}.{ext}").is_file() for ext in ("tex", "md", "csv")), name
    assert (out / "curves.png").is_file() and (out / "gallery" / "gallery.png").is_file()
    drives = sorted((out / "scenarios").glob("layout_*/sequence.json"))
    assert [json.loads(d.read_text())["scenario"] for d in drives] == ["standing"]
    assert list((out / "costmap").glob("*_comparison.png"))
    assert _video_frames(out / "costmap" / "drive_safety_plain.mp4") == 3


def check_setup(ctx, r):
    """The recipe installs the project editable and ends with its environment check, whose
    modules this environment has."""
    lines = _lines(r)
    assert ".venv/bin/python -m pip install --no-deps --no-build-isolation -e ." in lines
    checks = [m for m in map(re.compile(r'^\.venv/bin/python -c "import ([\w, ]+);').match,
                                lines) if m]
    assert len(checks) == 1, lines
    missing = [m for m in checks[0].group(1).split(", ") if find_spec(m) is None]
    assert not missing, f"the set-up's check would not import {missing}"
    assert lines[-1] == "touch .venv/.installed"


def check_editable(ctx, r):
    """`pip install -e .` left riskmap installed editable, imported from this checkout."""
    url = json.loads(distribution("riskmap").read_text("direct_url.json"))
    assert url["dir_info"].get("editable") is True
    assert Path(url["url"].removeprefix("file://")).resolve() == REPO
    assert Path(riskmap.__file__).resolve().is_relative_to(REPO)


def check_lint(ctx, r):
    assert "All checks passed!" in r.stdout and "0 broken" in r.stdout, r.stdout[-2000:]


def check_render(ctx, r):
    raw = ctx.work / "datasets" / "industrial" / "raw"
    for sub, ext in (("images", "png"), ("depth", "exr"), ("index", "exr"),
                     ("cameras", "json")):
        assert len(list(raw.glob(f"layout_*/{sub}/*.{ext}"))) == 4, sub


def check_build(ctx, r):
    ann = ctx.work / "datasets" / "industrial" / "annotations"
    for grouping in ("individual", "type", "safety"):
        counts = [len(json.loads((ann / f"{grouping}_{s}.json").read_text())["images"])
                  for s in ("train", "val", "test")]
        assert counts == [2, 1, 1], grouping


def check_paper_sweep(ctx, r):
    """The dry run plans the six GPU runs; the preflight refuses them for the COCO weights
    (not downloadable here; the datasets of step 2 are found) and nothing is written."""
    assert "dry run: 6 runs of sweep 'paper', nothing submitted" in r.stdout
    commands = [line for line in _lines(r) if line.startswith("command:")]
    assert len(commands) == 6 and all("--num-gpus 1" in c for c in commands)
    findings = [line.strip() for line in _lines(r) if re.match(r"^  \w+: \w+: ", line)]
    for run in run_names():
        assert f"{run}: weights: cannot download MODEL.WEIGHTS https://" in "\n".join(
            findings), run
    assert not [f for f in findings if ": datasets: " in f]
    assert not (ctx.work / "runs" / "paper").exists()


def check_wandb_folders(ctx, r):
    """Not run (it uploads): the folders it names hold the six runs and the summary run."""
    pattern = ctx.args("wandb sync runs/paper/wandb/offline-run-*")[-1]
    folders = sorted(ctx.work.glob(pattern))
    assert folders and all(list(f.glob("run-*.wandb")) for f in folders)
    logged = offline_runs(ctx.work / DEMO)
    assert sorted(logged) == ["summary", "train"]
    assert len(logged["train"]) == len(run_names()) and len(folders) == len(run_names()) + 1


def _unlink(*paths: Path) -> None:
    for p in paths:
        p.unlink(missing_ok=True)


def _table_files(ctx, name: str) -> list[Path]:
    return [ctx.work / DEMO / f"{name}.{ext}" for ext in ("tex", "md", "csv")]


def check_table2(ctx, r):
    tex, md, csv = _table_files(ctx, "table2")
    assert md.is_file() and csv.is_file()
    assert "\\begin{tabular}" in tex.read_text()


def check_gallery(ctx, r, out: str = f"{DEMO}/gallery.png"):
    """The input column and three runs' columns, one row per photo, and the HTML page."""
    assert "2 rows x 4 columns" in r.stdout, r.stdout
    with Image.open(ctx.work / out) as im:
        assert im.size[0] > im.size[1] > 0
    assert (ctx.work / out).with_suffix(".html").is_file()


def check_operating_points(ctx, r):
    for run in run_names():
        doc = json.loads((ctx.work / DEMO / run / "operating_points.json").read_text())
        assert doc["split"] == "val" and set(doc["classes"]) == {"static", "dynamic", "human"}


def check_costmap(ctx, r):
    """Both maps of the frame, in map_server's format; the camera's view out to 8 m."""
    stem = Path(ctx.values["image"]).stem
    out = ctx.work / "costmap"
    for kind in ("classic", "semantic"):
        meta = yaml.safe_load((out / f"{stem}_{kind}.yaml").read_text())
        with Image.open(out / meta["image"]) as im:
            assert max(im.size) * meta["resolution"] >= 8.0, im.size
    assert (out / f"{stem}_comparison.png").is_file()


def check_drives(ctx, r):
    """One drive per scenario, in the README's order, of --num-images frames each; the
    README's comment on the line (N drives of F frames) says the same of its own numbers."""
    seq = ctx.work / "seq"
    docs = [json.loads(p.read_text()) for p in sorted(seq.glob("layout_*/sequence.json"))]
    assert [d["scenario"] for d in docs] == ["crossing", "head_on", "standing", "narrow_aisle"]
    for d in sorted(seq.glob("layout_*")):
        assert len(list((d / "images").glob("*.png"))) == 2, d
    text = README.read_text(encoding="utf-8")
    start = text.index("python tools/render_dataset.py --out seq/")
    block = text[start:text.index("\n", text.index("--resolution", start))]
    drives, frames = map(int, re.search(r"# (\d+) drives of (\d+) frames", block).groups())
    scenarios = re.search(r"--scenario (\S+)", block).group(1).split(",")
    assert (drives, frames) == (len(scenarios),
                                int(re.search(r"--num-images (\d+)", block).group(1)))


def _video_frames(path: Path) -> int:
    reader = imageio.get_reader(path, format="FFMPEG")
    try:
        return reader.count_frames()
    finally:
        reader.close()


def check_fused(ctx, r):
    """The fused maps, the video of every frame and the bag of every map."""
    out = ctx.work / "fused"
    assert json.loads((out / "fused_fusion.json").read_text())["frames"] == 2
    assert (out / "fused_semantic.yaml").is_file() and (out / "fused_classic.yaml").is_file()
    assert _video_frames(out / "costmaps.mp4") == 2
    meta = yaml.safe_load((out / "costmaps" / "metadata.yaml").read_text())
    topics = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]}
    assert topics["/semantic_costmap/costmap"] == 2, topics


def check_table3(ctx, r):
    tex, md, csv = _table_files(ctx, "table3")
    assert md.is_file() and "\\begin{tabular}" in tex.read_text()
    assert set(pd.read_csv(csv)["source"]) == {"test frames", "fused drive"}


def check_table4(ctx, r):
    tex, md, csv = _table_files(ctx, "table4")
    assert md.is_file() and "\\begin{tabular}" in tex.read_text()
    assert set(pd.read_csv(csv)["source"]) == {"test frames", "scenario drives"}


def _files(folder: Path) -> set[Path]:
    return set(folder.rglob("*"))


def check_paper_run(ctx, r):
    """The paper's preset needs COCO weights, which cannot be had here: exit 2 and one line
    naming them (the datasets of step 2 are found), nothing written."""
    weights = load_config(str(REPO / "configs" / "safety_aug.yaml")).MODEL.WEIGHTS
    assert r.stderr.strip().splitlines() == [r.stderr.strip()], r.stderr
    assert r.stderr.startswith(f"error: cannot download MODEL.WEIGHTS {weights} "), r.stderr
    assert _files(ctx.work) == r.prepared


def _job_ids(ctx) -> dict[str, str]:
    return {run: json.loads((ctx.work / DEMO / run / "job.json").read_text())["job_id"]
            for run in run_names()}


def check_cpu_sweep(ctx, r):
    """Every run of the tiny demo found finished (its status row), none started again."""
    for run in run_names():
        assert re.search(rf"^{run}\s+finished\s", r.stdout, re.M), r.stdout
    assert _job_ids(ctx) == r.prepared


def check_array(ctx, r):
    """Step 1 again as a render array over its own folder: every shard found complete."""
    assert "every shard finished; manifest: datasets/industrial/raw/manifest.json" in r.stdout
    raw = ctx.work / "datasets" / "industrial" / "raw"
    record = json.loads((raw / "submitit" / "render_array.json").read_text())
    assert record["shards"] == 2 and record["options"]["num_images"] == 4
    assert len(json.loads((raw / "manifest.json").read_text())["layouts"][0]["images"]) == 4


def check_export(ctx, r):
    out = ctx.work / DEMO / "safety_aug" / "export"
    card = json.loads((out / "model.onnx.json").read_text())
    assert card["format"] == "onnx" and card["classes"] == ["static", "dynamic", "human"]
    assert (out / card["file"]).stat().st_size > 0


def check_real_photos(ctx, r):
    assert [line.split(":")[0] for line in _lines(r)] == [
        f"{run} on {photo}" for run in ("safety_plain", "safety_aug") for photo in PHOTOS]


def check_base_weights(ctx, r):
    """The target trains the base weights; the committed file is there and the tiny demo's
    CPU runs started from it."""
    assert _lines(r) == [".venv/bin/python tools/pretrain_base.py"]
    weights = REPO / "weights" / "base_object_r18.pth"
    assert weights.is_file()
    for run in run_names():
        cfg = yaml.safe_load((ctx.work / DEMO / run / "config.yaml").read_text())
        # relative to the repository (riskmap.config.resolve_weights_path) or resolved
        assert (REPO / cfg["MODEL"]["WEIGHTS"]).resolve() == weights.resolve(), run


# ---------------------------------------------------------------------------- the cases

def _photos(ctx) -> None:
    """photos/: two held-out renders of the tiny demo."""
    photos = ctx.work / "photos"
    photos.mkdir(exist_ok=True)
    for image in ctx.held_out[:2]:
        shutil.copy(image, photos / image.name)


def _clear(name: str) -> Callable:
    return lambda ctx: _unlink(*_table_files(ctx, name))


@dataclass(frozen=True)
class Case:
    """How one README command runs here. ``how``: "tool" (in this process, with
    tests/inprocess.run_tool), "process" (a new one), "make" (make itself), "make -n" (make's
    dry run: the recipe it runs), "look" (not run; ``check`` looks at what it reads).
    ``extra``: arguments added for the nearest form that runs here; ``exit``: its expected
    status; ``after``: README commands whose outputs it reads (run first); ``env``: variables
    set for it; ``base``: the command that an options span is added to; ``prepare(ctx)`` runs
    first (its value goes to ``check``), e.g. removing the files the command must write
    again."""

    how: str
    check: Callable
    extra: tuple[str, ...] = ()
    exit: int = 0
    after: tuple[str, ...] = ()
    env: tuple[tuple[str, str], ...] = ()
    base: str | None = None
    prepare: Callable | None = None


DEMO_CMD = ".venv/bin/python tools/demo.py"
STEP1 = ("python tools/render_dataset.py --out datasets/industrial/raw --num-images 10000 "
         "--resolution 1280x720 --samples 600 --denoise --seed 0")
STEP2 = ("python tools/build_coco.py --src datasets/industrial/raw --out datasets/industrial "
         "--split 7500,1000,1500 --seed 0")
SEQ = ("python tools/render_dataset.py --out seq/ --sequence --num-images 30 --fps 5 "
       "--scenario crossing,head_on,standing,narrow_aisle --resolution 640x480 --samples 16 "
       "--denoise")
OPERATING_POINTS = "python tools/choose_operating_points.py runs/paper"
CASES: dict[str, Case] = {
    "make demo": Case("make -n", check_make_demo, extra=MAKE_UP_TO_DATE),
    "make test": Case("make -n", check_make_test, extra=MAKE_UP_TO_DATE),
    DEMO_CMD: Case("tool", check_demo, extra=TINY_DEMO),
    'PYTEST_ARGS="-k builder" make test': Case("make -n", check_make_test_args,
                                               extra=MAKE_UP_TO_DATE),
    # What the set-up would run, as if requirements.txt had changed (it needs the network).
    "make setup": Case("make -n", check_setup, extra=("-W", "requirements.txt")),
    "pip install -e .": Case("look", check_editable),
    "make lint": Case("make", check_lint, extra=MAKE_UP_TO_DATE),
    STEP1: Case("tool", check_render),
    STEP2: Case("tool", check_build, after=(STEP1,)),
    # The SLURM GPU sweep as its dry run (here: no GPU, no SLURM, no COCO weights).
    "python tools/sweep.py --name paper --partition gpu --gpus-per-run 1 --cpus-per-run 8 "
    "--mem-gb 32": Case("tool", check_paper_sweep, extra=("--dry-run",), exit=2,
                        after=(STEP2,)),
    # It uploads to a wandb server: only the folders it names are checked.
    "wandb sync runs/paper/wandb/offline-run-*": Case("look", check_wandb_folders,
                                                      after=(DEMO_CMD,)),
    "python tools/make_tables.py runs/paper --out runs/paper/table2.tex": Case(
        "tool", check_table2, after=(DEMO_CMD,), prepare=_clear("table2")),
    "python tools/gallery.py --images photos/ --input-column --runs runs/paper/individual_aug "
    "runs/paper/type_aug runs/paper/safety_aug --out runs/paper/gallery.png": Case(
        "tool", check_gallery, after=(DEMO_CMD,), prepare=_photos),
    OPERATING_POINTS: Case(
        "tool", check_operating_points, after=(DEMO_CMD,),
        prepare=lambda ctx: _unlink(*(ctx.work / DEMO / run / "operating_points.json"
                                      for run in run_names()))),
    "python tools/costmap.py --run runs/paper/safety_aug --image X.png --depth X.exr "
    "--camera X.json --params runs/demo/costmap.yaml --out costmap/": Case(
        "tool", check_costmap, after=(OPERATING_POINTS,)),
    SEQ: Case("tool", check_drives),
    "python tools/costmap.py --sequence seq/layout_0000 --run runs/paper/safety_aug "
    "--out fused/ --params runs/demo/costmap.yaml --video fused/costmaps.mp4 "
    "--rosbag fused/costmaps": Case("tool", check_fused, after=(DEMO_CMD, SEQ)),
    "python tools/eval_costmap.py runs/paper --drive seq/ --params runs/demo/costmap.yaml":
        Case("tool", check_table3, after=(DEMO_CMD, SEQ), prepare=_clear("table3")),
    "python tools/eval_navigation.py runs/paper --drive seq/ --params runs/demo/costmap.yaml":
        Case("tool", check_table4, after=(DEMO_CMD, SEQ), prepare=_clear("table4")),
    # A real process: train_net.py runs detectron2's launch from its __main__ block.
    "python train_net.py --config-file configs/safety_aug.yaml": Case(
        "process", check_paper_run, exit=2, after=(STEP2,),
        prepare=lambda ctx: _files(ctx.work)),
    # The sweep of the demo's CPU runs, over the tiny demo: each run found finished. Its
    # datasets are where the demo put them, as the README's DETECTRON2_DATASETS says.
    "DETECTRON2_DATASETS=runs/demo/datasets python tools/sweep.py --name cpu --preset cpu "
    "--cluster local": Case("tool", check_cpu_sweep, after=(DEMO_CMD,), prepare=_job_ids),
    "--cluster auto --shards 40 --partition cpu": Case("tool", check_array, base=STEP1,
                                                       after=(STEP1,)),
    "python tools/export_model.py runs/paper/safety_aug --format onnx": Case(
        "tool", check_export, after=(DEMO_CMD,)),
    "python tools/gallery.py --images DIR --runs runs/demo/individual_aug runs/demo/type_aug "
    "runs/demo/safety_aug --input-column --score-thresh 0.3 --cell-width 240 --max-images 4 "
    "--out gallery.png": Case("tool", lambda ctx, r: check_gallery(ctx, r, "gallery.png"),
                              after=(DEMO_CMD,), prepare=_photos),
    "python tools/eval_real_photos.py runs/demo/safety_plain runs/demo/safety_aug": Case(
        "tool", check_real_photos, after=(DEMO_CMD,)),
    "make base-weights": Case("make -n", check_base_weights, extra=MAKE_UP_TO_DATE,
                              after=(DEMO_CMD,)),
}
COMMANDS = shell_commands(README)


def test_every_readme_command_has_a_case():
    """A command added to the README needs a case here; a case whose command left the
    README goes too."""
    commands = [c for _, c in COMMANDS]
    assert [c for c in commands if c not in CASES] == [], "README commands without a case"
    assert [c for c in CASES if c not in commands] == [], "cases of no README command"


def test_every_substitution_applies_to_a_readme_command():
    commands = [c for _, c in COMMANDS]
    unused = [old for old, _, _ in SUBSTITUTIONS if not any(_word(old).search(c)
                                                             for c in commands)]
    assert unused == [], "substitutions of no README command"


def test_the_command_finder_sees_every_kind_of_command(tmp_path):
    text = ("Run `make demo` or `PYTEST_ARGS=\"-k x\" make test`; step 1 as an array: add\n"
            "`--shards 4 --partition cpu`; not commands: `runs/demo/`, `SOLVER.AMP.ENABLED "
            "False`, `lint-imports`.\n\n```bash\npython tools/a.py --x 1 \\\n    --y 2   # c\n"
            "wandb sync runs/x/*\nmake demo\n```\n\n```yaml\nkey: value\n```\n")
    assert shell_commands(tmp_path / "x.md", text) == [
        (1, "make demo"), (1, 'PYTEST_ARGS="-k x" make test'), (2, "--shards 4 --partition cpu"),
        (5, "python tools/a.py --x 1 --y 2"), (7, "wandb sync runs/x/*")]


class ReadmeRun:
    """The scratch folder the README's commands run in, and each command's outcome (run
    once, the commands it reads the outputs of first)."""

    def __init__(self, work: Path):
        self.work = work
        self.results: dict[str, Outcome] = {}
        (work / "weights_cache").mkdir()

    @property
    def held_out(self) -> list[Path]:
        """The tiny demo's held-out renders."""
        return demo_lib.held_out_images(self.work / DEMO / "datasets" / "cpu_demo")

    @property
    def values(self) -> dict[str, str]:
        image = self.held_out[0]
        raw = image.parent.parent
        return {"image": str(image.relative_to(self.work)),
                "depth": str((raw / "depth" / f"{image.stem}.exr").relative_to(self.work)),
                "camera": str((raw / "cameras" / f"{image.stem}.json").relative_to(self.work)),
                "repo": str(REPO)}

    def args(self, command: str) -> list[str]:
        """The command as it runs here: substituted, its options span after its base."""
        case = CASES[command]
        text = f"{case.base} {command}" if case.base else command
        # The held-out render is the tiny demo's: looked up only by a command that names X.*
        values = self.values if re.search(r"\bX\.(png|exr|json)\b", text) else {
            "repo": str(REPO)}
        return [*shlex.split(substitute(text, values)), *case.extra]

    def env(self, case: Case) -> dict:
        # No dataset root of this process (the demo sets one): each command finds its own,
        # ./datasets or the sweep's. COCO weights never cached; wandb never online.
        # Nor the caller's PYTEST_ARGS (.ci/run sets -q): `make test` is checked as written.
        env = {k: v for k, v in os.environ.items()
               if k not in ("DETECTRON2_DATASETS", "PYTEST_ARGS")}
        env.update(MPLBACKEND="Agg", WANDB_MODE="offline",
                   FVCORE_CACHE=str(self.work / "weights_cache"), **dict(case.env))
        return env

    def run(self, command: str) -> Outcome:
        if command in self.results:
            return self.results[command]
        case = CASES[command]
        for first in case.after:
            self.run(first)
        prepared = case.prepare(self) if case.prepare else None
        env = self.env(case)
        if case.how == "look":
            r = Outcome(0, "", "")
        elif case.how.startswith("make"):
            words = shlex.split(command)  # [VAR=value ...] make TARGET
            env.update(w.split("=", 1) for w in words if ASSIGNMENT.match(w))
            targets = [w for w in words if not ASSIGNMENT.match(w)][1:]
            dry = ["-n"] if case.how == "make -n" else []
            p = subprocess.run(["make", "--no-print-directory", *dry, *case.extra, *targets],
                               cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
            r = Outcome(p.returncode, p.stdout, p.stderr)
        else:
            words = self.args(command)  # [VAR=value ...] python TOOL ARGS
            while ASSIGNMENT.match(words[0]):
                name, value = words.pop(0).split("=", 1)
                env[name] = str(self.work / value)  # a path, relative to the work folder
            start = run_tool if case.how == "tool" else run_python
            p = start(words[1], *words[2:], cwd=self.work, env=env)
            r = Outcome(p.returncode, p.stdout, p.stderr)
        r.prepared = prepared
        self.results[command] = r
        return r


@pytest.fixture(scope="module")
def readme(tmp_path_factory) -> ReadmeRun:
    return ReadmeRun(tmp_path_factory.mktemp("readme"))


def _test_id(line: int, command: str) -> str:
    """L<README line>-<tool or make target>: L39-render_dataset, L13-make-demo."""
    tool = re.search(r"([\w-]+)\.py\b", command)
    words = [w for w in shlex.split(command) if "=" not in w]
    name = tool.group(1) if tool else "options" if words[0].startswith("--") else \
        "-".join(words[:2])
    return f"L{line}-{name}"


@pytest.mark.parametrize("command", [c for _, c in COMMANDS],
                         ids=[_test_id(n, c) for n, c in COMMANDS])
def test_readme_command(readme, command):
    case = CASES.get(command)
    assert case is not None, f"no case for the README command {command!r}"
    r = readme.run(command)
    assert r.returncode == case.exit, f"{command}: exited {r.returncode}\n{_tail(r)}"
    case.check(readme, r)
