"""Opening a finished run folder for reading: its config, its final weights, both checked.

Every reader of a run (the predictor and through it export, gallery, ``costmap --run``, the
operating points and Table 3; ``reevaluate``) opens it here. The run's ``config.yaml`` is
read with the safe YAML reader (:func:`riskmap.config.merge_config_file`: a Python tag is
refused, nothing runs) and checked against the typed schema of a run's config
(:class:`riskmap.config_schema.RunConfigKeys`: strict types, finite numbers, ranges; one line naming
the file and the key), then :func:`check_run` requires that the config's grouping
(``RISKMAP.GROUPING``), the class count the class table gives it, the config's own
``MODEL.ROI_HEADS.NUM_CLASSES`` and dataset names, the final weights' class head and the
grouping ``results.json`` names all agree. A run that disagrees is refused (RunFolderError
naming the run, the grouping and both counts), never relabelled: a ``config.yaml`` edited to
another grouping would otherwise name the model's outputs with another grouping's classes.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from detectron2.config import CfgNode, get_cfg

from riskmap.classes import ClassTableError, load_class_table
from riskmap.config import ConfigError, add_riskmap_config, check_config, merge_config_file
from riskmap.config_schema import RunConfigKeys
from riskmap.data.names import DatasetName, DatasetNameError
from riskmap.engine.run_files import CONFIG_FILE, RESULTS_FILE, final_weights

# The box classifier of detectron2's ROI heads: one row per class plus background.
CLS_SCORE_KEY = "roi_heads.box_predictor.cls_score.weight"


class RunFolderError(ConfigError):
    """A run folder that cannot be read as it is; the message names the file and the fix."""


def read_run_config(run_dir: str | os.PathLike) -> CfgNode:
    """The run's stored ``config.yaml`` over the defaults (safe YAML, no new keys), checked
    against :class:`riskmap.config_schema.RunConfigKeys` and :func:`check_run_config`, not against
    its weights; RunFolderError naming the file and the key if it is missing or refused."""
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise RunFolderError(f"{path} not found: {run_dir} is not a run folder of train_net.py")
    cfg = get_cfg()
    add_riskmap_config(cfg)
    cfg.set_new_allowed(False)
    source = f"config file {path}"
    try:
        merge_config_file(cfg, path, source)
        check_config(cfg, lambda key: source, RunConfigKeys)
    except RunFolderError:
        raise
    except ConfigError as e:
        msg = str(e)
        raise RunFolderError(msg if str(path) in msg else f"{path}: {msg}") from None
    check_run_config(run_dir, cfg)
    return cfg


def weights_num_classes(weights: str | os.PathLike) -> int | None:
    """Object classes of a checkpoint's box classifier (its rows minus background), or None
    for weights without one. Read tensors only (``weights_only``): a pickle runs nothing."""
    try:
        ckpt = torch.load(weights, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for a damaged or unsafe file
        raise RunFolderError(f"{weights}: unreadable as weights ({' '.join(str(e).split())[:300]}"
                             "); train the run again") from None
    state = ckpt.get("model", ckpt) if isinstance(ckpt, dict) else None
    w = state.get(CLS_SCORE_KEY) if isinstance(state, dict) else None
    return int(w.shape[0]) - 1 if isinstance(w, torch.Tensor) and w.ndim == 2 else None


def _refuse(run_dir: Path, grouping: str, n: int, what: str) -> RunFolderError:
    return RunFolderError(
        f"{run_dir}: inconsistent run, refused (a run is never relabelled): its {CONFIG_FILE} "
        f"names RISKMAP.GROUPING {grouping!r} ({n} classes in the class table) but {what}; "
        f"restore the grouping the run was trained on in {run_dir / CONFIG_FILE}, or train a "
        "run of this grouping")


def check_run_config(run_dir: str | os.PathLike, cfg: CfgNode) -> None:
    """RunFolderError unless the run's config agrees with the class table: its grouping is
    one of the table's, and the keys training derived from it (MODEL.ROI_HEADS.NUM_CLASSES,
    the grouping in DATASETS.TRAIN / TEST) are that grouping's."""
    run_dir = Path(run_dir)
    grouping = cfg.RISKMAP.GROUPING
    table = load_class_table()
    try:
        n = table.grouping(grouping).num_classes
    except ClassTableError:
        raise RunFolderError(f"{run_dir / CONFIG_FILE}: unknown RISKMAP.GROUPING {grouping!r}; "
                             f"valid: {', '.join(table.names)}; restore the grouping the run "
                             "was trained on") from None
    if cfg.MODEL.ROI_HEADS.NUM_CLASSES != n:
        raise _refuse(run_dir, grouping, n, "its MODEL.ROI_HEADS.NUM_CLASSES is "
                      f"{cfg.MODEL.ROI_HEADS.NUM_CLASSES}")
    for key in ("TRAIN", "TEST"):
        for name in cfg.DATASETS[key]:
            try:
                trained = DatasetName.parse(name).grouping
            except DatasetNameError:
                continue  # a dataset of another naming: nothing to compare
            if trained != grouping:
                raise _refuse(run_dir, grouping, n, f"its DATASETS.{key} {name} is of grouping "
                              f"{trained!r} ({table.grouping(trained).num_classes} classes)")


def check_run(run_dir: str | os.PathLike, cfg: CfgNode,
              weights: str | os.PathLike | None = None) -> None:
    """RunFolderError unless the run's config, class table, weights and results agree.

    ``cfg``: the stored config (:func:`read_run_config`); ``weights``: the checkpoint to
    check (default: the run's final weights, when there are any).
    """
    run_dir = Path(run_dir)
    check_run_config(run_dir, cfg)
    grouping = cfg.RISKMAP.GROUPING
    table = load_class_table()
    n = table.grouping(grouping).num_classes
    weights = final_weights(run_dir) if weights is None else weights
    if weights is not None:
        m = weights_num_classes(weights)
        if m is not None and m != n:
            raise _refuse(run_dir, grouping, n, f"its weights {weights} classify {m} classes")
    results = run_dir / RESULTS_FILE
    if results.is_file():
        try:
            doc = json.loads(results.read_text())
        except (OSError, ValueError):
            return  # an unreadable results.json is its readers' concern (they name it)
        named = doc.get("grouping") if isinstance(doc, dict) else None
        if isinstance(named, str) and named != grouping:
            count = (f"{table.grouping(named).num_classes} classes" if named in table.names
                     else "not in the class table")
            raise _refuse(run_dir, grouping, n, f"its {RESULTS_FILE} was evaluated as grouping "
                          f"{named!r} ({count})")


def open_run(run_dir: str | os.PathLike) -> tuple[CfgNode, Path]:
    """(stored config, final weights) of a finished run, checked by :func:`check_run`.

    RunFolderError if the folder holds no ``config.yaml``, no finished stage, or parts that
    disagree."""
    run_dir = Path(run_dir)
    cfg = read_run_config(run_dir)
    weights = final_weights(run_dir)
    if weights is None:
        raise RunFolderError(f"no heads/ or all/ model_final.pth in {run_dir}: the run has not "
                             "finished a stage; train it (train_net.py --resume) first")
    check_run(run_dir, cfg, weights)
    return cfg, weights
