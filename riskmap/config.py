"""The project's config keys (``cfg.RISKMAP``) and a start-up check of a whole config.

``add_riskmap_config(cfg)`` adds every key with its default; ``load_config`` merges a
config file and command-line overrides and turns detectron2's bare "Non-existent key"
and "Type mismatch" errors into a message that names the key, the file and the valid
choices. The merged config is then checked against a typed schema (:class:`ConfigKeys`:
every RISKMAP key and the detectron2 keys the project relies on; a run's ``config.yaml``:
:class:`RunConfigKeys`): strict types, finite numbers, ranges and upper limits, the first
fault one ConfigError line naming the key, where it was set and what it must be
(docs/schemas.md).

Every config file (a preset, a run's ``config.yaml``, their ``_BASE_`` files) is read by
:func:`read_config_file` with ``yaml.safe_load``: a Python tag (``!!python/object/apply:...``)
is refused with a ConfigError naming the file and constructs nothing. (detectron2's own
file merge falls back to PyYAML's unsafe loader there: it warns, then runs the tag.)
"""

from __future__ import annotations

import ast
import difflib
import logging
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import yaml
from detectron2.config import CfgNode as CN
from detectron2.config import get_cfg
from detectron2.config.compat import downgrade_config, guess_version, upgrade_config
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
)
from pydantic.fields import FieldInfo
from pydantic_core import PydanticCustomError

import riskmap.modeling.backbone  # noqa: F401  (registers the CPU preset's backbone)
from riskmap.classes import REPO_ROOT, load_class_table
from riskmap.data.names import SPLITS, DatasetName
from riskmap.data.schemas import MAX_IMAGE_SIDE

OPTIMIZERS = ("SGD", "AdamW")
# Kernels of the ROI heads' ROIAlign on CPU (riskmap.modeling.roi_align).
CPU_ROI_ALIGNS = ("sparse", "torchvision")
# RISKMAP.CLASS_HEAD_INIT: how class heads that MODEL.WEIGHTS does not fit start.
CLASS_HEAD_INITS = ("random", "agnostic")
# detectron2's per-parameter clip types, and "full_model": one norm over all gradients
# (riskmap.engine.training builds that one; detectron2 itself has only the first two).
CLIP_TYPES = ("value", "norm", "full_model")
# RISKMAP.WANDB.MODE: "" = online if an API key is configured, else offline.
WANDB_MODES = ("", "online", "offline")
# Norms that hold statistics learned elsewhere: random weights give them nothing to freeze.
FROZEN_NORMS = ("FrozenBN",)
SCRATCH_NORM = "GN"
BASE_KEY = "_BASE_"  # detectron2's key of the files a config file builds on

logger = logging.getLogger(__name__)


class ConfigError(ValueError):
    """A config file or override is wrong; the message names the key and the fix."""


def add_riskmap_config(cfg: CN) -> CN:
    """Add the ``RISKMAP`` keys (with defaults) to a detectron2 config, in place."""
    _C = cfg
    _C.RISKMAP = CN()
    # Dataset prefix: DATASETS.TRAIN/TEST become "<DATASET>_<GROUPING>_train" / "_test"
    # (registered by riskmap.data.datasets.register_all from $DETECTRON2_DATASETS/<DATASET>/).
    _C.RISKMAP.DATASET = "industrial"
    # Class grouping to train on: a grouping of datasets/classes.csv (individual, type, safety).
    _C.RISKMAP.GROUPING = "safety"
    # Split evaluated at the end of training and by --eval-only (test, val or train).
    _C.RISKMAP.EVAL_SPLIT = "test"
    # Name of the run in results.json and wandb; "" = the config file's name without .yaml.
    _C.RISKMAP.RUN_NAME = ""
    # Epochs of stage "heads" (ResNet frozen, FREEZE_AT 5: FPN, RPN and ROI heads train).
    _C.RISKMAP.HEADS_EPOCHS = 10.0
    # Epochs of stage "all" (every layer unless ALL_FREEZE_AT), from the heads' final weights.
    # 0 skips a stage; a stage runs ceil(epochs * STEPS_PER_EPOCH) iterations.
    _C.RISKMAP.ALL_EPOCHS = 5.0
    # MODEL.BACKBONE.FREEZE_AT of stage "all" (detectron2's meaning: 1 = the stem frozen,
    # 2 = stem and res2, ...); 0 = every layer trains, as in the paper.
    _C.RISKMAP.ALL_FREEZE_AT = 0
    # Optimizer: "SGD" (detectron2's, SOLVER.MOMENTUM) or "AdamW" (betas 0.9/0.999); both
    # take SOLVER.BASE_LR, WEIGHT_DECAY and CLIP_GRADIENTS.
    _C.RISKMAP.OPTIMIZER = "SGD"
    # ROIAlign of the ROI heads when MODEL.DEVICE is cpu: "sparse" (two sparse matrix
    # products: torchvision's values and gradients, a 3.5x faster backward) or "torchvision".
    # Needs a fixed POOLER_SAMPLING_RATIO >= 1 (0 falls back to torchvision).
    _C.RISKMAP.CPU_ROI_ALIGN = "sparse"
    # Probability at which predicted masks are binarized (detectron2: 0.5;
    # riskmap.modeling.mask_threshold).
    _C.RISKMAP.MASK_THRESHOLD = 0.5
    # Class-weighted box-head classification loss (riskmap.modeling.class_weights): class c
    # weighs (mean count / count_c) ** POWER over the training set's instances, background 1,
    # clipped to [1 / MAX, MAX]. 0 = detectron2's unweighted loss.
    _C.RISKMAP.CLASS_WEIGHT_POWER = 0.0
    _C.RISKMAP.CLASS_WEIGHT_MAX = 10.0
    # Class heads (box classifier, box regressor, mask predictor) whose shape differs from
    # MODEL.WEIGHTS': "random" = detectron2's fresh initialization; "agnostic" = where the
    # initial weights hold one-class heads (the class-agnostic base weights), every class
    # starts as a copy of that one class (riskmap.engine.weights.tile_agnostic_heads).
    _C.RISKMAP.CLASS_HEAD_INIT = "random"
    # Lookup (b) of the individual/type runs: IoU threshold of the class-wise NMS applied to
    # the detections after relabelling them to safety classes (one object seen as "rack"
    # and "shelf" would otherwise count once right and once wrong); 0.5 as detectron2's
    # MODEL.ROI_HEADS.NMS_THRESH_TEST. 0 or negative: no NMS.
    _C.RISKMAP.LOOKUP_NMS_THRESH = 0.5
    # Iterations (batches of SOLVER.IMS_PER_BATCH images) of one epoch. 0 = one full pass
    # over the training set: ceil(images / IMS_PER_BATCH), counting the images detectron2's
    # loader trains on (without those that DATALOADER.FILTER_EMPTY_ANNOTATIONS drops).
    _C.RISKMAP.STEPS_PER_EPOCH = 0

    # Live imgaug augmentation of training images (never of test images).
    _C.RISKMAP.AUGMENT = CN()
    # Off for the paper's "plain" runs, on for its "augm." runs.
    _C.RISKMAP.AUGMENT.ENABLED = False
    # imgaug SomeOf: how many of the five augmenters are applied to one image (min, max).
    _C.RISKMAP.AUGMENT.SOME_OF = (1, 3)
    # (1) horizontal flip: no parameter; when chosen it always flips.
    # (2) motion blur: kernel size range in pixels (odd sizes >= 3).
    _C.RISKMAP.AUGMENT.MOTION_BLUR_KERNEL = (3, 7)
    # (3) dropout and noise: fraction of pixels set to black (range) ...
    _C.RISKMAP.AUGMENT.DROPOUT = (0.0, 0.03)
    # ... and the std of additive Gaussian noise, in 8-bit intensity units (range).
    _C.RISKMAP.AUGMENT.NOISE_STD = (0.0, 10.0)
    # (4) hue shift (imgaug hue units, -255..255 = full circle) and saturation shift (range).
    _C.RISKMAP.AUGMENT.HUE_SHIFT = (-20, 20)
    _C.RISKMAP.AUGMENT.SATURATION_SHIFT = (-30, 30)
    # (5) perspective transform: std of the corner jitter, as a fraction of the image size.
    _C.RISKMAP.AUGMENT.PERSPECTIVE_SCALE = (0.02, 0.08)

    # Weights & Biases logging (offline when no API key is configured).
    _C.RISKMAP.WANDB = CN()
    # False: no wandb at all.
    _C.RISKMAP.WANDB.ENABLED = True
    _C.RISKMAP.WANDB.PROJECT = "riskmap"
    # wandb entity (user or team); "" = the default entity of the API key.
    _C.RISKMAP.WANDB.ENTITY = ""
    # Groups runs in the wandb UI (e.g. one sweep); "" = none.
    _C.RISKMAP.WANDB.GROUP = ""
    # "online", "offline" or "" (= online if an API key is configured, else offline).
    _C.RISKMAP.WANDB.MODE = ""
    return cfg


def _valid_keys_hint(cfg: CN, full_key: str) -> str:
    """The valid keys beside a misspelt ``full_key`` (with close matches first)."""
    parts = full_key.split(".")
    node = cfg
    prefix = []
    for p in parts[:-1]:
        if isinstance(node, CN) and p in node:
            node = node[p]
            prefix.append(p)
        else:
            break
    if not isinstance(node, CN):
        return ""
    wrong = parts[len(prefix)]
    keys = sorted(node.keys())
    close = difflib.get_close_matches(wrong, keys, n=3)
    where = ".".join(prefix) or "the top level"
    hint = f"; valid keys under {where}: {', '.join(keys)}"
    if close:
        hint = f"; did you mean {' or '.join('.'.join([*prefix, c]) for c in close)}?" + hint
    return hint


def _unknown_key_error(cfg: CN, err: Exception, source: str) -> ConfigError | None:
    m = re.search(r"Non-existent (?:config )?key: ([\w.]+)", str(err))
    if not m:
        return None
    key = m.group(1)
    return ConfigError(f"unknown config key {key} in {source}{_valid_keys_hint(cfg, key)}")


# ---------------------------------------------------------------------------- typed schema
# The checked keys as pydantic models, strict (no conversion: text is no number, a number
# no name, True no number), NaN and infinities refused, with ranges and upper limits: no
# value may ask for an input or a batch that exhausts memory, or a run that never ends.
# Each field's ``title`` says what it must be, its ``description`` what it means; the
# first fault becomes one ConfigError line (:func:`check_config`).

MAX_EPOCHS = 1.0e4
MAX_ITERATIONS = 10**9  # SOLVER.MAX_ITER, CHECKPOINT_PERIOD, TEST.EVAL_PERIOD, steps per epoch
MAX_IMS_PER_BATCH = 1024
MAX_BLUR_KERNEL = 99  # px: RISKMAP.AUGMENT.MOTION_BLUR_KERNEL
MAX_DETECTIONS = 10**4  # TEST.DETECTIONS_PER_IMAGE
MAX_CLASSES = 10**4  # MODEL.ROI_HEADS.NUM_CLASSES of a run
MAX_WORKERS = 256  # DATALOADER.NUM_WORKERS
MAX_NAME = 200  # characters of a dataset, run or wandb name
MAX_LIST = 100  # entries of INPUT.MIN_SIZE_TRAIN, DATASETS.TRAIN / TEST

_KEYS = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False, frozen=True)
# detectron2's own sections: only the keys listed are checked (yacs checks the others' types).
_SOME_KEYS = ConfigDict(strict=True, extra="ignore", allow_inf_nan=False, frozen=True)


def _valid(values) -> str:
    return ", ".join(repr(v) if v == "" else str(v) for v in values)


def _choice(values: tuple[str, ...]):
    """Text that is one of ``values`` (their list is the schema's ``enum``)."""
    def check(value: str) -> str:
        if value not in values:
            raise PydanticCustomError("choice", "not a valid choice", {"valid": _valid(values)})
        return value
    return Annotated[str, AfterValidator(check), Field(json_schema_extra={"enum": list(values)})]


def _folder_name(value: str) -> str:
    if not value or value in (".", "..") or "/" in value or "\\" in value or "\0" in value:
        raise PydanticCustomError("name", "not a plain folder name")
    return value


def _pair(kind: type, lo: float, hi: float):
    """(min, max) of ``kind`` with lo <= min <= max <= hi (the schema's ``pair``)."""
    def check(pair: list) -> list:
        if not lo <= pair[0] <= pair[1] <= hi:
            raise PydanticCustomError("pair", "out of range")
        return pair
    return Annotated[list[kind], Field(min_length=2, max_length=2,
                                       json_schema_extra={"pair": [lo, hi]}),
                     AfterValidator(check)]


Name = Annotated[str, Field(max_length=MAX_NAME)]
Iterations = Annotated[int, Field(ge=0, le=MAX_ITERATIONS)]
Side = Annotated[int, Field(gt=0, le=MAX_IMAGE_SIDE)]
Unit = Annotated[float, Field(ge=0.0, le=1.0)]


def _key(title: str = "", meaning: str = "") -> Any:
    """A field's ``title`` (what the value must be; a choice's: its ``enum``) and
    ``description`` (what it is)."""
    return Field(title=title, description=meaning)


class AugmentKeys(BaseModel):
    """``RISKMAP.AUGMENT``: the live imgaug augmentation of training images."""

    model_config = _KEYS
    ENABLED: bool = _key("True or False", "live augmentation of training images")
    SOME_OF: _pair(int, 0, 5) = _key(
        "(min, max) whole numbers with 0 <= min <= max <= 5",
        "how many of the five augmenters apply to one image")
    MOTION_BLUR_KERNEL: _pair(int, 3, MAX_BLUR_KERNEL) = _key(
        f"(min, max) whole kernel sizes in px with 3 <= min <= max <= {MAX_BLUR_KERNEL}",
        "the motion blur's kernel size range")
    DROPOUT: _pair(float, 0.0, 1.0) = _key(
        "(min, max) fractions with 0 <= min <= max <= 1",
        "the fraction of pixels set to black (range)")
    NOISE_STD: _pair(float, 0.0, 255.0) = _key(
        "(min, max) with 0 <= min <= max <= 255", "the Gaussian noise's std in 8-bit units")
    HUE_SHIFT: _pair(int, -255, 255) = _key(
        "(min, max) whole numbers with -255 <= min <= max <= 255",
        "the hue shift in imgaug hue units (-255..255 = the full circle)")
    SATURATION_SHIFT: _pair(int, -255, 255) = _key(
        "(min, max) whole numbers with -255 <= min <= max <= 255", "the saturation shift")
    PERSPECTIVE_SCALE: _pair(float, 0.0, 1.0) = _key(
        "(min, max) with 0 <= min <= max <= 1",
        "the perspective corner jitter's std, a fraction of the image size")


class WandbKeys(BaseModel):
    """``RISKMAP.WANDB``: Weights & Biases logging."""

    model_config = _KEYS
    ENABLED: bool = _key("True or False", "False: no wandb at all")
    PROJECT: Name = _key(f"text of at most {MAX_NAME} characters", "the wandb project")
    ENTITY: Name = _key(f"text of at most {MAX_NAME} characters",
                        "the wandb user or team; '' = the API key's default")
    GROUP: Name = _key(f"text of at most {MAX_NAME} characters", "'' = no group")
    MODE: _choice(WANDB_MODES) = _key(
        meaning="'' = online if an API key is configured, else offline")


class RiskmapKeys(BaseModel):
    """``RISKMAP``: every key of :func:`add_riskmap_config`."""

    model_config = _KEYS
    DATASET: Annotated[Name, AfterValidator(_folder_name)] = _key(
        f"a folder name (not empty, no '/', at most {MAX_NAME} characters)",
        "name the dataset folder under $DETECTRON2_DATASETS (e.g. industrial)")
    GROUPING: str = _key("a grouping of the class table (datasets/classes.csv)")
    EVAL_SPLIT: _choice(SPLITS) = _key(meaning="the split evaluated at the end of training")
    RUN_NAME: Name = _key(f"text of at most {MAX_NAME} characters",
                          "'' = the config file's name")
    HEADS_EPOCHS: Annotated[float, Field(ge=0.0, le=MAX_EPOCHS)] = _key(
        f">= 0 and <= {MAX_EPOCHS:.0f} (a number of epochs)", "0 skips stage 'heads'")
    ALL_EPOCHS: Annotated[float, Field(ge=0.0, le=MAX_EPOCHS)] = _key(
        f">= 0 and <= {MAX_EPOCHS:.0f} (a number of epochs)", "0 skips stage 'all'")
    ALL_FREEZE_AT: Annotated[int, Field(ge=0, le=5)] = _key(
        "a whole number in 0..5",
        "detectron2's FREEZE_AT (0 to 5) of stage 'all': 0 = every layer trains")
    OPTIMIZER: _choice(OPTIMIZERS) = _key()
    CPU_ROI_ALIGN: _choice(CPU_ROI_ALIGNS) = _key(meaning="the ROI heads' ROIAlign on CPU")
    MASK_THRESHOLD: Annotated[float, Field(gt=0.0, lt=1.0)] = _key(
        "in (0, 1) (a probability)", "the probability at which masks are binarized")
    CLASS_WEIGHT_POWER: Annotated[float, Field(ge=0.0, le=10.0)] = _key(
        ">= 0 and <= 10", "0 = detectron2's unweighted classification loss")
    CLASS_WEIGHT_MAX: Annotated[float, Field(ge=1.0, le=1.0e6)] = _key(
        ">= 1 and <= 1e6", "class weights are clipped to [1 / MAX, MAX]")
    CLASS_HEAD_INIT: _choice(CLASS_HEAD_INITS) = _key(
        meaning="how class heads that MODEL.WEIGHTS does not fit start")
    LOOKUP_NMS_THRESH: Annotated[float, Field(le=1.0)] = _key(
        "an IoU <= 1 (0 or negative: no NMS)", "the NMS after relabelling to safety classes")
    STEPS_PER_EPOCH: Annotated[int, Field(ge=0, le=MAX_ITERATIONS)] = _key(
        f">= 0 and <= {MAX_ITERATIONS} (whole iterations)",
        "0 = one full pass over the training set")
    AUGMENT: AugmentKeys
    WANDB: WandbKeys

    @field_validator("GROUPING")
    @classmethod
    def _grouping(cls, value: str, info: ValidationInfo) -> str:
        names = (info.context or {}).get("groupings", ())
        if value not in names:
            raise PydanticCustomError("choice", "not a grouping", {"valid": _valid(names)})
        return value


class ClipGradientsKeys(BaseModel):
    model_config = _SOME_KEYS
    ENABLED: bool = _key("True or False")
    CLIP_TYPE: str = _key(f"one of {_valid(CLIP_TYPES)} (when ENABLED)")
    CLIP_VALUE: Annotated[float, Field(gt=0.0)] = _key("a finite number > 0",
                                                      "the gradients' clip value or norm")

    @field_validator("CLIP_TYPE")
    @classmethod
    def _clip_type(cls, value: str, info: ValidationInfo) -> str:
        if info.data.get("ENABLED") and value not in CLIP_TYPES:
            raise PydanticCustomError("choice", "not a clip type", {"valid": _valid(CLIP_TYPES)})
        return value


class SolverKeys(BaseModel):
    model_config = _SOME_KEYS
    BASE_LR: Annotated[float, Field(gt=0.0, le=10.0)] = _key("> 0 and <= 10",
                                                            "the base learning rate")
    IMS_PER_BATCH: Annotated[int, Field(gt=0, le=MAX_IMS_PER_BATCH)] = _key(
        f"a whole number in 1..{MAX_IMS_PER_BATCH}", "images per batch over all processes")
    MAX_ITER: Iterations = _key(f"a whole number in 0..{MAX_ITERATIONS}")
    WARMUP_ITERS: Iterations = _key(f"a whole number in 0..{MAX_ITERATIONS}")
    CHECKPOINT_PERIOD: Annotated[int, Field(gt=0, le=MAX_ITERATIONS)] = _key(
        f"a whole number in 1..{MAX_ITERATIONS}", "iterations between checkpoints")
    WEIGHT_DECAY: Unit = _key("in [0, 1]")
    MOMENTUM: Unit = _key("in [0, 1]")
    CLIP_GRADIENTS: ClipGradientsKeys


class InputKeys(BaseModel):
    model_config = _SOME_KEYS
    MIN_SIZE_TRAIN: Annotated[list[Side], Field(min_length=1, max_length=MAX_LIST)] = _key(
        f"a list of 1 to {MAX_LIST} whole sizes in 1..{MAX_IMAGE_SIDE} px, e.g. (192,)",
        "the training images' shorter side (one drawn per image)")
    MAX_SIZE_TRAIN: Side = _key(f"a whole size in 1..{MAX_IMAGE_SIDE} px")
    MIN_SIZE_TEST: Annotated[int, Field(ge=0, le=MAX_IMAGE_SIDE)] = _key(
        f"a whole size in 0..{MAX_IMAGE_SIDE} px", "0 = test images keep their size")
    MAX_SIZE_TEST: Side = _key(f"a whole size in 1..{MAX_IMAGE_SIDE} px")


class RoiHeadsKeys(BaseModel):
    model_config = _SOME_KEYS
    SCORE_THRESH_TEST: Unit = _key("in [0, 1] (a score)")
    NMS_THRESH_TEST: Unit = _key("in [0, 1] (an IoU)")


class ModelKeys(BaseModel):
    model_config = _SOME_KEYS
    ROI_HEADS: RoiHeadsKeys


class TestKeys(BaseModel):
    model_config = _SOME_KEYS
    EVAL_PERIOD: Iterations = _key(f">= 0 and <= {MAX_ITERATIONS} (whole iterations)",
                                   "0 = no periodic evaluation")
    DETECTIONS_PER_IMAGE: Annotated[int, Field(gt=0, le=MAX_DETECTIONS)] = _key(
        f"a whole number in 1..{MAX_DETECTIONS}")


class DataloaderKeys(BaseModel):
    model_config = _SOME_KEYS
    NUM_WORKERS: Annotated[int, Field(ge=0, le=MAX_WORKERS)] = _key(
        f"a whole number in 0..{MAX_WORKERS}")


class ConfigKeys(BaseModel):
    """A whole config: every RISKMAP key and the detectron2 keys the project relies on that
    yacs checks only for their type (other keys: yacs' type check only)."""

    model_config = _SOME_KEYS
    RISKMAP: RiskmapKeys
    SOLVER: SolverKeys
    INPUT: InputKeys
    MODEL: ModelKeys
    TEST: TestKeys
    DATALOADER: DataloaderKeys


class RunRoiHeadsKeys(RoiHeadsKeys):
    NUM_CLASSES: Annotated[int, Field(gt=0, le=MAX_CLASSES)] = _key(
        f"a whole number in 1..{MAX_CLASSES}", "the grouping's number of classes")


class RunModelKeys(ModelKeys):
    ROI_HEADS: RunRoiHeadsKeys


DatasetNames = Annotated[list[Annotated[Name, Field(min_length=1)]],
                         Field(min_length=1, max_length=MAX_LIST)]


class DatasetsKeys(BaseModel):
    model_config = _SOME_KEYS
    TRAIN: DatasetNames = _key(f"a list of 1 to {MAX_LIST} dataset names",
                               "<dataset>_<grouping>_train, as training set it")
    TEST: DatasetNames = _key(f"a list of 1 to {MAX_LIST} dataset names",
                              "<dataset>_<grouping>_<split>, as training set it")


class RunConfigKeys(ConfigKeys):
    """A run's ``config.yaml``: :class:`ConfigKeys` and the keys that training derived
    (the class count, the dataset names), which the run's readers rely on."""

    MODEL: RunModelKeys
    DATASETS: DatasetsKeys


def _plain(node):
    """A config (CfgNode) as plain dicts and lists, as the models read it."""
    if isinstance(node, dict):
        return {k: _plain(v) for k, v in node.items()}
    if isinstance(node, (list, tuple)):
        return [_plain(v) for v in node]
    return node


def _field(model: type[BaseModel], loc: tuple) -> tuple[str, FieldInfo | None, type | None]:
    """(dotted key, its field, the model holding it) of a pydantic ``loc``; list indexes
    inside a field are left out."""
    parts = []
    info = None
    for part in loc:
        if not isinstance(part, str) or model is None:
            break
        parts.append(part)
        info = model.model_fields.get(part)
        inner = info.annotation if info is not None else None
        if not (isinstance(inner, type) and issubclass(inner, BaseModel)):
            return ".".join(parts), info, model
        model = inner
    return ".".join(parts), info, model


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _kind(value) -> str:
    return {dict: "a mapping", list: "a list", tuple: "a list", str: "text", bool: "a boolean",
            int: "a whole number", float: "a number"}.get(type(value), type(value).__name__)


def _expected(info: FieldInfo | None) -> tuple[str, str]:
    """(what a field's value must be, ``'; <what it means>'`` or '')."""
    if info is None:
        return "", ""
    inner = info.annotation
    if isinstance(inner, type) and issubclass(inner, BaseModel):
        return f"a mapping of its keys {', '.join(inner.model_fields)}", ""
    title = info.title or ""
    if not title and "enum" in (info.json_schema_extra or {}):
        title = f"one of {_valid(info.json_schema_extra['enum'])}"
    return title, f"; {info.description}" if info.description else ""


def config_problem(doc: dict, model: type[BaseModel] = ConfigKeys,
                   where: Callable[[str], str] | None = None) -> str | None:
    """What is wrong with config ``doc`` (plain dicts and lists) as ``model``: one line
    naming the key, where it was set (``where(key)``, e.g. "the command-line overrides"),
    what is wrong and what the key means; None if nothing is."""
    try:
        model.model_validate(doc, context={"groupings": load_class_table().names})
        return None
    except ValidationError as e:
        err = e.errors(include_url=False)[0]
    key, info, holder = _field(model, tuple(err.get("loc", ())))
    source = where(key) if where is not None else ""
    src = f" in {source}" if source else ""
    value = err.get("input")
    parent = key.rpartition(".")[0]
    if err["type"] == "missing":
        return (f"{key} is missing{src}: a mapping given for {parent} must hold all its keys "
                f"({', '.join(holder.model_fields)}); set single keys instead ({key} VALUE)")
    if err["type"] == "extra_forbidden":
        return (f"unknown config key {key}{src}; valid keys under {parent}: "
                + ", ".join(holder.model_fields))
    if err["type"] == "choice":
        return f"unknown {key} {value!r}{src}; valid: {err['ctx']['valid']}"
    expected, meaning = _expected(info)
    whole = _lookup(doc, key)  # the key's value where the fault is one entry of it
    got = _short(value if whole is _MISSING or whole is value else whole)
    if err["type"] == "finite_number":
        got += " (not a finite number)"
    elif err["type"].endswith("_type") or err["type"] in ("too_short", "too_long"):
        size = f" of {len(value)} entries" if isinstance(value, list) else ""
        got += (f" ({_kind(value)}{size})" if whole is _MISSING or whole is value
                else f" ({_short(value)}: {_kind(value)})")
    return f"{key} must be {expected or 'valid'}, got {got}{src}{meaning}"


def check_config(cfg: CN, where: Callable[[str], str] | None = None,
                 model: type[BaseModel] = ConfigKeys) -> None:
    """Raise ConfigError if a value of ``cfg`` is wrong as ``model`` (:class:`ConfigKeys`:
    every RISKMAP key and the detectron2 keys the project relies on); ``where(key)``: where
    the key was set, for the message."""
    problem = config_problem(_plain(cfg), model, where)
    if problem is not None:
        raise ConfigError(problem)


_MISSING = object()


def _lookup(node, key: str):
    """The value at dotted ``key`` of nested dicts, or ``_MISSING``."""
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return _MISSING
        node = node[part]
    return node


_MISMATCH = re.compile(r"Type mismatch .* for config key: ([\w.]+)\s*$", re.S)


def _mismatch_error(e: Exception, cfg: CN, given, source: str) -> ConfigError | None:
    """yacs' "Type mismatch" of a key as one line naming the key, what it must be and
    ``source``; ``given``: the value given there (``_MISSING`` if unknown)."""
    m = _MISMATCH.search(str(e))
    if not m:
        return None
    key = m.group(1)
    default = _lookup(cfg, key)
    if isinstance(default, CN) and isinstance(given, dict):
        return ConfigError(f"{key} is a mapping of keys, given {_short(given)} in {source} as "
                           f"one value: set its keys one by one ({key}.<KEY> VALUE)")
    expected, meaning = _expected(_field(RunConfigKeys, tuple(key.split(".")))[1])
    if isinstance(default, float) and type(given) is int:
        return ConfigError(f"{key} is a number with a decimal point, given {given} in {source}: "
                           f"write {given}.0 (yacs takes no whole number for a float key)")
    if not expected:
        expected = (f"{_kind(_plain(default))} as its default {_short(_plain(default))}"
                    if default is not _MISSING else "of its default's type")
    got = f", got {_short(given)} ({_kind(given)})" if given is not _MISSING else ""
    return ConfigError(f"{key} must be {expected}{got} in {source}{meaning}")


def _source_of(key: str, config_file: str | None, file_doc: dict, opt_keys: set) -> str:
    """Where ``key`` (or a mapping above it) was set: the overrides, the file, or ''."""
    parts = key.split(".")
    if {".".join(parts[:i]) for i in range(1, len(parts) + 1)} & opt_keys:
        return "the command-line overrides"
    for i in range(len(parts), 0, -1):
        if _lookup(file_doc, ".".join(parts[:i])) is not _MISSING:
            return f"config file {config_file} (or its {BASE_KEY})"
    return ""


def scratch_norms(cfg: CN) -> str | None:
    """Switch frozen BatchNorm to GroupNorm when training from scratch; the notice, or None.

    With ``MODEL.WEIGHTS ""`` a frozen BatchNorm holds the initial statistics (mean 0, var 1):
    it normalizes nothing, activations grow through the ResNet and the losses diverge at once
    (paper preset at 64 px: total loss about 100 at the first iteration, about 3 with
    GroupNorm). GroupNorm needs no learned statistics. MODEL.RESNETS.NORM becomes "GN", and
    MODEL.FPN.NORM too where it is unset (""), as in the CPU preset. Changes ``cfg`` in
    place (it must not be frozen).
    """
    if cfg.MODEL.WEIGHTS or cfg.MODEL.RESNETS.NORM not in FROZEN_NORMS:
        return None
    frozen = cfg.MODEL.RESNETS.NORM
    cfg.MODEL.RESNETS.NORM = SCRATCH_NORM
    keys = ["MODEL.RESNETS.NORM"]
    if not cfg.MODEL.FPN.NORM:
        cfg.MODEL.FPN.NORM = SCRATCH_NORM
        keys.append("MODEL.FPN.NORM")
    return (f'training from scratch (MODEL.WEIGHTS ""): {" and ".join(keys)} set to '
            f'"{SCRATCH_NORM}" (GroupNorm) instead of "{frozen}", whose frozen statistics of '
            "random weights make the losses diverge; set MODEL.RESNETS.NORM to another "
            'trainable norm ("BN", "SyncBN") to override')


def dataset_names(cfg: CN) -> tuple[str, str]:
    """(train, evaluated) detectron2 dataset names: ``<DATASET>_<GROUPING>_<split>``."""
    d, g = cfg.RISKMAP.DATASET, cfg.RISKMAP.GROUPING
    return DatasetName(d, g, "train").name, DatasetName(d, g, cfg.RISKMAP.EVAL_SPLIT).name


def _ints_as_floats(cfg: CN, opts: list[str]) -> list[str]:
    """Let ``KEY 10`` set a float key (yacs would reject the int as a type mismatch)."""
    out = list(opts)
    for i in range(0, len(out), 2):
        node = cfg
        for part in out[i].split("."):
            node = node.get(part) if isinstance(node, CN) else None
        if isinstance(node, float) and re.fullmatch(r"[+-]?\d+", str(out[i + 1])):
            out[i + 1] = f"{out[i + 1]}.0"
    return out


def default_output_dir(config_file: str | None, run_name: str) -> str:
    """``runs/<config path below configs/ without .yaml>`` (e.g. runs/cpu/safety_aug)."""
    if config_file:
        parts = Path(config_file).with_suffix("").parts
        if "configs" in parts:
            rel = parts[len(parts) - 1 - parts[::-1].index("configs") + 1:]
            return str(Path("runs", *rel))
    return str(Path("runs") / run_name)


def resolve_weights_path(weights: str) -> str:
    """A relative MODEL.WEIGHTS that is not found from the current folder but is a file of the
    repository (the CPU configs' ``weights/base_object_r18.pth``) -> its absolute path.

    URLs, absolute paths, "" and files found from the current folder are returned unchanged.
    """
    if not weights or "://" in weights or Path(weights).is_absolute() or Path(weights).exists():
        return weights
    in_repo = REPO_ROOT / weights
    return str(in_repo) if in_repo.is_file() else weights


def _yaml_error(e: yaml.YAMLError, path: Path) -> ConfigError:
    """One line naming the file (and line) of a YAML error: a refused tag or bad syntax."""
    mark = getattr(e, "problem_mark", None)
    where = f"{path}, line {mark.line + 1}" if mark is not None else str(path)
    problem = " ".join(str(getattr(e, "problem", None) or e).split())
    tag = re.search(r"tag '([^']+)'", problem)
    if isinstance(e, yaml.constructor.ConstructorError) and tag:
        kind = "python tag" if "python/" in tag.group(1) else "tag"
        return ConfigError(f"{where}: {kind} {tag.group(1)} refused: config files are read "
                           "with a safe YAML loader, which constructs no Python objects and "
                           "runs nothing; remove the tag (a config from elsewhere may hold "
                           "code) and write the value as plain YAML")
    return ConfigError(f"config file {where}: not valid YAML ({problem}); fix the file "
                       "(brackets and quotes closed, two-space indents)")


def _merge_dicts(a: dict, b: dict, path: Path, at: tuple[str, ...] = ()) -> None:
    """Merge dict ``a`` into ``b`` (``a`` wins), as detectron2 merges a file into its base;
    ``at``: the keys above ``a``, for the message."""
    for k, v in a.items():
        if isinstance(v, dict) and k in b:
            key = ".".join(map(str, (*at, k)))
            if not isinstance(b[k], dict):
                raise ConfigError(f"config file {path}: cannot inherit key {key!r} from its "
                                  f"{BASE_KEY}: a mapping here, a value there "
                                  f"({_short(b[k])}); give {key} a value, not a mapping")
            _merge_dicts(v, b[k], path, (*at, k))
        else:
            b[k] = v


def read_config_file(path: str | os.PathLike, _seen: tuple[Path, ...] = ()) -> dict:
    """A config file as a dict, its ``_BASE_`` files merged in as detectron2 does (a relative
    ``_BASE_`` is relative to the file; a list merges in order; the file wins), read with
    ``yaml.safe_load`` only: a Python tag is a ConfigError naming the file, never run."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {path} not found")
    if path.resolve() in _seen:
        raise ConfigError(f"config file {path}: its {BASE_KEY} files include it again "
                          f"({' -> '.join(str(p) for p in (*_seen, path.resolve()))})")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise _yaml_error(e, path) from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"config file {path}: not a text file ({e})") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path}: expected a mapping of config keys, got "
                          f"{type(data).__name__}")
    if BASE_KEY not in data:
        return data
    bases = data.pop(BASE_KEY)
    base: dict = {}
    for b in bases if isinstance(bases, list) else [bases]:
        if not isinstance(b, str) or "://" in b:
            raise ConfigError(f"config file {path}: {BASE_KEY} {b!r} must name a local file")
        b_path = Path(os.path.expanduser(b))
        if not b_path.is_absolute():
            b_path = path.parent / b_path
        if not b_path.is_file():
            raise ConfigError(f"config file {path}: its {BASE_KEY} {b_path} not found")
        _merge_dicts(read_config_file(b_path, (*_seen, path.resolve())), base, path)
    _merge_dicts(data, base, path)
    return base


def merge_config_file(cfg: CN, path: str | os.PathLike, source: str | None = None) -> dict:
    """Merge config file ``path`` (:func:`read_config_file`: safe YAML, ``_BASE_`` resolved)
    into ``cfg`` with detectron2's key and type checks and its upgrade of older config
    VERSIONs, as detectron2's own file merge does; returns the file's keys (its bases merged
    in). Errors are ConfigError naming the file (``source``: how, default "config file
    <path>")."""
    path = Path(path)
    source = source or f"config file {path}"
    doc = read_config_file(path)
    try:
        loaded = CN(doc)
        version = loaded.get("VERSION", None)
        if version is None:
            version = guess_version(loaded, str(path))
        if version > cfg.VERSION:
            raise ConfigError(f"config file {path}: VERSION {version} is newer than this "
                              f"detectron2's {cfg.VERSION}; update detectron2")
        if version == cfg.VERSION:
            cfg.merge_from_other_cfg(loaded)
        else:
            logger.warning("config file %s: upgrading its VERSION %s to %s", path, version,
                           cfg.VERSION)
            old = downgrade_config(cfg, to_version=version)
            old.merge_from_other_cfg(loaded)
            new = upgrade_config(old)
            cfg.clear()
            cfg.update(new)
    except (KeyError, AssertionError) as e:
        err = _unknown_key_error(cfg, e, f"config file {path} (or its {BASE_KEY})")
        if err is None:
            raise ConfigError(f"config file {path}: {e}") from e
        raise err from None
    except ValueError as e:  # yacs: a value of the wrong type
        if isinstance(e, ConfigError):
            raise
        m = _MISMATCH.search(str(e))
        err = _mismatch_error(e, cfg, _lookup(doc, m.group(1)) if m else _MISSING, source)
        if err is not None:
            raise err from None
        raise ConfigError(f"config file {path}: {' '.join(str(e).split())}") from e
    return doc


def _literal(text: str):
    """A command-line value as yacs reads it: a Python literal, else the text itself."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return text


def load_config(config_file: str | None, opts: list[str] | None = None) -> CN:
    """detectron2 defaults + RISKMAP keys + ``config_file`` + ``opts``, checked
    (:func:`check_config`), derived keys set.

    Derived: DATASETS.TRAIN/TEST from RISKMAP.DATASET/GROUPING, ROI_HEADS.NUM_CLASSES from
    the class table, RISKMAP.RUN_NAME from the file name, GroupNorm for a from-scratch
    training of a frozen-BatchNorm config (:func:`scratch_norms`, logged). Errors are
    ConfigError.
    """
    cfg = get_cfg()
    add_riskmap_config(cfg)
    file_doc: dict = {}
    if config_file:
        path = Path(config_file)
        if not path.is_file():
            raise ConfigError(f"config file {config_file} not found")
        file_doc = merge_config_file(cfg, path, f"config file {path} (or its {BASE_KEY})")
    opts = list(opts or [])
    if opts:
        if len(opts) % 2:
            raise ConfigError(f"command-line overrides must be KEY VALUE pairs, got {opts}")
        try:
            cfg.merge_from_list(_ints_as_floats(cfg, opts))
        except (KeyError, AssertionError) as e:
            err = _unknown_key_error(cfg, e, "the command-line overrides")
            if err is None:
                raise ConfigError(f"command-line overrides: {e}") from e
            raise err from None
        except ValueError as e:
            m = _MISMATCH.search(str(e))
            given = dict(zip(opts[0::2], opts[1::2])).get(m.group(1), _MISSING) if m else _MISSING
            err = _mismatch_error(e, cfg, _MISSING if given is _MISSING else _literal(given),
                                  "the command-line overrides")
            if err is not None:
                raise err from None
            raise ConfigError(f"command-line overrides: {e}") from e
    opt_keys = set(opts[0::2])
    check_config(cfg, lambda key: _source_of(key, config_file, file_doc, opt_keys))
    notice = scratch_norms(cfg)
    if notice:
        logger.warning(notice)
    if not cfg.RISKMAP.RUN_NAME:
        cfg.RISKMAP.RUN_NAME = Path(config_file).stem if config_file else "run"
    if not cfg.OUTPUT_DIR:
        cfg.OUTPUT_DIR = default_output_dir(config_file, cfg.RISKMAP.RUN_NAME)
    cfg.MODEL.WEIGHTS = resolve_weights_path(cfg.MODEL.WEIGHTS)
    train, test = dataset_names(cfg)
    cfg.DATASETS.TRAIN = (train,)
    cfg.DATASETS.TEST = (test,)
    cfg.MODEL.ROI_HEADS.NUM_CLASSES = load_class_table().grouping(cfg.RISKMAP.GROUPING).num_classes
    return cfg
