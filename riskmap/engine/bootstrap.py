"""Bootstrap confidence intervals of per-class AP50 over test images, without the model.

pycocotools' ``COCOeval.evaluate()`` matches detections to ground truth image by image
(``evalImgs``); ``accumulate()`` then pools the images into precision/recall curves. A
resample of the test images therefore needs only a new accumulation: ``PerImageEval`` keeps
what the AP50 accumulation reads from ``evalImgs`` (IoU 0.5, area "all", the last maxDets),
and :func:`ap50` accumulates it for many image resamples at once in numpy.

A resample holds an image ``w`` times; it is evaluated as a test set holding ``w`` copies of
that image (weights multiply the image's detections and ground truth). With weight 1 for every
image, :func:`ap50` gives exactly pycocotools' per-class AP50 (the same precision values, bit
for bit). One tie rule differs from a physically copied test set: copies of one detection
follow each other in the ranking, where pycocotools would rank all detections of the first
copy before those of the second; this matters only for two detections of one class in one
image with exactly the same score, one right and one wrong.

Values are percent (0-100); NaN where a resample holds no ground truth of the class.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from riskmap.utils.atomic import atomic_path

# The evaluator's folder inside a run folder (detectron2's instances_predictions.pth and
# coco_instances_results.json) and our per-image evaluation file there.
INFERENCE_DIR = "inference"
EVAL_DATA_FILE = "evaldata.npz"
FORMAT = 1
# Bound on the elements of one [resamples, detections] block (memory ~ 8 bytes each).
_BLOCK = 4_000_000
# The most image resamples of one interval: ten times the default 1000. The [resamples,
# images] counts take 8 bytes each (1.2 GB for 1500 test images at this bound), and more
# resamples move a 95 % interval's ends by less than its figures show.
MAX_RESAMPLES = 10_000


def resampling_problem(resamples: int, seed: int, options=("--bootstrap", "--bootstrap-seed")
                       ) -> str | None:
    """What is wrong with a bootstrap's ``resamples`` (0 .. MAX_RESAMPLES; 0: no intervals)
    and numpy ``seed`` (>= 0), naming ``options``, or None."""
    if not 0 <= resamples <= MAX_RESAMPLES:
        return (f"{options[0]} {resamples}: must be 0 (no intervals) .. {MAX_RESAMPLES} "
                "resamples (the default 1000 is the paper's)")
    if seed < 0:
        return f"{options[1]} {seed}: a numpy seed must be >= 0"
    return None


class LayoutError(ValueError):
    """COCOeval's parameters are not the layout the per-class AP50 is read from."""


def check_layout(params) -> None:
    """Raise LayoutError unless IoU index 0 is 0.5, maxDets[-1] is 100 and area 0 is "all".

    Per-class AP50 reads ``precision[0, :, k, 0, -1]`` (and ``evalImgs`` at the same
    indices); with other params it would silently be another metric.
    """
    iou = np.asarray(params.iouThrs, dtype=float)
    if iou.size == 0 or not np.isclose(iou[0], 0.5):
        raise LayoutError(f"COCOeval params.iouThrs[0] must be 0.5 for AP50, got "
                          f"{iou.tolist()}; keep pycocotools' default IoU thresholds")
    if not len(params.maxDets) or params.maxDets[-1] != 100:
        raise LayoutError(f"COCOeval params.maxDets[-1] must be 100, got {list(params.maxDets)}"
                          "; keep the default maxDets [1, 10, 100]")
    labels = list(getattr(params, "areaRngLbl", []))
    if not labels or labels[0] != "all" or list(params.areaRng[0]) != [0, 1e5 ** 2]:
        raise LayoutError(f"COCOeval area range 0 must be 'all' [0, 1e10], got labels {labels} "
                          f"and ranges {[list(a) for a in params.areaRng]}")


@dataclass
class PerImageEval:
    """The AP50 inputs of one evaluation (one task against one ground truth), per image.

    Images are in COCOeval's ``params.imgIds`` order, detections in the order pycocotools
    concatenates them (class, then image, then the image's score order), at most maxDets[-1]
    per image and class. ``tp``/``fp``: matched / unmatched at IoU 0.5 and not ignored (a
    detection matched to an ignored ground truth is neither).
    """

    img_files: np.ndarray  # [I] str: file_name of each image
    classes: np.ndarray  # [K] str: category names in params.catIds order
    npig: np.ndarray  # [K, I] int: ground truth that is not ignored, per class and image
    det_img: np.ndarray  # [N] int: image index of each detection
    det_cls: np.ndarray  # [N] int: class index
    det_score: np.ndarray  # [N] float64
    det_tp: np.ndarray  # [N] bool
    det_fp: np.ndarray  # [N] bool
    rec_thrs: np.ndarray  # [R] float64: COCOeval's recall thresholds

    @classmethod
    def from_cocoeval(cls, ev) -> PerImageEval:
        """From a COCOeval after ``evaluate()`` (its evalImgs at area "all", IoU 0.5)."""
        p = ev.params
        check_layout(p)
        img_ids, cat_ids = list(p.imgIds), list(p.catIds)
        n_img, n_area, max_det = len(img_ids), len(p.areaRng), p.maxDets[-1]
        npig = np.zeros((len(cat_ids), n_img), np.int64)
        parts = {"img": [], "cls": [], "score": [], "tp": [], "fp": []}
        for k in range(len(cat_ids)):
            for i in range(n_img):
                e = ev.evalImgs[k * n_area * n_img + i]  # area index 0 ("all")
                if e is None:
                    continue
                npig[k, i] = np.count_nonzero(np.asarray(e["gtIgnore"]) == 0)
                scores = np.asarray(e["dtScores"][:max_det], dtype=np.float64)
                matched = np.asarray(e["dtMatches"])[0, :max_det] > 0
                ignored = np.asarray(e["dtIgnore"])[0, :max_det] > 0
                parts["img"].append(np.full(scores.size, i))
                parts["cls"].append(np.full(scores.size, k))
                parts["score"].append(scores)
                parts["tp"].append(matched & ~ignored)
                parts["fp"].append(~matched & ~ignored)
        cat = lambda key, dtype: (np.concatenate(parts[key]).astype(dtype) if parts[key]
                                  else np.zeros(0, dtype))
        return cls(
            img_files=np.array([ev.cocoGt.imgs[i]["file_name"] for i in img_ids], dtype=str),
            classes=np.array([ev.cocoGt.cats[c]["name"] for c in cat_ids], dtype=str),
            npig=npig, det_img=cat("img", np.int64), det_cls=cat("cls", np.int64),
            det_score=cat("score", np.float64), det_tp=cat("tp", bool), det_fp=cat("fp", bool),
            rec_thrs=np.asarray(p.recThrs, dtype=np.float64),
        )

    def image_order(self, files: np.ndarray | list[str]) -> np.ndarray:
        """Index into ``files`` of each of this evaluation's images (KeyError if absent)."""
        pos = {f: j for j, f in enumerate(files)}
        missing = [f for f in self.img_files if f not in pos]
        if missing:
            raise KeyError(f"{len(missing)} images (e.g. {missing[0]}) not in the image list")
        return np.array([pos[f] for f in self.img_files], dtype=np.int64)


def ap50(data: PerImageEval, weights: np.ndarray | None = None) -> np.ndarray:
    """Per-class AP50 [%] for each row of ``weights`` ([B, I] image counts): [B, K].

    ``weights`` None: every image once (the full test set, equal to pycocotools). NaN where
    a row holds no ground truth of the class (pycocotools' -1 precision).
    """
    n_img = len(data.img_files)
    w = np.ones((1, n_img)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != n_img:
        raise ValueError(f"weights must be [resamples, {n_img} images], got {w.shape}")
    n_rows, n_rec = w.shape[0], len(data.rec_thrs)
    out = np.full((n_rows, len(data.classes)), np.nan)
    for k in range(len(data.classes)):
        npig = w @ data.npig[k].astype(np.float64)  # [B]
        has_gt = npig > 0
        if not has_gt.any():
            continue
        sel = np.flatnonzero(data.det_cls == k)
        # pycocotools: one stable sort by descending score of the concatenated images.
        sel = sel[np.argsort(-data.det_score[sel], kind="mergesort")]
        n = sel.size
        if n == 0:
            out[has_gt, k] = 0.0
            continue
        img, tp_det, fp_det = data.det_img[sel], data.det_tp[sel], data.det_fp[sel]
        step = max(1, _BLOCK // n)
        for r0 in range(0, n_rows, step):
            rows = slice(r0, min(n_rows, r0 + step))
            wd = w[rows][:, img]  # [b, n]: the weight of each detection's image
            tp = np.cumsum(wd * tp_det, axis=1)
            fp = np.cumsum(wd * fp_det, axis=1)
            with np.errstate(divide="ignore", invalid="ignore"):
                rc = tp / npig[rows, None]
            pr = tp / (fp + tp + np.spacing(1))
            # Interpolated precision: the maximum at this or any later (higher-recall) point.
            pr = np.flip(np.maximum.accumulate(np.flip(pr, axis=1), axis=1), axis=1)
            # pycocotools takes pr at the first point with recall >= threshold t, i.e. the
            # first j with c_j > t, where c_j counts the thresholds <= rc_j; that index is the
            # number of points with c_j <= t (c is non-decreasing along a row).
            c = np.searchsorted(data.rec_thrs, np.nan_to_num(rc, nan=-1.0), side="right")
            b = c.shape[0]
            counts = np.bincount((c + (n_rec + 1) * np.arange(b)[:, None]).ravel(),
                                 minlength=b * (n_rec + 1)).reshape(b, n_rec + 1)
            first = np.cumsum(counts, axis=1)[:, :n_rec]  # [b, R]
            q = np.take_along_axis(pr, np.minimum(first, n - 1), axis=1)
            q[first >= n] = 0.0
            out[rows, k] = np.where(has_gt[rows], q.mean(axis=1) * 100, np.nan)
    return out


def resample_counts(n_images: int, n_resamples: int, seed: int) -> np.ndarray:
    """[n_resamples, n_images] counts: images drawn with replacement (numpy PCG64, ``seed``)."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n_images, size=(n_resamples, n_images))
    flat = (idx + n_images * np.arange(n_resamples)[:, None]).ravel()
    return np.bincount(flat, minlength=n_resamples * n_images).reshape(n_resamples, n_images)


def interval(samples: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Percentile interval of bootstrap ``samples`` (NaN samples left out; NaN if none left)."""
    s = np.asarray(samples, dtype=np.float64)
    s = s[~np.isnan(s)]
    if s.size == 0:
        return float("nan"), float("nan")
    a = (1 - level) / 2 * 100
    lo, hi = np.percentile(s, [a, 100 - a])
    return float(lo), float(hi)


def nanmean_rows(values: np.ndarray) -> np.ndarray:
    """Mean over the last axis leaving NaN out; NaN where a row has no value (no warning)."""
    v = np.asarray(values, dtype=np.float64)
    ok = ~np.isnan(v)
    n = ok.sum(axis=-1)
    total = np.where(ok, v, 0.0).sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, total / np.maximum(n, 1), np.nan)


# -- the file ------------------------------------------------------------------------------------
def write_eval_data(path: str | os.PathLike, evals: dict[str, PerImageEval]) -> Path:
    """Write ``{evaluation key: PerImageEval}`` (e.g. bbox, safety_bbox) as one npz, atomically."""
    arrays = {"format": np.array(FORMAT), "keys": np.array(sorted(evals), dtype=str)}
    for key, data in evals.items():
        for f in fields(PerImageEval):
            arrays[f"{key}.{f.name}"] = getattr(data, f.name)
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return path


def read_eval_data(path: str | os.PathLike) -> dict[str, PerImageEval]:
    """The evaluations of an npz written by :func:`write_eval_data`.

    Raises ValueError naming the file when it is unreadable or of another format.
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            if "format" not in z or int(z["format"]) != FORMAT:
                raise ValueError(f"{path}: not an evaluation data file of format {FORMAT}")
            return {key: PerImageEval(**{f.name: z[f"{key}.{f.name}"]
                                         for f in fields(PerImageEval)})
                    for key in z["keys"].tolist()}
    except (OSError, KeyError, EOFError, TypeError, zipfile.BadZipFile) as e:
        # TypeError: a plain .npy array under the npz's name (no archive to open)
        raise ValueError(f"{path}: unreadable evaluation data ({e})") from e
    except ValueError as e:
        if str(path) in str(e):
            raise
        raise ValueError(f"{path}: unreadable evaluation data ({e})") from e
