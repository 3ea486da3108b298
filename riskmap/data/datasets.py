"""detectron2 registration of every built dataset: ``<dataset>_<grouping>_<split>``.

A dataset is a folder ``$DETECTRON2_DATASETS/<dataset>/`` (default ``./datasets``) with
``annotations/<grouping>_<split>.json`` written by ``tools/build_coco.py``; image paths
in the json are relative to the image root its ``info.image_root`` names (relative to the json's
folder; older builds: the dataset folder), which the registration passes to detectron2's
``load_coco_json`` and records as ``image_root``. Metadata: ``thing_classes`` (table order),
``grouping``, ``safety_classes`` (0-based contiguous id -> safety class or None),
``evaluator_type="coco"``, ``json_file``, ``image_root``. An annotation file that cannot
be read is registered all the same; loading it raises AnnotationFileError naming it.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from detectron2.data import DatasetCatalog, MetadataCatalog
from detectron2.data.datasets import load_coco_json

from riskmap.classes import SAFETY, load_class_table
from riskmap.data.coco_builder import (
    AnnotationFileError,
    coco_image_root,
    read_annotation_file,
)
from riskmap.data.names import DatasetName, DatasetNameError

logger = logging.getLogger(__name__)

_REGISTERED: dict[str, dict] = {}


def datasets_root(root: str | os.PathLike | None = None) -> Path:
    """``root``, else ``$DETECTRON2_DATASETS``, else ``./datasets``."""
    return Path(root if root is not None else os.environ.get("DETECTRON2_DATASETS", "datasets"))


def discover(root: str | os.PathLike | None = None) -> dict[str, dict]:
    """name -> {dataset, grouping, split, json_file, image_root} of every built dataset."""
    found: dict[str, dict] = {}
    base = datasets_root(root)
    if not base.is_dir():
        return found
    for ann in sorted(base.glob("*/annotations/*.json")):
        try:
            name = DatasetName.of_annotation(ann)
        except DatasetNameError:
            continue  # not a split of a table grouping (e.g. the class-agnostic "object")
        try:
            root_dir, error = str(coco_image_root(ann)), None
        except AnnotationFileError as e:  # registered all the same: its readers name it
            root_dir, error = str(ann.resolve().parent.parent), str(e)
        found[name.name] = {
            "dataset": name.dataset,
            "grouping": name.grouping,
            "split": name.split,
            "json_file": str(ann.resolve()),
            "image_root": root_dir,
            "error": error,
        }
    return found


def load_dataset_dicts(json_file: str, image_root: str, name: str,
                       error: str | None = None) -> list[dict]:
    """detectron2's ``load_coco_json`` of a built dataset, its faults (a damaged file, a
    missing key) an AnnotationFileError naming the file (``error``: the one discover met)."""
    if error is not None:
        raise AnnotationFileError(error)
    try:
        return load_coco_json(json_file, image_root, name)
    except (OSError, ValueError, KeyError, TypeError, AttributeError, IndexError) as e:
        raise AnnotationFileError(f"annotation file {json_file}: cannot be loaded "
                                  f"({' '.join(str(e).split())[:200]}); rebuild the dataset "
                                  "(tools/build_coco.py)") from None


def check_annotations(names, root: str | os.PathLike | None = None) -> None:
    """AnnotationFileError naming the file unless every registered riskmap dataset of
    ``names`` has an annotation file that reads and holds every image it lists (checked
    before a long job: a parse of the file and a stat of each image)."""
    found = discover(root)
    for n in names:
        info = found.get(n)
        if info is None:
            continue
        if info["error"] is not None:
            raise AnnotationFileError(info["error"])
        doc = read_annotation_file(info["json_file"])
        root_dir = Path(info["image_root"])
        missing = [img["file_name"] for img in doc["images"]
                   if not (root_dir / img["file_name"]).is_file()]
        if missing:
            raise AnnotationFileError(
                f"annotation file {info['json_file']}: {len(missing)} of its "
                f"{len(doc['images'])} images are missing, e.g. {root_dir / missing[0]}; "
                "restore them or rebuild the dataset (tools/build_coco.py)")


def register_all(root: str | os.PathLike | None = None) -> list[str]:
    """Register every dataset found under ``root`` with detectron2; returns the names.

    Safe to call repeatedly (in every worker process too): names already registered for
    the same json file are kept.
    """
    table = load_class_table()
    names = []
    for name, info in discover(root).items():
        prev = _REGISTERED.get(name)
        if prev is not None and prev["json_file"] == info["json_file"]:
            names.append(name)
            continue
        if name in DatasetCatalog.list():
            DatasetCatalog.remove(name)
            MetadataCatalog.remove(name)
        grouping = table.grouping(info["grouping"])
        to_safety = table.to_safety(grouping.name) if SAFETY in table.names else {}
        DatasetCatalog.register(
            name,
            lambda j=info["json_file"], r=info["image_root"], n=name, e=info["error"]:
            load_dataset_dicts(j, r, n, e),
        )
        MetadataCatalog.get(name).set(
            thing_classes=list(grouping.classes),
            grouping=grouping.name,
            safety_classes=[to_safety.get(c) for c in grouping.classes],
            evaluator_type="coco",
            json_file=info["json_file"],
            image_root=info["image_root"],
            dataset=info["dataset"],
            split=info["split"],
        )
        _REGISTERED[name] = info
        names.append(name)
    return names


def registered_hint(root: str | os.PathLike | None = None) -> str:
    """What riskmap registered, and how to get more; appended to unknown-name errors."""
    ours = ", ".join(sorted(_REGISTERED)) or "(none)"
    return (
        f"riskmap datasets registered from {datasets_root(root)}: {ours}. Build one with "
        "tools/build_coco.py, or set DETECTRON2_DATASETS to the folder holding it."
    )


def check_registered(names, root: str | os.PathLike | None = None) -> None:
    """Raise detectron2's KeyError plus the hint if one of ``names`` is not registered."""
    register_all(root)
    known = set(DatasetCatalog.list())
    for n in names:
        if n in known:
            continue
        try:
            DatasetCatalog.get(n)  # raises detectron2's own error for the unknown name
        except KeyError as e:
            raise KeyError(f"{e.args[0] if e.args else e}\nHint: {registered_hint(root)}") from None


def get_dataset_dicts(name: str, root: str | os.PathLike | None = None) -> list[dict]:
    """``DatasetCatalog.get(name)`` after registration, with the hint on unknown names."""
    check_registered([name], root)
    return DatasetCatalog.get(name)


# Registering at import means every process that imports this module (detectron2's
# launch workers, submitit jobs) knows the datasets, not only the one that ran __main__.
register_all()
