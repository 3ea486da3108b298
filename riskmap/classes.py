"""The class groupings of the paper's Table 1, read from ``datasets/classes.csv``.

The CSV is the single source of truth. Each grouping is a pair of columns
``<grouping>_id,<grouping>``; row ``individual_id`` 0 is the background row and
every class named ``background`` in a grouping is "not an object of that dataset"
(it gets no annotation). A grouping is added by adding its two columns.

Ids: the CSV's ids are the paper's (0 = background, objects from 1). detectron2
uses 0-based contiguous ids, ``Grouping.classes[i]`` has paper id ``i + 1``.
"""

from __future__ import annotations

import csv
import functools
import os
from dataclasses import dataclass
from pathlib import Path

BACKGROUND = "background"
SAFETY = "safety"
INDIVIDUAL = "individual"
# The category of the procedural distractor objects (riskmap.render.distractors): an object of
# no class of the table, annotated only in the class-agnostic grouping OBJECT.
DISTRACTOR = "distractor"
# The class-agnostic grouping: every annotated object (classes and distractors) is one class.
OBJECT = "object"

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_TABLE = REPO_ROOT / "datasets" / "classes.csv"


class ClassTableError(ValueError):
    """The class table file is malformed or a name is not in it."""


@dataclass(frozen=True)
class Grouping:
    """One grouping of the individual classes.

    ``classes``: the grouping's object classes in id order (paper id = index + 1).
    ``of_individual``: individual class name -> this grouping's class name, or
    ``None`` where the individual class is background in this grouping.
    """

    name: str
    classes: tuple[str, ...]
    of_individual: dict[str, str | None]

    @property
    def num_classes(self) -> int:
        return len(self.classes)

    def contiguous_id(self, individual_class: str) -> int | None:
        """0-based detectron2 id of an individual class in this grouping, or None."""
        name = self.of_individual.get(individual_class)
        if individual_class not in self.of_individual:
            raise ClassTableError(
                f"unknown individual class {individual_class!r}; valid: "
                + ", ".join(self.of_individual)
            )
        return None if name is None else self.classes.index(name)

    def index(self, class_name: str) -> int:
        """0-based id of one of this grouping's class names."""
        try:
            return self.classes.index(class_name)
        except ValueError:
            raise ClassTableError(
                f"{class_name!r} is not a class of grouping {self.name!r}; valid: "
                + ", ".join(self.classes)
            ) from None


@dataclass(frozen=True)
class ClassTable:
    """All groupings of one table file; ``individual`` is the identity grouping."""

    path: Path
    groupings: dict[str, Grouping]

    @property
    def individual_classes(self) -> tuple[str, ...]:
        return self.groupings[INDIVIDUAL].classes

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.groupings)

    def grouping(self, name: str) -> Grouping:
        try:
            return self.groupings[name]
        except KeyError:
            raise ClassTableError(
                f"unknown grouping {name!r} (from {self.path}); valid groupings: "
                + ", ".join(self.groupings)
            ) from None

    def check_individual(self, name: str, where: str = "") -> None:
        """Raise a clear error if ``name`` is not an individual class of Table 1."""
        if name not in self.groupings[INDIVIDUAL].of_individual or name == BACKGROUND:
            at = f" in {where}" if where else ""
            raise ClassTableError(
                f"unknown category {name!r}{at}; valid categories (Table 1, {self.path.name}): "
                + ", ".join(self.individual_classes)
            )

    def mapping(self, source: str, target: str) -> dict[str, str | None]:
        """Class of ``source`` grouping -> class of ``target`` grouping (None: background).

        Raises if a source class would map to two target classes.
        """
        src, dst = self.grouping(source), self.grouping(target)
        out: dict[str, str | None] = {}
        for ind, s in src.of_individual.items():
            if s is None:
                continue
            t = dst.of_individual[ind]
            if s in out and out[s] != t:
                raise ClassTableError(
                    f"{self.path}: class {s!r} of grouping {source!r} maps to both "
                    f"{out[s]!r} and {t!r} of grouping {target!r}"
                )
            out[s] = t
        return out

    def to_safety(self, grouping: str) -> dict[str, str | None]:
        """Class of ``grouping`` -> safety class (None: background in the safety grouping)."""
        return self.mapping(grouping, SAFETY)

    def safety_members(self, grouping: str) -> dict[str, list[str]]:
        """Safety class -> the classes of ``grouping`` that belong to it (in id order)."""
        to_s = self.to_safety(grouping)
        members: dict[str, list[str]] = {s: [] for s in self.grouping(SAFETY).classes}
        for cls in self.grouping(grouping).classes:
            s = to_s[cls]
            if s is not None:
                members[s].append(cls)
        return members


def _parse(path: Path) -> ClassTable:
    if not path.is_file():
        raise ClassTableError(
            f"class table {path} not found; set RISKMAP_CLASS_TABLE or restore it"
        )
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ClassTableError(f"class table {path} has no rows")
    cols = list(rows[0])
    names = [c for c in cols if not c.endswith("_id")]
    for n in names:
        if f"{n}_id" not in cols:
            raise ClassTableError(f"{path}: column {n!r} has no {n}_id column beside it")
    if INDIVIDUAL not in names:
        raise ClassTableError(f"{path}: needs the columns individual_id,individual")
    individual = [r[INDIVIDUAL].strip() for r in rows]
    groupings: dict[str, Grouping] = {}
    for n in names:
        by_id: dict[int, str] = {}
        of_ind: dict[str, str | None] = {}
        for r, ind in zip(rows, individual):
            try:
                gid = int(r[f"{n}_id"])
            except (TypeError, ValueError):
                raise ClassTableError(
                    f"{path}: row {ind!r} has a non-integer {n}_id {r[f'{n}_id']!r}"
                ) from None
            cname = r[n].strip()
            if by_id.setdefault(gid, cname) != cname:
                raise ClassTableError(
                    f"{path}: {n}_id {gid} names both {by_id[gid]!r} and {cname!r}"
                )
            if (gid == 0) != (cname == BACKGROUND):
                raise ClassTableError(
                    f"{path}: in grouping {n!r}, id 0 must be and only be {BACKGROUND!r} "
                    f"(row {ind!r})"
                )
            of_ind[ind] = None if gid == 0 else cname
        ids = sorted(i for i in by_id if i != 0)
        if ids != list(range(1, len(ids) + 1)):
            raise ClassTableError(
                f"{path}: grouping {n!r} ids must be 1..N without gaps, got {ids}"
            )
        of_ind.pop(BACKGROUND, None)
        groupings[n] = Grouping(n, tuple(by_id[i] for i in ids), of_ind)
    return ClassTable(path, groupings)


@functools.cache
def _load(path: str) -> ClassTable:
    return _parse(Path(path))


def load_class_table(path: str | os.PathLike | None = None) -> ClassTable:
    """The class table at ``path``, ``$RISKMAP_CLASS_TABLE`` or ``datasets/classes.csv``."""
    if path is None:
        path = os.environ.get("RISKMAP_CLASS_TABLE", DEFAULT_TABLE)
    return _load(str(Path(path).resolve()))
