"""Bootstrap samples of each run's per-class AP50, from its ``inference/evaldata.npz``.

Statistics (see riskmap.engine.bootstrap): every value gets a 95% percentile bootstrap interval over
the test images from the run's ``inference/evaldata.npz`` (the per-image evaluation written at
evaluation time; the model is not run again). All runs share the same image resamples, so the
differences are paired.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from riskmap.engine.bootstrap import (
    EVAL_DATA_FILE,
    INFERENCE_DIR,
    ap50,
    read_eval_data,
    resample_counts,
)
from riskmap.engine.run_files import seed_run_name
from riskmap.experiments.tables.results import Bootstrap, SweepResults, _number


@dataclass
class _Samples:
    """Bootstrap samples of one evaluation of one run: class -> [resamples] AP50."""

    files: tuple[str, ...]  # the run's test images (sorted file names): what is resampled
    by_class: dict[str, np.ndarray]


class _Resampler:
    """Per-class AP50 samples of each run's primary seed, from its evaldata.npz (cached).

    The image resamples depend only on the sorted list of test images and the seed, so runs
    over the same test images get the same resamples (paired comparisons).
    """

    def __init__(self, sweep: SweepResults, settings: Bootstrap):
        self.sweep, self.settings = sweep, settings
        self._data: dict[str, dict | None] = {}
        self._samples: dict[tuple[str, str], _Samples | None] = {}
        self.used: set[str] = set()
        self.n_images: set[int] = set()

    def _eval_data(self, name: str) -> dict | None:
        if name in self._data:
            return self._data[name]
        self._data[name] = None
        seed = self.sweep.primary_seed(name)
        if seed is None:
            return None
        label = seed_run_name(name, seed)
        path = self.sweep.run_dirs[name][seed] / INFERENCE_DIR / EVAL_DATA_FILE
        if not path.is_file():
            self.sweep.notes.append(
                f"{label}: no {INFERENCE_DIR}/{EVAL_DATA_FILE}, so no intervals (evaluated "
                f"before they existed: python tools/reevaluate.py {path.parent.parent} --write)")
            return None
        try:
            evals = read_eval_data(path)
        except ValueError as e:
            self.sweep.notes.append(f"{label}: {e}; no intervals")
            return None
        doc = self.sweep.seeds[name][seed]
        expected = {"bbox": doc["bbox"]["per_class_AP50"],
                    "safety_bbox": ((doc.get("lookup_remapped") or {}).get("bbox") or {})
                    .get("per_class_AP50")}
        for key, values in expected.items():
            if key not in evals or not values:
                continue
            full = ap50(evals[key])[0]
            for k, cls in enumerate(evals[key].classes.tolist()):
                want = _number(values.get(cls))
                both_nan = math.isnan(want) and math.isnan(full[k])
                if not both_nan and not abs(full[k] - want) < 1e-6:
                    self.sweep.notes.append(
                        f"{label}: {path} does not match its results.json ({key} {cls}: "
                        f"{full[k]:.4f} vs {want:.4f}); no intervals (evaluate the run again)")
                    return None
        self._data[name] = evals
        return evals

    def get(self, name: str, key: str) -> _Samples | None:
        """Samples of evaluation ``key`` (bbox or safety_bbox) of run ``name``, or None."""
        if (name, key) in self._samples:
            return self._samples[(name, key)]
        evals = self._eval_data(name)
        data = None if evals is None else evals.get(key)
        out = None
        if data is not None and len(data.img_files):
            files = np.array(sorted(data.img_files.tolist()))
            counts = resample_counts(len(files), self.settings.resamples, self.settings.seed)
            values = ap50(data, counts[:, data.image_order(files)])
            out = _Samples(tuple(files.tolist()),
                           {c: values[:, k] for k, c in enumerate(data.classes.tolist())})
            self.used.add(name)
            self.n_images.add(len(files))
        self._samples[(name, key)] = out
        return out


def _stack(samples: _Samples | None, classes: list[str]) -> np.ndarray | None:
    if samples is None:
        return None
    return np.stack([samples.by_class.get(c, np.full(len(next(iter(samples.by_class.values()))),
                                                     np.nan)) for c in classes], axis=1)


def _diff(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
    return None if a is None or b is None else a - b
