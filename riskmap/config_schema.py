"""The typed schema of a config: every ``RISKMAP`` key (:class:`RiskmapKeys`), the
detectron2 keys the project relies on (:class:`ConfigKeys`) and a run's ``config.yaml``
(:class:`RunConfigKeys`, with the keys training derived). pydantic models, strict (no
conversion: text is no number, a number no name, True no number), NaN and infinities
refused, with ranges and upper limits; :func:`config_problem` turns the first fault into one
line naming the key, where it was set, what it must be and what it means. Loading and
merging a config file stay in :mod:`riskmap.config` (docs/schemas.md lists the models).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any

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

from riskmap.classes import load_class_table
from riskmap.data.names import SPLITS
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

# Upper limits: no value may ask for an input or a batch that exhausts memory, or a run that
# never ends. Each field's ``title`` says what it must be, its ``description`` what it means.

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


def plain_config(node):
    """A config (CfgNode) as plain dicts and lists, as the models read it."""
    if isinstance(node, dict):
        return {k: plain_config(v) for k, v in node.items()}
    if isinstance(node, (list, tuple)):
        return [plain_config(v) for v in node]
    return node


def field_of(model: type[BaseModel], loc: tuple) -> tuple[str, FieldInfo | None, type | None]:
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


def short_repr(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def kind_of(value) -> str:
    return {dict: "a mapping", list: "a list", tuple: "a list", str: "text", bool: "a boolean",
            int: "a whole number", float: "a number"}.get(type(value), type(value).__name__)


def expected_of(info: FieldInfo | None) -> tuple[str, str]:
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
    key, info, holder = field_of(model, tuple(err.get("loc", ())))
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
    expected, meaning = expected_of(info)
    whole = lookup_key(doc, key)  # the key's value where the fault is one entry of it
    got = short_repr(value if whole is MISSING or whole is value else whole)
    if err["type"] == "finite_number":
        got += " (not a finite number)"
    elif err["type"].endswith("_type") or err["type"] in ("too_short", "too_long"):
        size = f" of {len(value)} entries" if isinstance(value, list) else ""
        got += (f" ({kind_of(value)}{size})" if whole is MISSING or whole is value
                else f" ({short_repr(value)}: {kind_of(value)})")
    return f"{key} must be {expected or 'valid'}, got {got}{src}{meaning}"


MISSING = object()


def lookup_key(node, key: str):
    """The value at dotted ``key`` of nested dicts, or ``MISSING``."""
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return MISSING
        node = node[part]
    return node
