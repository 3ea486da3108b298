"""A run's operating points: one score threshold per safety class, chosen on the validation
split by an asymmetric cost (``tools/choose_operating_points.py``,
:mod:`riskmap.experiments.operating_points`), stored in ``<run>/operating_points.json`` and
used wherever the run's detections become costmaps (``tools/costmap.py --run``, Table 3,
Table 4, the demo's figures and drives).

Scores are detectron2's class scores (0..1); a detection of safety class ``c`` counts when
its score is at least ``thresholds[c]``; classes without a threshold use ``default``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

from riskmap.classes import SAFETY, load_class_table
from riskmap.engine.run_files import OPERATING_POINTS_FILE
from riskmap.utils.atomic import write_json

# Without operating points (or with --score-thresh) every class takes this threshold.
DEFAULT_SCORE = 0.5


class OperatingPointsError(ValueError):
    """An operating-points file that cannot be used; the message names it."""


@dataclass(frozen=True)
class OperatingPoints:
    """Score thresholds per safety class (``thresholds``), ``default`` for the others, and
    ``info``: how they were chosen (criterion, costs, split, counts), kept as written."""

    thresholds: dict[str, float]
    default: float = DEFAULT_SCORE
    info: dict = field(default_factory=dict)

    def threshold(self, safety: str | None) -> float:
        """The score a detection of safety class ``safety`` needs (None: ``default``)."""
        return self.thresholds.get(safety, self.default) if safety is not None else self.default

    @property
    def lowest(self) -> float:
        """The lowest threshold: the model's own test threshold must not drop more."""
        return min([self.default, *self.thresholds.values()])

    @classmethod
    def uniform(cls, score: float) -> OperatingPoints:
        """One threshold for every class (``--score-thresh``, or a run without a file)."""
        return cls({}, float(score))

    def as_dict(self) -> dict:
        return {**self.info, "thresholds": dict(self.thresholds), "default": self.default}

    def describe(self) -> str:
        parts = [f"{c} >= {t:g}" for c, t in self.thresholds.items()]
        return ", ".join(parts) if parts else f"score >= {self.default:g}"


def _check_score(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or not 0.0 <= value <= 1.0:
        raise OperatingPointsError(f"{where}: a score threshold must be a number in 0..1, got "
                                   f"{value!r}")
    return float(value)


def read_operating_points(run_dir: str | os.PathLike) -> OperatingPoints | None:
    """The run's operating points, or None when it has no ``operating_points.json``."""
    path = Path(run_dir) / OPERATING_POINTS_FILE
    if not path.is_file():
        if os.path.lexists(path):  # a folder, a dangling link: not "no operating points"
            raise OperatingPointsError(f"{path}: not a file; remove it and choose the "
                                       "operating points again (tools/choose_operating_points.py)")
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise OperatingPointsError(f"{path}: not readable JSON ({e}); choose them again "
                                   "(tools/choose_operating_points.py)") from None
    if not isinstance(data, dict) or not isinstance(data.get("thresholds"), dict):
        raise OperatingPointsError(f"{path}: expected an object with 'thresholds' (safety class "
                                   "-> score); choose them again")
    valid = load_class_table().grouping(SAFETY).classes
    thresholds = {}
    for name, value in data["thresholds"].items():
        if name not in valid:
            raise OperatingPointsError(f"{path}: thresholds.{name}: not a safety class of the "
                                       f"class table ({', '.join(valid)})")
        thresholds[name] = _check_score(value, f"{path}: thresholds.{name}")
    default = _check_score(data.get("default", DEFAULT_SCORE), f"{path}: default")
    info = {k: v for k, v in data.items() if k not in ("thresholds", "default")}
    return OperatingPoints(thresholds, default, info)


def write_operating_points(run_dir: str | os.PathLike, points: OperatingPoints) -> Path:
    """Write ``<run>/operating_points.json`` (temp file, then rename)."""
    path = Path(run_dir) / OPERATING_POINTS_FILE
    write_json(path, points.as_dict(), indent=1)
    return path


def run_operating_points(run_dir: str | os.PathLike, score_thresh: float | None = None
                         ) -> OperatingPoints:
    """What a consumer of the run uses: ``score_thresh`` for every class when given, else
    the run's stored operating points, else :data:`DEFAULT_SCORE`."""
    if score_thresh is not None:
        return OperatingPoints.uniform(_check_score(score_thresh, "--score-thresh"))
    return read_operating_points(run_dir) or OperatingPoints.uniform(DEFAULT_SCORE)
