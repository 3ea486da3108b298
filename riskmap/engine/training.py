"""Training entry points: the heads -> all schedule, resume, evaluation and results.json.

A run folder (cfg.OUTPUT_DIR) holds ``config.yaml``, one folder per stage (``heads/``,
``all/``: detectron2 checkpoints, metrics.json, logs) and ``results.json`` once the run
is finished. Each stage is a separate detectron2 training: detectron2 leaves frozen
parameters out of the optimizer, so changing FREEZE_AT inside one resumable training would
break resume (detectron2 issue 2465).

Stage "heads": the ResNet frozen (FREEZE_AT 5), stage "all": every layer (FREEZE_AT 0, or
RISKMAP.ALL_FREEZE_AT), initialized from heads' ``model_final.pth``. Epochs become iterations as
``ceil(epochs * RISKMAP.STEPS_PER_EPOCH)`` (matterport's epochs of a fixed number of steps),
or with STEPS_PER_EPOCH 0 as ``ceil(epochs * images / SOLVER.IMS_PER_BATCH)`` over the
images detectron2 trains on; the same on any number of processes. ``--resume`` skips a stage
whose ``model_final.pth`` exists and continues an interrupted one from its ``last_checkpoint``.

TensorBoard: one event stream per run, in the run folder, on the run's iteration axis: stage
"all" goes on after heads' iterations (its step = heads' iterations + its own iteration), a
resumed stage hides the events an interrupted attempt left at or after its first step
(SummaryWriter's ``purge_step``). Each stage's ``metrics.json`` keeps detectron2's per-stage
iteration, its lines in iteration order, and a resumed stage first drops the lines of the
iterations it trains again.

``TEST.EVAL_PERIOD`` > 0 evaluates on the evaluated split every that many iterations, counted
over both stages (0, the default, = only the final evaluation). Each evaluation appends one
line to the stage's ``evaluations.json`` (JSON lines) and goes to metrics.json and wandb as
detectron2's EvalHook would; the run's last iteration is left to the final evaluation
(results.json).
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import weakref
from collections import OrderedDict, defaultdict
from functools import cached_property
from pathlib import Path

import torch
from detectron2.data import (
    DatasetCatalog,
    MetadataCatalog,
    build_detection_test_loader,
    build_detection_train_loader,
)
from detectron2.data.build import filter_images_with_only_crowd_annotations
from detectron2.engine import (
    AMPTrainer,
    DefaultTrainer,
    HookBase,
    SimpleTrainer,
    create_ddp_model,
    default_setup,
    hooks,
    launch,
)
from detectron2.engine.defaults import TrainerBase
from detectron2.evaluation import inference_on_dataset, print_csv_format
from detectron2.evaluation.testing import flatten_results_dict
from detectron2.solver.build import get_default_optimizer_params as groups
from detectron2.solver.build import maybe_add_gradient_clipping
from detectron2.utils import comm
from detectron2.utils.events import (
    CommonMetricPrinter,
    EventWriter,
    TensorboardXWriter,
    get_event_storage,
)
from detectron2.utils.logger import setup_logger
from torch.utils.tensorboard import SummaryWriter

from riskmap.config import ConfigError, load_config
from riskmap.data.coco_builder import AnnotationFileError
from riskmap.data.datasets import check_annotations, check_registered, register_all
from riskmap.data.mapper import RiskmapDatasetMapper
from riskmap.engine import run_lock
from riskmap.engine.evaluation import (
    INFERENCE_DIR,
    RiskmapEvaluator,
    build_results,
    safety_dataset_name,
    write_results,
)
from riskmap.engine.run_files import (
    ALL_STAGE,
    CONFIG_FILE,
    EVALUATIONS_FILE,
    FINAL_MODEL,
    HEADS_STAGE,
    LAST_CHECKPOINT,
    METRICS_FILE,
    RESULTS_FILE,
    STAGES,
    final_weights,
)
from riskmap.engine.wandb_writer import WandbWriter, init_wandb, log_evaluation
from riskmap.engine.weights import RiskmapCheckpointer, check_weights
from riskmap.modeling import build_model
from riskmap.modeling.class_weights import class_counts, class_weights, use_class_weights
from riskmap.utils.atomic import write_text
from riskmap.utils.cli import check_folder, watch_output
from riskmap.utils.image import ImageReadError

logger = logging.getLogger("riskmap.engine.training")


class _DamagedDataFilter(logging.Filter):
    """Drops detectron2's "Exception during training:" record (with its traceback) for a
    damaged input found while training (an image that does not decode): the error reaches
    the entry point, which prints it as one ``error:`` line naming the file."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        return not isinstance(exc, (ImageReadError, AnnotationFileError))


logging.getLogger("detectron2.engine.train_loop").addFilter(_DamagedDataFilter())

# Stage "heads" freezes the whole ResNet (detectron2's FREEZE_AT 5); stage "all" freezes
# RISKMAP.ALL_FREEZE_AT (0 = every layer, the paper's).
HEADS_FREEZE_AT = 5
# Checkpoints kept per stage besides model_final.pth while it trains (older ones are deleted);
# a finished stage keeps only model_final.pth (see prune_checkpoints).
KEEP_CHECKPOINTS = 2


def register_datasets() -> None:
    """Register the built datasets (in every process: launch workers start fresh)."""
    register_all()


def epochs_to_iterations(epochs: float, num_images: int, ims_per_batch: int) -> int:
    """``ceil(epochs * num_images / ims_per_batch)``; IMS_PER_BATCH is the total batch."""
    if epochs <= 0:
        return 0
    return int(math.ceil(epochs * num_images / ims_per_batch - 1e-9))


def count_training_images(cfg) -> int:
    """Images of cfg.DATASETS.TRAIN that detectron2's train loader uses.

    As ``detectron2.data.get_detection_dataset_dicts``: with DATALOADER.FILTER_EMPTY_ANNOTATIONS
    (the default) images without a non-crowd annotation are dropped before training.
    """
    names = list(cfg.DATASETS.TRAIN)
    check_registered(names)
    dicts = [d for name in names for d in DatasetCatalog.get(name)]
    if cfg.DATALOADER.FILTER_EMPTY_ANNOTATIONS:
        dicts = filter_images_with_only_crowd_annotations(dicts)
    return len(dicts)


def stage_epochs(cfg) -> dict[str, float]:
    """Stage name -> its epochs (RISKMAP.HEADS_EPOCHS, RISKMAP.ALL_EPOCHS)."""
    return {HEADS_STAGE: cfg.RISKMAP.HEADS_EPOCHS, ALL_STAGE: cfg.RISKMAP.ALL_EPOCHS}


def stage_iterations(cfg, num_images: int | None) -> OrderedDict[str, int]:
    """Stage name -> iterations: ``ceil(epochs * RISKMAP.STEPS_PER_EPOCH)``, or with
    STEPS_PER_EPOCH 0 a full pass over ``num_images`` per epoch (then ``num_images`` is needed).
    """
    epochs = stage_epochs(cfg)
    steps = cfg.RISKMAP.STEPS_PER_EPOCH
    if steps > 0:
        return OrderedDict((s, epochs_to_iterations(epochs[s], steps, 1)) for s in STAGES)
    if num_images is None:
        raise ValueError("RISKMAP.STEPS_PER_EPOCH 0 needs the number of training images")
    return OrderedDict(
        (s, epochs_to_iterations(epochs[s], num_images, cfg.SOLVER.IMS_PER_BATCH)) for s in STAGES
    )


def plan_iterations(cfg) -> OrderedDict[str, int]:
    """Stage name -> planned iterations; the training set must be registered and hold images
    with annotations (counted as the train loader counts them)."""
    n = count_training_images(cfg)
    if n == 0:
        raise ConfigError(f"training set {', '.join(cfg.DATASETS.TRAIN)} has no image with an "
                          "annotation (DATALOADER.FILTER_EMPTY_ANNOTATIONS drops the others)")
    return stage_iterations(cfg, n)


def stage_freeze_at(cfg, stage: str) -> int:
    """detectron2's MODEL.BACKBONE.FREEZE_AT for ``stage``: 5 in "heads", else ALL_FREEZE_AT."""
    return HEADS_FREEZE_AT if stage == HEADS_STAGE else cfg.RISKMAP.ALL_FREEZE_AT


def stage_config(cfg, stage: str, iterations: int, weights: str):
    """The detectron2 config of one stage: its folder, FREEZE_AT, MAX_ITER and init weights.

    Everything else (learning rate, warm-up, gradient clipping) is the run's config; the
    warm-up and the LR steps are cut to the stage's length.
    """
    c = cfg.clone()
    c.defrost()
    c.OUTPUT_DIR = str(Path(cfg.OUTPUT_DIR) / stage)
    c.MODEL.BACKBONE.FREEZE_AT = stage_freeze_at(cfg, stage)
    c.MODEL.WEIGHTS = weights
    c.SOLVER.MAX_ITER = iterations
    c.SOLVER.WARMUP_ITERS = min(cfg.SOLVER.WARMUP_ITERS, iterations)
    c.SOLVER.STEPS = tuple(s for s in cfg.SOLVER.STEPS if s < iterations)
    c.freeze()
    return c


def _lr_text(c) -> str:
    """The learning-rate schedule of a stage config (after its warm-up)."""
    name = c.SOLVER.LR_SCHEDULER_NAME
    if name == "WarmupMultiStepLR":
        if not c.SOLVER.STEPS:
            return f"lr {c.SOLVER.BASE_LR:g} constant"
        return (f"lr {c.SOLVER.BASE_LR:g}, x{c.SOLVER.GAMMA:g} at iterations "
                f"{', '.join(map(str, c.SOLVER.STEPS))}")
    if name == "WarmupCosineLR":
        return f"lr {c.SOLVER.BASE_LR:g} cosine to {c.SOLVER.BASE_LR_END:g}"
    return f"lr {c.SOLVER.BASE_LR:g} ({name})"


def _warmup_text(c, known: bool) -> str:
    """The warm-up of a stage config; ``known``: its length is cut to the stage's already."""
    n = c.SOLVER.WARMUP_ITERS
    if n == 0:
        return "no warm-up"
    length = str(n) if known else f"min(iterations, {n})"
    return (f"warm-up {length} iterations ({c.SOLVER.WARMUP_METHOD} from "
            f"{c.SOLVER.WARMUP_FACTOR:g} x lr)")


def _clip_text(c) -> str:
    clip = c.SOLVER.CLIP_GRADIENTS
    if not clip.ENABLED:
        return "no gradient clipping"
    if clip.CLIP_TYPE == "value":
        return f"gradients clipped to +-{clip.CLIP_VALUE:g} per element (value)"
    where = "of all gradients together" if clip.CLIP_TYPE == "full_model" else "per parameter"
    return (f"gradient clipping: L{clip.NORM_TYPE:g} norm {where} <= {clip.CLIP_VALUE:g} "
            f"({clip.CLIP_TYPE})")


def describe_schedule(cfg) -> list[str]:
    """The resolved schedule as text lines: per stage its iterations, FREEZE_AT, initial
    weights, learning rate, warm-up and gradient clipping, from the stage configs training
    uses. With STEPS_PER_EPOCH 0 and no registered training set the iterations are unknown.
    """
    steps = cfg.RISKMAP.STEPS_PER_EPOCH
    iterations = None
    if steps:
        epoch = f"RISKMAP.STEPS_PER_EPOCH {steps} iterations per epoch"
        iterations = stage_iterations(cfg, None)
    else:
        epoch = "RISKMAP.STEPS_PER_EPOCH 0: an epoch is a full pass over the training set"
        try:
            images = count_training_images(cfg)
        except KeyError:
            epoch += (f"; iterations unknown: training set {', '.join(cfg.DATASETS.TRAIN)} is "
                      "not registered (build it with tools/build_coco.py or set "
                      "DETECTRON2_DATASETS)")
        else:
            epoch += f" ({images} images with annotations)"
            iterations = stage_iterations(cfg, images)
    lines = [f"schedule: SOLVER.IMS_PER_BATCH {cfg.SOLVER.IMS_PER_BATCH}, {epoch}"]
    epochs = stage_epochs(cfg)
    init = cfg.MODEL.WEIGHTS or "(random)"
    for stage in STAGES:
        n = None if iterations is None else iterations[stage]
        if n == 0:
            lines.append(f"  stage {stage}: 0 epochs, skipped")
            continue
        # The stage config as training builds it; unknown length: the run's own settings.
        c = cfg if n is None else stage_config(cfg, stage, n, cfg.MODEL.WEIGHTS)
        its = "unknown iterations" if n is None else f"{n} iterations"
        lines.append(f"  stage {stage}: {epochs[stage]:g} epochs = {its}, FREEZE_AT "
                     f"{stage_freeze_at(cfg, stage)}, init {init}")
        lines.append(f"    {_lr_text(c)}, {_warmup_text(c, n is not None)}, {_clip_text(c)}")
        init = f"{stage}/{FINAL_MODEL}"
    return lines


class CPUAutocastTrainer(SimpleTrainer):
    """SimpleTrainer whose steps run under CPU autocast (bfloat16): SOLVER.AMP.ENABLED on CPU.

    bfloat16 keeps float32's exponent range, so no gradient scaling is needed (detectron2's
    AMPTrainer is CUDA-only); autocast keeps losses and reductions in float32.
    """

    def run_step(self):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            super().run_step()


def cpu_has_native_bf16(cpuinfo: str | None = None) -> bool:
    """Whether this CPU computes bfloat16 natively (x86 ``avx512_bf16`` or ``amx_bf16``, Arm
    ``bf16``), from ``/proc/cpuinfo``'s flags; False where they cannot be read."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return False
    flags = set()
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("flags", "Features"):
            flags |= set(value.split())
    return bool(flags & {"avx512_bf16", "amx_bf16", "bf16"})


def build_step_trainer(cfg, model, data_loader, optimizer) -> SimpleTrainer:
    """detectron2's AMPTrainer on CUDA, CPUAutocastTrainer on CPU, exactly as SOLVER.AMP.ENABLED
    says.

    On a CPU without native bfloat16 autocast is emulated and several times slower than
    float32 (14-16x for the CPU preset's stage "all" step on an AVX2-only AMD EPYC, 8.5x at
    171x128; ``tools/bench_train_step.py``, docs/benchmarks.md): it still runs, with a
    warning. The CPU presets' configs leave AMP off; a sweep turns it on where the CPU has
    native bfloat16 (``cpu_amp_opts``).
    """
    if not cfg.SOLVER.AMP.ENABLED:
        return SimpleTrainer(model, data_loader, optimizer)
    if cfg.MODEL.DEVICE == "cpu":
        if not cpu_has_native_bf16():
            logger.warning(
                "SOLVER.AMP.ENABLED True on a CPU without native bfloat16 (no avx512_bf16, "
                "amx_bf16 or Arm bf16 flag): bf16 autocast is emulated here, several times "
                "slower than float32 (14-16x for the CPU preset, tools/bench_train_step.py); "
                "set SOLVER.AMP.ENABLED False to train in float32")
        return CPUAutocastTrainer(model, data_loader, optimizer)
    return AMPTrainer(model, data_loader, optimizer)


def cpu_amp_opts(opts: list[str] | tuple[str, ...] = ()) -> list[str]:
    """``["SOLVER.AMP.ENABLED", "True"]`` where this machine's CPU has native bfloat16 and the
    ``KEY VALUE`` overrides ``opts`` leave SOLVER.AMP.ENABLED alone, else ``[]``.

    What a CPU preset (AMP off in its configs) adds to its runs' overrides. It judges the CPU
    that calls it, so runs on other machines (a cluster) need SOLVER.AMP.ENABLED set for them.
    """
    if "SOLVER.AMP.ENABLED" in list(opts)[::2] or not cpu_has_native_bf16():
        return []
    return ["SOLVER.AMP.ENABLED", "True"]


def cpu_kind(opts: list[str] | tuple[str, ...] = ()) -> str:
    """How a CPU preset trains on this machine with the overrides ``opts``: "bf16 autocast"
    (native bfloat16, :func:`cpu_amp_opts`) or "float32"; Table 2 differs between the two."""
    amp = list(opts)[1::2][list(opts)[::2].index("SOLVER.AMP.ENABLED")] \
        if "SOLVER.AMP.ENABLED" in list(opts)[::2] else None
    if amp is not None:
        return "bf16 autocast" if str(amp).lower() == "true" else "float32"
    return "bf16 autocast" if cpu_amp_opts(opts) else "float32"


def clip_full_model(optimizer: torch.optim.Optimizer, max_norm: float,
                    norm_type: float = 2.0) -> torch.optim.Optimizer:
    """Make ``optimizer.step`` first scale all its gradients to one global norm <= max_norm.

    SOLVER.CLIP_GRADIENTS.CLIP_TYPE "full_model": the norm is taken over the gradients of
    every parameter together (``torch.nn.utils.clip_grad_norm_``), as Keras' ``clipnorm``
    in matterport's Mask R-CNN (there the L2 penalty is part of the clipped gradient, here
    SGD adds the weight decay after clipping); detectron2's "norm" clips each parameter on
    its own. Changes the optimizer's class in place (as detectron2 does for its clip types).
    """
    base = type(optimizer)

    def step(self, closure=None):
        params = [p for group in self.param_groups for p in group["params"]]
        torch.nn.utils.clip_grad_norm_(params, max_norm, norm_type)
        return base.step(self, closure)

    optimizer.__class__ = type(f"{base.__name__}FullModelClip", (base,), {"step": step})
    return optimizer


def _optimizer(cfg, model) -> torch.optim.Optimizer:
    """RISKMAP.OPTIMIZER with detectron2's parameter groups and its per-parameter clipping."""
    if cfg.RISKMAP.OPTIMIZER == "SGD":
        return DefaultTrainer.build_optimizer(cfg, model)

    s = cfg.SOLVER
    params = groups(model, base_lr=s.BASE_LR, weight_decay_norm=s.WEIGHT_DECAY_NORM,
                    bias_lr_factor=s.BIAS_LR_FACTOR, weight_decay_bias=s.WEIGHT_DECAY_BIAS)
    adamw = maybe_add_gradient_clipping(cfg, torch.optim.AdamW)
    return adamw(params, lr=s.BASE_LR, weight_decay=s.WEIGHT_DECAY)


def _finite_or_none(v: float) -> float | None:
    v = float(v)
    return None if math.isnan(v) or math.isinf(v) else v


def append_evaluation(path: str | os.PathLike, row: dict) -> None:
    """Add one evaluation line to an evaluations.json (JSON lines), atomically.

    Lines at or after ``row["iteration"]`` are dropped first: a stage resumed from an older
    checkpoint evaluates those iterations again.
    """
    path = Path(path)
    kept = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                old = json.loads(line)
            except json.JSONDecodeError:
                continue
            if old.get("iteration", -1) < row["iteration"]:
                kept.append(line)
    kept.append(json.dumps(row))
    write_text(path, "\n".join(kept) + "\n")


class PeriodicEvaluation(HookBase):
    """Evaluate every ``period`` iterations counted over the run's stages (global iteration).

    ``step_offset``: iterations of the earlier stages; ``total_iters``: the run's planned
    iterations, whose evaluation is the final one in :func:`main` and is skipped here. Runs in
    every process (inference is distributed); the main process writes the results.
    """

    def __init__(self, period: int, step_offset: int = 0, total_iters: int | None = None):
        self.period = period
        self.step_offset = step_offset
        self.total_iters = total_iters

    def after_step(self):
        it = self.trainer.iter
        done = self.step_offset + it + 1
        if self.period <= 0 or done % self.period or done == self.total_iters:
            return
        results = evaluate(self.trainer.cfg, self.trainer.model)
        if comm.is_main_process() and results:
            flat = {k: float(v) for k, v in flatten_results_dict(
                {k: v for k, v in results.items() if isinstance(v, dict)}).items()}
            self.trainer.storage.put_scalars(**flat, smoothing_hint=False)
            row = {"iteration": it, "global_iter": done}
            row.update({k: _finite_or_none(v) for k, v in flat.items()})
            append_evaluation(Path(self.trainer.cfg.OUTPUT_DIR) / EVALUATIONS_FILE, row)
        comm.synchronize()


def new_scalars(window_size: int, last_write: int) -> dict[int, dict]:
    """Iteration -> {name: value} of the EventStorage's latest scalars after ``last_write``
    (median of the last ``window_size`` where the scalar's smoothing hint says so)."""
    by_iter: dict[int, dict] = defaultdict(dict)
    for k, (v, it) in get_event_storage().latest_with_smoothing_hint(window_size).items():
        if it > last_write:
            by_iter[it][k] = v
    return by_iter


class MetricsWriter(EventWriter):
    """detectron2's JSONWriter (one JSON line per written iteration), its lines in iteration
    order.

    detectron2's writes the iterations of one write in the order their scalars first entered
    the storage, so a periodic evaluation's line (an earlier iteration) came after the losses'
    line. ``start_at``: the stage's first iteration; the lines an earlier attempt left at or
    after it (iterations trained again on resume, or all of them in a fresh training) are
    dropped, atomically, before the first write.
    """

    def __init__(self, json_file: str | os.PathLike, window_size: int = 20):
        self.path = Path(json_file)
        self._window_size = window_size
        self._last_write = -1
        self._start_iter = 0
        self._file = None

    def start_at(self, iteration: int) -> None:
        self._start_iter = iteration

    def _open(self):
        if self._file is None:
            if self.path.is_file():
                kept = [line for line in self.path.read_text().splitlines()
                        if _line_iteration(line) < self._start_iter]
                write_text(self.path, "".join(line + "\n" for line in kept))
            self._file = open(self.path, "a")
        return self._file

    def write(self):
        by_iter = new_scalars(self._window_size, self._last_write)
        if not by_iter:
            return
        f = self._open()
        for it in sorted(by_iter):
            f.write(json.dumps({**by_iter[it], "iteration": it}, sort_keys=True) + "\n")
        self._last_write = max(by_iter)
        f.flush()
        os.fsync(f.fileno())

    def close(self):
        if self._file is not None:
            self._file.close()


def _line_iteration(line: str) -> float:
    """A metrics.json line's iteration; inf for a line that is not one (dropped on resume)."""
    try:
        it = json.loads(line).get("iteration")
    except (json.JSONDecodeError, AttributeError):
        return math.inf
    return it if isinstance(it, int) else math.inf


class OffsetSummaryWriter(SummaryWriter):
    """torch's SummaryWriter with ``step_offset`` added to every step it is given."""

    def __init__(self, step_offset: int = 0, **kwargs):
        self.step_offset = step_offset
        super().__init__(**kwargs)

    def add_scalar(self, tag, scalar_value, global_step=None, *args, **kwargs):
        return super().add_scalar(tag, scalar_value, self._step(global_step), *args, **kwargs)

    def add_image(self, tag, img_tensor, global_step=None, *args, **kwargs):
        return super().add_image(tag, img_tensor, self._step(global_step), *args, **kwargs)

    def add_histogram_raw(self, *args, global_step=None, **kwargs):
        return super().add_histogram_raw(*args, global_step=self._step(global_step), **kwargs)

    def _step(self, step):
        return None if step is None else self.step_offset + step


class RunTensorboardWriter(TensorboardXWriter):
    """detectron2's TensorboardXWriter on the run's iteration axis: steps are the stage's
    iteration + ``step_offset`` (the earlier stages' iterations), in ``log_dir`` (the run
    folder: one stream for all stages). ``start_at``: the stage's first iteration; events an
    earlier attempt left at or after its step are purged (hidden by TensorBoard)."""

    def __init__(self, log_dir: str, step_offset: int = 0, window_size: int = 20):
        super().__init__(log_dir, window_size)
        self.step_offset = step_offset
        self.start_at(0)

    def start_at(self, iteration: int) -> None:
        self._writer_args["purge_step"] = self.step_offset + iteration

    @cached_property
    def _writer(self):
        return OffsetSummaryWriter(self.step_offset, **self._writer_args)


def _weigh_classes(cfg, model) -> None:
    """The class-weighted box loss of RISKMAP.CLASS_WEIGHT_POWER, from the training set's counts."""
    dicts = [d for name in cfg.DATASETS.TRAIN for d in DatasetCatalog.get(name)]
    counts = class_counts(dicts, cfg.MODEL.ROI_HEADS.NUM_CLASSES)
    weights = class_weights(counts, cfg.RISKMAP.CLASS_WEIGHT_POWER, cfg.RISKMAP.CLASS_WEIGHT_MAX)
    use_class_weights(model, weights)
    logging.getLogger(__name__).info(
        "Box classification loss weighted by class (power %g): %s", cfg.RISKMAP.CLASS_WEIGHT_POWER,
        ", ".join(f"{n}: {c} instances, {w:.2f}" for n, c, w in zip(
            MetadataCatalog.get(cfg.DATASETS.TRAIN[0]).thing_classes, counts, weights.tolist())))


class Trainer(DefaultTrainer):
    """DefaultTrainer for one stage: our mapper, evaluator, checkpointer and writers.

    ``step_offset``: iterations of the earlier stages; ``total_iters``: the run's planned
    iterations (for TEST.EVAL_PERIOD; None = every period, the last iteration included);
    ``events_dir``: the TensorBoard folder (None: cfg.OUTPUT_DIR, detectron2's place).
    """

    def __init__(self, cfg, stage: str = ALL_STAGE, wandb_run=None, step_offset: int = 0,
                 total_iters: int | None = None, events_dir: str | None = None):
        self.stage = stage
        self.wandb_run = wandb_run
        self.step_offset = step_offset
        self.total_iters = total_iters
        self.events_dir = events_dir or cfg.OUTPUT_DIR
        self._resumable_writers = []
        TrainerBase.__init__(self)
        if not logging.getLogger("detectron2").isEnabledFor(logging.INFO):
            setup_logger()
        cfg = DefaultTrainer.auto_scale_workers(cfg, comm.get_world_size())
        model = self.build_model(cfg)
        if cfg.RISKMAP.CLASS_WEIGHT_POWER > 0:
            _weigh_classes(cfg, model)
        optimizer = self.build_optimizer(cfg, model)
        data_loader = self.build_train_loader(cfg)
        # CPU processes (gloo) take no device_ids; on CUDA, detectron2's default (local rank).
        ddp = {"device_ids": None} if cfg.MODEL.DEVICE == "cpu" else {}
        model = create_ddp_model(model, broadcast_buffers=False, **ddp)
        self._trainer = build_step_trainer(cfg, model, data_loader, optimizer)
        self.scheduler = self.build_lr_scheduler(cfg, optimizer)
        self.checkpointer = RiskmapCheckpointer(model, cfg.OUTPUT_DIR, trainer=weakref.proxy(self),
                                                class_head_init=cfg.RISKMAP.CLASS_HEAD_INIT)
        self.start_iter = 0
        self.max_iter = cfg.SOLVER.MAX_ITER
        self.cfg = cfg
        self.register_hooks(self.build_hooks())

    def resume_or_load(self, resume=True):
        """detectron2's, but the iteration goes on only from a checkpoint that loaded
        (RiskmapCheckpointer skips damaged ones; with none left the stage starts at 0)."""
        self.checkpointer.resume_or_load(self.cfg.MODEL.WEIGHTS, resume=resume)
        if resume and self.checkpointer.resumed_from is not None:
            self.start_iter = self.iter + 1
        for w in self._resumable_writers:
            w.start_at(self.start_iter)

    @classmethod
    def build_model(cls, cfg):
        """detectron2's model; on CPU with the ROIAlign kernel of RISKMAP.CPU_ROI_ALIGN."""
        model = build_model(cfg)
        logging.getLogger(__name__).info("Model:\n%s", model)
        return model

    @classmethod
    def build_optimizer(cls, cfg, model):
        """detectron2's SGD or AdamW (RISKMAP.OPTIMIZER); SOLVER.CLIP_GRADIENTS as detectron2
        has it, plus CLIP_TYPE "full_model" (one norm over every gradient)."""
        clip = cfg.SOLVER.CLIP_GRADIENTS
        if not (clip.ENABLED and clip.CLIP_TYPE == "full_model"):
            return _optimizer(cfg, model)
        plain = cfg.clone()
        plain.defrost()
        plain.SOLVER.CLIP_GRADIENTS.ENABLED = False
        return clip_full_model(_optimizer(plain, model), clip.CLIP_VALUE, clip.NORM_TYPE)

    @classmethod
    def build_train_loader(cls, cfg):
        return build_detection_train_loader(cfg, mapper=RiskmapDatasetMapper(cfg, is_train=True))

    @classmethod
    def build_test_loader(cls, cfg, dataset_name):
        return build_detection_test_loader(cfg, dataset_name,
                                           mapper=RiskmapDatasetMapper(cfg, is_train=False))

    @classmethod
    def build_evaluator(cls, cfg, dataset_name, output_dir=None):
        return build_evaluator(cfg, dataset_name, output_dir)

    def build_hooks(self):
        ret = [hooks.IterationTimer(), hooks.LRScheduler()]
        if comm.is_main_process():
            ret.append(hooks.PeriodicCheckpointer(
                self.checkpointer, self.cfg.SOLVER.CHECKPOINT_PERIOD, max_to_keep=KEEP_CHECKPOINTS))
        if self.cfg.TEST.EVAL_PERIOD > 0:
            # Before the writer, so an evaluation's scalars are written with its iteration.
            ret.append(PeriodicEvaluation(self.cfg.TEST.EVAL_PERIOD, self.step_offset,
                                          self.total_iters))
        if comm.is_main_process():
            ret.append(hooks.PeriodicWriter(self.build_writers(), period=20))
        return ret

    def build_writers(self):
        """detectron2's default writers, but metrics.json in iteration order and TensorBoard on
        the run's iteration axis in ``events_dir``; plus wandb."""
        self._resumable_writers = [
            MetricsWriter(Path(self.cfg.OUTPUT_DIR) / METRICS_FILE),
            RunTensorboardWriter(self.events_dir, step_offset=self.step_offset)]
        writers = [CommonMetricPrinter(self.max_iter), *self._resumable_writers]
        if self.wandb_run is not None:
            writers.append(WandbWriter(self.wandb_run, step_offset=self.step_offset))
        return writers


def build_evaluator(cfg, dataset_name: str, output_dir: str | None = None) -> RiskmapEvaluator:
    """RiskmapEvaluator with lookup (b) for the individual/type groupings."""
    safety = safety_dataset_name(dataset_name)
    if safety is not None:
        check_registered([safety])
    return RiskmapEvaluator(dataset_name, output_dir=output_dir, safety_dataset=safety,
                            lookup_nms_thresh=cfg.RISKMAP.LOOKUP_NMS_THRESH)


def evaluate(cfg, model) -> dict:
    """Evaluate ``model`` on cfg.DATASETS.TEST[0]; detectron2-style results (main process)."""
    name = cfg.DATASETS.TEST[0]
    out_dir = str(Path(cfg.OUTPUT_DIR) / INFERENCE_DIR)
    evaluator = build_evaluator(cfg, name, out_dir)
    loader = Trainer.build_test_loader(cfg, name)
    results = inference_on_dataset(model, loader, evaluator)
    if comm.is_main_process() and results:
        print_csv_format({k: v for k, v in results.items() if isinstance(v, dict)})
    return results


def setup(args):
    """Config from args (file + overrides), checked; logging and config.yaml in OUTPUT_DIR."""
    cfg = load_config(args.config_file, args.opts)
    if not args.eval_only:
        check_weights(cfg.MODEL.WEIGHTS)
    cfg.freeze()
    default_setup(cfg, args)
    setup_logger(cfg.OUTPUT_DIR, distributed_rank=comm.get_rank(), name="riskmap")
    return cfg


def _load_model(cfg, weights: str):
    model = Trainer.build_model(cfg)
    RiskmapCheckpointer(model, save_dir=cfg.OUTPUT_DIR).resume_or_load(weights, resume=False)
    model.eval()
    return model



def _explicit_weights(args) -> bool:
    """MODEL.WEIGHTS names weights on the command line. ``MODEL.WEIGHTS ""`` does not: with
    --eval-only it repeats the from-scratch training's command line, whose final weights
    (built with the same from-scratch norms) are meant, not a random model."""
    opts = list(args.opts or [])
    return any(k == "MODEL.WEIGHTS" and v not in ("", '""', "''")
               for k, v in zip(opts[0::2], opts[1::2]))


def _write_run_results(cfg, eval_results: dict, iterations: dict[str, int]) -> None:
    if not comm.is_main_process():
        return
    doc = build_results(eval_results, run=cfg.RISKMAP.RUN_NAME, grouping=cfg.RISKMAP.GROUPING,
                        augment=cfg.RISKMAP.AUGMENT.ENABLED, dataset=cfg.DATASETS.TEST[0],
                        iterations=iterations,
                        lookup_nms_thresh=cfg.RISKMAP.LOOKUP_NMS_THRESH)
    path = write_results(cfg.OUTPUT_DIR, doc)
    logger.info("Results written to %s", path)


def prune_checkpoints(stage_dir: Path) -> list[Path]:
    """Delete a finished stage's periodic ``model_<iter>.pth``: they only serve to resume it,
    and ``model_final.pth`` (weights, optimizer, iteration) resumes it as well. At the paper's
    scale they are 2 × 6 × 2 ResNet-50 checkpoints a sweep no longer needs. Returns what went;
    does nothing while the stage has no ``model_final.pth`` or its ``last_checkpoint`` names
    another file."""
    final = stage_dir / FINAL_MODEL
    tag = stage_dir / LAST_CHECKPOINT
    if not final.is_file() or not tag.is_file() or tag.read_text().strip() != FINAL_MODEL:
        return []
    gone = [f for f in sorted(stage_dir.glob("model_*.pth")) if f.name != FINAL_MODEL]
    for f in gone:
        f.unlink(missing_ok=True)
    return gone


def _run_stages(cfg, args, iterations, wandb_run) -> str:
    """Train every stage not finished yet; return the final weights' path."""
    weights = cfg.MODEL.WEIGHTS
    done_iters = 0
    for stage in STAGES:
        n = iterations[stage]
        stage_dir = Path(cfg.OUTPUT_DIR) / stage
        final = stage_dir / FINAL_MODEL
        if n == 0:
            logger.info("Stage %s: 0 iterations planned, skipped", stage)
            continue
        if args.resume and final.is_file():
            logger.info("Stage %s: finished earlier (%s), skipped", stage, final)
        else:
            scfg = stage_config(cfg, stage, n, weights)
            if comm.is_main_process():
                write_text(stage_dir / CONFIG_FILE, scfg.dump())
            logger.info("Stage %s: %d iterations, FREEZE_AT %d, init %s; %s, %s, %s", stage, n,
                        stage_freeze_at(cfg, stage), weights or "(random)", _lr_text(scfg),
                        _warmup_text(scfg, True), _clip_text(scfg))
            if wandb_run is not None:
                wandb_run.config.update({"stage": stage}, allow_val_change=True)
            trainer = Trainer(scfg, stage=stage, wandb_run=wandb_run, step_offset=done_iters,
                              total_iters=sum(iterations.values()), events_dir=cfg.OUTPUT_DIR)
            trainer.resume_or_load(resume=args.resume)
            trainer.train()
            del trainer
            comm.synchronize()
            if comm.is_main_process():
                prune_checkpoints(stage_dir)
        weights = str(final)
        done_iters += n
    return weights


def main(args):
    """One training (or --eval-only) process; args from detectron2's default_argument_parser()."""
    register_datasets()
    cfg = setup(args)
    run_dir = Path(cfg.OUTPUT_DIR)
    iterations = plan_iterations(cfg) if not args.eval_only else _planned_or_zero(cfg)
    wandb_run = None
    if cfg.RISKMAP.WANDB.ENABLED and comm.is_main_process():
        wandb_run = init_wandb(cfg, job_type="eval" if args.eval_only else "train")
    try:
        if args.eval_only:
            weights = cfg.MODEL.WEIGHTS
            if not _explicit_weights(args):
                found = final_weights(run_dir)
                weights = str(found) if found else weights
            check_weights(weights)
            logger.info("Evaluating weights %s", weights or "(random init)")
            model = _load_model(cfg, weights)
        else:
            if comm.is_main_process() and not args.resume and (run_dir / RESULTS_FILE).exists():
                # A fresh training in an old run folder: its results are no longer this run's.
                (run_dir / RESULTS_FILE).unlink()
            weights = _run_stages(cfg, args, iterations, wandb_run)
            model = _load_model(cfg, weights)
        with torch.no_grad():
            results = evaluate(cfg, model)
        _write_run_results(cfg, results, iterations)
        if wandb_run is not None and results:
            log_evaluation(wandb_run, results, step=sum(iterations.values()))
        comm.synchronize()
        return results
    finally:
        if wandb_run is not None:
            wandb_run.finish()
        if torch.distributed.is_initialized():
            # A process that exits with a live gloo group can abort in its destructor
            # ("terminate called without an active exception") after the work is done.
            torch.distributed.destroy_process_group()


def _planned_or_zero(cfg) -> OrderedDict[str, int]:
    try:
        return plan_iterations(cfg)
    except (KeyError, ConfigError):
        return OrderedDict((s, 0) for s in STAGES)


def preflight(cfg, args) -> None:
    """The checks of ``main`` that need no model, before the run folder is created: OUTPUT_DIR
    can be a folder that no live job trains, the datasets are registered, MODEL.WEIGHTS can
    be loaded (training)."""
    check_folder(cfg.OUTPUT_DIR)
    other = run_lock.live_holder(cfg.OUTPUT_DIR)  # first: the most useful message
    if other is not None and not run_lock.same_job(other, run_lock.current_holder()):
        raise run_lock.RunLockedError(run_lock.locked_message(cfg.OUTPUT_DIR, other))
    names = [*([] if args.eval_only else cfg.DATASETS.TRAIN), *cfg.DATASETS.TEST]
    check_registered(list(dict.fromkeys(names)))
    check_annotations(list(dict.fromkeys(names)))
    if not args.eval_only:
        check_weights(cfg.MODEL.WEIGHTS)


def _launched_main(args) -> None:
    """``main`` in a process that ``launch`` started (world size > 1), then its exit without
    the interpreter's teardown. DDP's reducer keeps the gloo group alive past
    ``destroy_process_group``; its destructor, run at interpreter exit, can abort the process
    ("terminate called without an active exception", SIGABRT) after every output is written,
    and ``launch`` then reports the finished training as failed. Logs are flushed first; an
    exception in ``main`` propagates as before."""
    main(args)
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    os._exit(0)


def check_launch_arguments(args) -> None:
    """ConfigError naming the option for a missing ``--config-file`` and process counts
    that name no process (``--num-gpus`` < 0, ``--num-machines`` < 1, ``--machine-rank``
    outside 0 .. num_machines - 1), before any work."""
    if not args.config_file:
        raise ConfigError("--config-file is required: the run's config, e.g. --config-file "
                          "configs/cpu/safety_plain.yaml (docs/training.md)")
    if args.num_gpus < 0 or args.num_machines < 1:
        raise ConfigError(f"--num-gpus {args.num_gpus} / --num-machines {args.num_machines}: "
                          "give --num-gpus >= 0 (processes per machine; 0 and 1 train in this "
                          "process) and --num-machines >= 1")
    if not 0 <= args.machine_rank < args.num_machines:
        raise ConfigError(f"--machine-rank {args.machine_rank}: must be 0 .. --num-machines - 1 "
                          f"({args.num_machines - 1})")


def launch_training(args):
    """detectron2 ``launch`` of ``main`` over args.num_gpus processes (gloo on CPU)."""
    check_launch_arguments(args)
    if args.num_gpus > 1 and not torch.cuda.is_available():
        opts = list(args.opts or [])
        if "MODEL.DEVICE" not in opts[0::2]:
            args.opts = [*opts, "MODEL.DEVICE", "cpu"]
    cfg = load_config(args.config_file, args.opts)
    run_dir = cfg.OUTPUT_DIR
    preflight(cfg, args)
    watch_output(run_dir)  # a run that fails with a bad argument leaves no empty folders
    # The run folder's lock (riskmap.engine.run_lock): one live training per folder. Taken
    # here, before launch, by the one process that starts the others on this machine.
    holder = run_lock.acquire(run_dir) if args.machine_rank == 0 else None
    try:
        # several processes: each is a child that exits cleanly (_launched_main); one: main
        # runs here and returns its results
        several = args.num_gpus * args.num_machines > 1
        return launch(_launched_main if several else main, args.num_gpus,
                      num_machines=args.num_machines, machine_rank=args.machine_rank,
                      dist_url=args.dist_url, args=(args,))
    finally:
        if holder is not None:
            run_lock.release(run_dir, holder)
