"""How a trained run does on real photos of people: the transfer check of the synthetic-only
CPU-scale models.

The photos are the real ones that ship inside scikit-image (no download): ``astronaut`` (a
portrait of Eileen Collins) and ``camera`` (the cameraman), one person each. Per run and photo:
the detections the run keeps at its operating points (:meth:`RunPredictor.for_costmap`), and
the best score any detection of the ``human`` safety class reaches at all (a predictor at a
score threshold of 0.05), which says how far the model is from seeing the person. Two photos
say nothing statistical: they show whether the model sees a person in a real photo at all.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import skimage.data

from riskmap.engine.predictor import RunPredictor

PHOTOS = ("astronaut", "camera")  # scikit-image's real photos of one person each
LOW_SCORE = 0.05  # the predictor that finds every candidate


@dataclass(frozen=True)
class PhotoResult:
    """One run on one photo: the safety classes and scores it keeps at its operating points,
    whether a person is among them, and the best human score at any threshold (0 if none)."""

    run: str
    photo: str
    kept: tuple[tuple[str, float], ...]
    person_found: bool
    best_human_score: float


def photo_bgr(name: str) -> np.ndarray:
    """A scikit-image photo as a BGR uint8 image (grey photos repeated to 3 channels)."""
    img = getattr(skimage.data, name)()
    if img.ndim == 2:
        img = np.stack([img] * 3, axis=-1)
    return np.ascontiguousarray(img[..., :3][..., ::-1])


def score_photos(run_dir: str | os.PathLike, photos=PHOTOS) -> list[PhotoResult]:
    """Every photo of ``photos`` through the run at its operating points and at
    :data:`LOW_SCORE` (see the module docstring)."""
    run_dir = Path(run_dir)
    kept_by = RunPredictor.for_costmap(run_dir)
    low = RunPredictor(run_dir, score_thresh=LOW_SCORE)
    out = []
    for name in photos:
        img = photo_bgr(name)
        kept = tuple((p["safety"], round(float(p["score"]), 3))
                     for p in kept_by.predict_safety(img) if p["safety"] is not None)
        humans = [float(p["score"]) for p in low.predict_safety(img) if p["safety"] == "human"]
        out.append(PhotoResult(run_dir.name, name, kept, any(c == "human" for c, _ in kept),
                               round(max(humans, default=0.0), 3)))
    return out


def describe(results: list[PhotoResult]) -> str:
    """One line per run and photo, for the terminal."""
    lines = []
    for r in results:
        kept = ", ".join(f"{c} {s:.2f}" for c, s in r.kept) or "nothing"
        lines.append(f"{r.run} on {r.photo}: person {'FOUND' if r.person_found else 'missed'}; "
                     f"kept {kept}; best human score {r.best_human_score:.2f}")
    return "\n".join(lines)


def as_records(results: list[PhotoResult]) -> list[dict]:
    return [asdict(r) for r in results]
