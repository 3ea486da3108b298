"""The project's config keys (``cfg.RISKMAP``) and a start-up check of a whole config.

``add_riskmap_config(cfg)`` adds every key with its default; ``load_config`` merges a
config file and command-line overrides and turns detectron2's bare "Non-existent key"
and "Type mismatch" errors into a message that names the key, the file and the valid
choices. The merged config is then checked against the typed schema of
:mod:`riskmap.config_schema` (``ConfigKeys``: every RISKMAP key and the detectron2 keys the
project relies on; a run's ``config.yaml``: ``RunConfigKeys``): strict types, finite
numbers, ranges and upper limits, the first fault one ConfigError line naming the key, where
it was set and what it must be (docs/schemas.md).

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

import yaml
from detectron2.config import CfgNode as CN
from detectron2.config import get_cfg
from detectron2.config.compat import downgrade_config, guess_version, upgrade_config

import riskmap.modeling.backbone  # noqa: F401  (registers the CPU preset's backbone)
from riskmap.classes import REPO_ROOT, load_class_table
from riskmap.config_schema import (
    MISSING,
    ConfigKeys,
    RunConfigKeys,
    config_problem,
    expected_of,
    field_of,
    kind_of,
    lookup_key,
    plain_config,
    short_repr,
)
from riskmap.data.names import DatasetName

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


def check_config(cfg: CN, where: Callable[[str], str] | None = None,
                 model: type[ConfigKeys] = ConfigKeys) -> None:
    """Raise ConfigError if a value of ``cfg`` is wrong as ``model`` (:class:`ConfigKeys`:
    every RISKMAP key and the detectron2 keys the project relies on); ``where(key)``: where
    the key was set, for the message."""
    problem = config_problem(plain_config(cfg), model, where)
    if problem is not None:
        raise ConfigError(problem)


_MISMATCH = re.compile(r"Type mismatch .* for config key: ([\w.]+)\s*$", re.S)


def _mismatch_error(e: Exception, cfg: CN, given, source: str) -> ConfigError | None:
    """yacs' "Type mismatch" of a key as one line naming the key, what it must be and
    ``source``; ``given``: the value given there (``MISSING`` if unknown)."""
    m = _MISMATCH.search(str(e))
    if not m:
        return None
    key = m.group(1)
    default = lookup_key(cfg, key)
    if isinstance(default, CN) and isinstance(given, dict):
        return ConfigError(f"{key} is a mapping of keys, given {short_repr(given)} in {source} as "
                           f"one value: set its keys one by one ({key}.<KEY> VALUE)")
    expected, meaning = expected_of(field_of(RunConfigKeys, tuple(key.split(".")))[1])
    if isinstance(default, float) and type(given) is int:
        return ConfigError(f"{key} is a number with a decimal point, given {given} in {source}: "
                           f"write {given}.0 (yacs takes no whole number for a float key)")
    if not expected:
        plain = plain_config(default)
        expected = (f"{kind_of(plain)} as its default {short_repr(plain)}"
                    if default is not MISSING else "of its default's type")
    got = f", got {short_repr(given)} ({kind_of(given)})" if given is not MISSING else ""
    return ConfigError(f"{key} must be {expected}{got} in {source}{meaning}")


def _source_of(key: str, config_file: str | None, file_doc: dict, opt_keys: set) -> str:
    """Where ``key`` (or a mapping above it) was set: the overrides, the file, or ''."""
    parts = key.split(".")
    if {".".join(parts[:i]) for i in range(1, len(parts) + 1)} & opt_keys:
        return "the command-line overrides"
    for i in range(len(parts), 0, -1):
        if lookup_key(file_doc, ".".join(parts[:i])) is not MISSING:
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
                                  f"({short_repr(b[k])}); give {key} a value, not a mapping")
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
        err = _mismatch_error(e, cfg, lookup_key(doc, m.group(1)) if m else MISSING, source)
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
            given = dict(zip(opts[0::2], opts[1::2])).get(m.group(1), MISSING) if m else MISSING
            err = _mismatch_error(e, cfg, MISSING if given is MISSING else _literal(given),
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
