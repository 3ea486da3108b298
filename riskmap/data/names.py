"""The registered dataset names ``<dataset>_<grouping>_<split>`` (e.g. ``industrial_safety_test``).

``<dataset>`` is the folder under ``$DETECTRON2_DATASETS``, ``<grouping>`` a grouping of the
class table (``riskmap.classes``) and ``<split>`` one of :data:`SPLITS`; the folder holds the
split as ``annotations/<grouping>_<split>.json``. Light on purpose (no detectron2, no builder):
``riskmap.config`` builds the names from these pieces too.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from riskmap.classes import load_class_table

SPLITS = ("train", "val", "test")


class DatasetNameError(ValueError):
    """A dataset name (or one of its parts) that is not ``<dataset>_<grouping>_<split>``."""


def _valid() -> str:
    return (f"valid groupings: {', '.join(load_class_table().names)}; "
            f"valid splits: {', '.join(SPLITS)}")


@dataclass(frozen=True)
class DatasetName:
    """One registered dataset: ``str()`` and ``.name`` give ``<dataset>_<grouping>_<split>``.

    The grouping must be one of the class table's, the split one of :data:`SPLITS`; the
    dataset part may hold underscores (parsing takes grouping and split from the end).
    """

    dataset: str
    grouping: str
    split: str

    def __post_init__(self):
        if (not self.dataset or self.grouping not in load_class_table().names
                or self.split not in SPLITS):
            raise DatasetNameError(
                f"bad dataset name parts (dataset {self.dataset!r}, grouping {self.grouping!r}, "
                f"split {self.split!r}); the dataset must not be empty; {_valid()}")

    @property
    def name(self) -> str:
        return f"{self.dataset}_{self.grouping}_{self.split}"

    def __str__(self) -> str:
        return self.name

    @classmethod
    def parse(cls, name: str) -> DatasetName:
        """``<dataset>_<grouping>_<split>`` -> its parts; DatasetNameError naming ``name``."""
        rest, _, split = name.rpartition("_")
        # Longest grouping first: one grouping's name may end with another's ("a_b" and "b").
        for grouping in sorted(load_class_table().names, key=len, reverse=True):
            dataset = rest.removesuffix(f"_{grouping}")
            if split in SPLITS and dataset != rest and dataset:
                return cls(dataset, grouping, split)
        raise DatasetNameError(
            f"bad dataset name {name!r}: expected <dataset>_<grouping>_<split>; {_valid()}")

    @classmethod
    def of_annotation(cls, json_file: str | Path) -> DatasetName:
        """The dataset of ``<dataset>/annotations/<grouping>_<split>.json``."""
        path = Path(json_file)
        grouping, _, split = path.stem.rpartition("_")
        try:
            return cls(path.parent.parent.name, grouping, split)
        except DatasetNameError:
            raise DatasetNameError(
                f"bad annotation file {path}: expected <dataset>/annotations/"
                f"<grouping>_<split>.json; {_valid()}") from None
