"""In-domain base weights: a class-agnostic Mask R-CNN pretrained on the project's own renders.

No ImageNet or COCO weights can be had offline, and from scratch the CPU preset learns far too
slowly for the demo's budget. The base weights stand in for the paper's COCO initialization:
the CPU preset's architecture trained on renders whose seeds are disjoint from the demo's and
the tests', with one class, ``object``. They favour no grouping: each of the three groupings
starts from the same detector and learns its own classes. Two kinds (``objects``):

- ``classes``: the built-in factory, every object of the class table as ``object``;
- ``distractors``: the built-in hall filled with procedural shapes of no class
  (:mod:`riskmap.render.distractors`), so the detector has seen none of Table 1's classes.

``pretrain_base`` renders (or reuses) a raw set, builds its class-agnostic COCO annotations,
trains one from-scratch stage (every layer, FREEZE_AT 0) with detectron2's checkpointing (an
interrupted pretraining resumes), evaluates box and mask AP on its own held-out split and
exports the model (half precision, class heads included) plus a model card beside it.
"""

from __future__ import annotations

import json
import logging
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from detectron2.data import DatasetCatalog, MetadataCatalog
from detectron2.data.datasets import register_coco_instances
from detectron2.evaluation import COCOEvaluator, inference_on_dataset

from riskmap import render
from riskmap.classes import OBJECT, REPO_ROOT
from riskmap.config import load_config
from riskmap.data.coco_builder import build_coco, coco_image_root
from riskmap.data.schemas import MAX_IMAGE_SIDE
from riskmap.engine.run_files import FINAL_MODEL
from riskmap.engine.training import Trainer, _load_model, cpu_amp_opts
from riskmap.utils.atomic import atomic_path, write_json, write_text
from riskmap.utils.cli import first_number_problem

logger = logging.getLogger(__name__)

BASE_CONFIG = "configs/cpu/Base-CPU-MaskRCNN.yaml"
DEFAULT_WEIGHTS = Path("weights") / "base_object_r18.pth"
OBJECT_SOURCES = ("classes", "distractors")
# Per source: weights file, work folder and render seed. The demo renders with seed 0 and
# the tests with seeds below 100.
SOURCE_DEFAULTS = {
    "classes": (DEFAULT_WEIGHTS, Path("runs/base_weights"), 1000),
    "distractors": (Path("weights") / "base_distractor_r18.pth",
                    Path("runs/base_distractors"), 2000),
}
BASE_SEED = SOURCE_DEFAULTS["classes"][2]
DATASET_PREFIX = "riskmap_base_object"


@dataclass
class BaseSettings:
    """What the base weights are trained on and for how long.

    ``objects``: what the renders hold (``OBJECT_SOURCES``); ``work``, ``out`` and ``seed``
    default to that source's (``SOURCE_DEFAULTS``). ``resolution`` (width, height) in pixels
    of the renders; ``iterations`` of one stage at ``ims_per_batch`` images; ``threads``:
    torch threads of the training process.
    """

    objects: str = "classes"
    work: Path | None = None
    out: Path | None = None
    images: int = 640
    resolution: tuple[int, int] = (256, 192)
    samples: int = 4
    images_per_layout: int = 8
    seed: int | None = None
    test_images: int = 64
    # Instances under this many pixels (at the render resolution) are dropped, as in the
    # CPU demo: 12x12 px or less at the render size (8x8 px at the 128 px input of these weights).
    min_area: int = 144
    iterations: int = 4000
    ims_per_batch: int = 4
    base_lr: float = 0.02
    warmup_iters: int = 200
    threads: int = 2
    opts: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.objects not in SOURCE_DEFAULTS:
            raise ValueError(f"--objects {self.objects!r}: expected one of "
                             + ", ".join(OBJECT_SOURCES))
        out, work, seed = SOURCE_DEFAULTS[self.objects]
        self.out = Path(self.out) if self.out is not None else out
        self.work = Path(self.work) if self.work is not None else work
        self.seed = seed if self.seed is None else self.seed
        self.check()

    def check(self) -> None:
        """ValueError naming the option of the first setting that cannot work, before the
        renders (minutes to hours) start."""
        w, h = self.resolution
        checks = (("--images", self.images, dict(low=1)),
                  ("--resolution", [w, h], dict(low=8, high=MAX_IMAGE_SIDE)),
                  ("--samples", self.samples, dict(low=1)),
                  ("--images-per-layout", self.images_per_layout, dict(low=1)),
                  ("--seed", self.seed, dict(low=0)),
                  ("--test-images", self.test_images, dict(low=1, high=self.images - 1)),
                  ("--min-area", self.min_area, dict(low=0)),
                  ("--iterations", self.iterations, dict(low=1)),
                  ("--ims-per-batch", self.ims_per_batch, dict(low=1)),
                  ("--lr", self.base_lr, dict(above=0.0)),
                  ("--warmup", self.warmup_iters, dict(low=0)),
                  ("--threads", self.threads, dict(low=1)))
        bad = first_number_problem(checks)
        if bad:
            raise ValueError(bad + (" (fewer than --images)" if bad.startswith("--test-images")
                                    else ""))
        if self.out.is_dir():
            raise ValueError(f"--out {self.out} is a folder; give the weights file to write "
                             "(.pth)")


def build_object_dataset(raw: Path, out: Path, test_images: int, seed: int,
                         min_area: int) -> dict[str, Path]:
    """Class-agnostic annotations of ``raw``: ``out/annotations/object_{train,test}.json``."""
    anns = out / "annotations"
    paths = {s: anns / f"{OBJECT}_{s}.json" for s in ("train", "test")}
    if all(p.is_file() for p in paths.values()):
        return paths
    n = sum(1 for _ in Path(raw).glob("layout_*/images/*.png"))
    if n <= test_images:
        raise ValueError(f"{raw}: {n} renders, need more than the {test_images} held out")
    build_coco(raw, out, split=f"{n - test_images},0,{test_images}", seed=seed,
               min_area=min_area, groupings=[OBJECT])
    return paths


def register_object_dataset(paths: dict[str, Path]) -> dict[str, str]:
    """Register ``riskmap_base_object_{train,test}`` with detectron2; returns split -> name."""
    names = {}
    for split, path in paths.items():
        name = f"{DATASET_PREFIX}_{split}"
        if name in DatasetCatalog.list():
            DatasetCatalog.remove(name)
            MetadataCatalog.remove(name)
        register_coco_instances(name, {}, str(path), str(coco_image_root(path)))
        names[split] = name
    return names


def base_config(s: BaseSettings, names: dict[str, str], output_dir: Path):
    """The CPU preset's model as a one-class detector trained from scratch on every layer."""
    # bfloat16 where the CPU has it natively, as the sweep's CPU presets (cpu_amp_opts).
    cfg = load_config(str(REPO_ROOT / BASE_CONFIG), [*cpu_amp_opts(s.opts), *s.opts])
    cfg.MODEL.WEIGHTS = ""
    cfg.MODEL.BACKBONE.FREEZE_AT = 0
    cfg.MODEL.ROI_HEADS.NUM_CLASSES = 1
    cfg.DATASETS.TRAIN = (names["train"],)
    cfg.DATASETS.TEST = (names["test"],)
    cfg.SOLVER.IMS_PER_BATCH = s.ims_per_batch
    cfg.SOLVER.BASE_LR = s.base_lr
    cfg.SOLVER.MAX_ITER = s.iterations
    cfg.SOLVER.WARMUP_ITERS = min(s.warmup_iters, s.iterations)
    # A fixed budget: cosine decay to zero uses all of it (no step schedule to tune).
    cfg.SOLVER.LR_SCHEDULER_NAME = "WarmupCosineLR"
    cfg.SOLVER.STEPS = ()
    cfg.SOLVER.CHECKPOINT_PERIOD = 200
    cfg.OUTPUT_DIR = str(output_dir)
    cfg.RISKMAP.RUN_NAME = "base_object"
    cfg.RISKMAP.WANDB.ENABLED = False
    cfg.RISKMAP.AUGMENT.ENABLED = False
    cfg.SEED = s.seed
    cfg.freeze()
    return cfg


def evaluate_object_model(cfg, model) -> dict[str, float]:
    """COCO box and mask AP/AP50 (percent) of ``model`` on cfg.DATASETS.TEST[0]."""
    name = cfg.DATASETS.TEST[0]
    evaluator = COCOEvaluator(name, tasks=("bbox", "segm"), distributed=False,
                              use_fast_impl=False)
    res = inference_on_dataset(model, Trainer.build_test_loader(cfg, name), evaluator)
    return {f"{task}_{k}": float(res[task][k]) for task in ("bbox", "segm")
            for k in ("AP", "AP50")}


def export_weights(checkpoint: Path, out: Path) -> int:
    """Write the model of a detectron2 checkpoint in half precision; returns its size (bytes)."""
    state = torch.load(checkpoint, map_location="cpu", weights_only=False)["model"]
    model = {k: (v.half() if v.is_floating_point() else v) for k, v in state.items()}
    with atomic_path(out) as tmp:
        torch.save({"model": model, "__author__": "riskmap base weights"}, tmp)
    return out.stat().st_size


_WHAT = {"classes": "every object of the class table",
         "distractors": "procedural distractor objects of no class of the table"}
_SCENE = {"classes": "built-in scene", "distractors": "built-in distractor hall (`--distractors`)"}
_USE = {
    "classes": "The CPU configs fine-tune from it: it stands in for the paper's COCO weights, "
               "which\ncannot be had offline. It favours no grouping: all three start from the "
               "same detector.",
    "distractors": "The alternative to the class-agnostic weights: it has seen none of Table "
                   "1's classes,\nso it favours no grouping. Compared with them in "
                   "`docs/cpu_recipe.md`.",
}


def model_card(s: BaseSettings, record: dict) -> str:
    """The Markdown model card written beside the weights."""
    ap = record["metrics"]
    w, h = s.resolution
    return f"""# Base weights `{s.out.name}`

Class-agnostic Mask R-CNN ({_WHAT[s.objects]} as one class, `{OBJECT}`),
the CPU preset's architecture (`{BASE_CONFIG}`), trained from random weights on the project's
own renders. {_USE[s.objects]}

- Command: `{record["command"]}`
- Data: {s.images} renders of the {_SCENE[s.objects]} at {w}x{h}, {s.samples} samples, denoised,
  {s.images_per_layout} images per layout, render seed {s.seed} (the demo renders with seed 0,
  the tests with seeds below 100); {record["train_images"]} training images (after images
  without objects are dropped), {record["test_images"]} held out; instances under
  {s.min_area} pixels dropped.
- Training: {s.iterations} iterations at batch {s.ims_per_batch}, SGD lr {s.base_lr:g} with
  {s.warmup_iters} warm-up iterations and cosine decay, every layer trained, {s.threads} threads.
- Time on this machine ({record["machine"]}): {record["train_minutes"]:.1f} min of training,
  {record["render_minutes"]:.1f} min of rendering.
- Held-out AP (percent, COCO, {record["test_images"]} renders): box AP50
  {ap["bbox_AP50"]:.1f}, box AP {ap["bbox_AP"]:.1f}, mask AP50 {ap["segm_AP50"]:.1f},
  mask AP {ap["segm_AP"]:.1f}.
- File: half precision, {record["bytes"] / 1e6:.1f} MB (class heads of the one-class
  detector included; fine-tuning re-initializes them for the grouping's class count).
"""


def pretrain_base(s: BaseSettings, command: str = "python tools/pretrain_base.py") -> dict:
    """Render, build, train, evaluate and export the base weights; returns the record.

    Every step is skipped or resumed when its output exists: the renders, the annotations,
    the training (detectron2 checkpoints in ``s.work/train``).
    """
    s.work.mkdir(parents=True, exist_ok=True)
    raw = s.work / "raw"
    t0 = time.monotonic()
    render_marker = raw / ".base_done.json"
    if not render_marker.is_file():
        render.render_dataset(raw, num_images=s.images, resolution=s.resolution,
                              samples=s.samples, denoise=True, seed=s.seed,
                              images_per_layout=s.images_per_layout,
                              distractors=s.objects == "distractors")
        write_json(render_marker, {"minutes": (time.monotonic() - t0) / 60})
    render_minutes = json.loads(render_marker.read_text())["minutes"]
    paths = build_object_dataset(raw, s.work / "dataset", s.test_images, s.seed, s.min_area)
    names = register_object_dataset(paths)
    cfg = base_config(s, names, s.work / "train")
    torch.set_num_threads(s.threads)
    final = Path(cfg.OUTPUT_DIR) / FINAL_MODEL
    timing = Path(cfg.OUTPUT_DIR) / "train_time.json"
    if not final.is_file():
        t1 = time.monotonic()
        before = json.loads(timing.read_text())["seconds"] if timing.is_file() else 0.0
        trainer = Trainer(cfg, stage="all")
        trainer.resume_or_load(resume=True)
        trainer.train()
        write_json(timing, {"seconds": before + time.monotonic() - t1})
    model = _load_model(cfg, str(final))
    with torch.no_grad():
        metrics = evaluate_object_model(cfg, model)

    record = {
        "command": command,
        "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(s).items()},
        "metrics": metrics,
        "train_images": len(DatasetCatalog.get(names["train"])),
        "test_images": len(DatasetCatalog.get(names["test"])),
        "train_minutes": json.loads(timing.read_text())["seconds"] / 60,
        "render_minutes": render_minutes,
        "machine": f"{platform.machine()}, {torch.get_num_threads()} threads",
    }
    s.out.parent.mkdir(parents=True, exist_ok=True)
    record["bytes"] = export_weights(final, s.out)
    write_json(s.out.with_suffix(".json"), record, indent=1)
    write_text(s.out.with_suffix(".md"), model_card(s, record))
    return record
