"""Bootstrap re-accumulation of pycocotools' per-image evaluation, against real COCOeval runs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from tiny_runs import coco_doc, write_coco

from riskmap.engine.bootstrap import (
    LayoutError,
    PerImageEval,
    ap50,
    interval,
    read_eval_data,
    resample_counts,
    write_eval_data,
)
from riskmap.engine.evaluation import per_class_ap50, run_cocoeval

CLASSES = ["human", "rack", "door", "shelf"]


def _random_case(rng, n_images=8, round_scores=True):
    """Ground truth and jittered, partly wrong COCO results over ``n_images`` 60x40 images."""
    objects = []
    for img in range(1, n_images + 1):
        for _ in range(rng.integers(1, 5)):
            x0, y0 = int(rng.integers(0, 40)), int(rng.integers(0, 25))
            objects.append((img, CLASSES[rng.integers(0, len(CLASSES))],
                            (x0, y0, x0 + int(rng.integers(5, 20)), y0 + int(rng.integers(5, 15)))))
    doc = coco_doc("individual", objects, n_images=n_images)
    cat_of = {c["name"]: c["id"] for c in doc["categories"]}
    results = []
    for a in doc["annotations"]:
        for _ in range(rng.integers(0, 3)):
            x, y, w, h = a["bbox"]
            cat = a["category_id"] if rng.random() < 0.8 else cat_of[CLASSES[rng.integers(0, 4)]]
            score = float(rng.random())
            results.append({"image_id": a["image_id"], "category_id": cat, "score":
                            round(score, 1) if round_scores else score,
                            "bbox": [x + float(rng.normal(0, 2)), y + float(rng.normal(0, 2)),
                                     w, h]})
    return doc, results


def test_full_set_equals_cocoeval_exactly(tmp_path):
    """Ties across images, an ignored (crowd) object and >100 detections in one image."""
    rng = np.random.default_rng(5)
    doc, results = _random_case(rng)
    doc["annotations"][0]["iscrowd"] = 1  # ignored ground truth: its matches count neither way
    human = next(c["id"] for c in doc["categories"] if c["name"] == "human")
    results += [{"image_id": 2, "category_id": human, "score": float(rng.random()),
                 "bbox": [float(rng.uniform(0, 50)), float(rng.uniform(0, 30)), 8, 8]}
                for _ in range(105)]  # only the 100 best of this image count
    gt, _ = write_coco(doc, tmp_path, "gt")
    ev = run_cocoeval(gt, results, "bbox")
    data = PerImageEval.from_cocoeval(ev)
    ours = ap50(data)[0]
    ref = per_class_ap50(ev)
    checked = 0
    for k, cls in enumerate(data.classes):
        if math.isnan(ref[cls]):
            assert math.isnan(ours[k]), cls
        else:
            assert ours[k] == ref[cls], cls  # bit for bit
            checked += 1
    assert checked >= 3
    assert 0 < ref["human"] < 100 and 0 < ref["rack"] < 100


def _copied(doc, results, counts):
    """The test set holding image i counts[i] times (copies adjacent, ids in that order)."""
    images, anns, res = [], [], []
    new_ids: dict[int, list[int]] = {}
    for i, im in enumerate(sorted(doc["images"], key=lambda m: m["id"])):
        for c in range(int(counts[i])):
            nid = len(images) + 1
            new_ids.setdefault(im["id"], []).append(nid)
            images.append(dict(im, id=nid, file_name=f"{im['file_name']}#{c}"))
    for a in doc["annotations"]:
        for nid in new_ids.get(a["image_id"], []):
            anns.append(dict(a, id=len(anns) + 1, image_id=nid))
    for r in results:
        for nid in new_ids.get(r["image_id"], []):
            res.append(dict(r, image_id=nid))
    return {"images": images, "annotations": anns, "categories": doc["categories"]}, res


def test_resampled_values_equal_cocoeval_on_copied_images(tmp_path):
    rng = np.random.default_rng(11)
    doc, results = _random_case(rng, round_scores=False)
    gt, _ = write_coco(doc, tmp_path, "gt")
    data = PerImageEval.from_cocoeval(run_cocoeval(gt, results, "bbox"))
    counts = resample_counts(len(data.img_files), 4, seed=2)
    ours = ap50(data, counts)
    for row, w in enumerate(counts):
        assert w.sum() == len(w) and (w != 1).any()
        copied, copied_results = _copied(doc, results, w)
        cgt, _ = write_coco(copied, tmp_path, f"copied{row}")
        ref = per_class_ap50(run_cocoeval(cgt, copied_results, "bbox"))
        for k, cls in enumerate(data.classes):
            if math.isnan(ref[cls]):
                assert math.isnan(ours[row, k]), (row, cls)
            else:
                assert ours[row, k] == pytest.approx(ref[cls], abs=1e-9), (row, cls)


def test_two_image_case_by_hand(tmp_path):
    # Image 1: its human found (score 0.9). Image 2: its human missed, a false alarm (0.8).
    doc = coco_doc("individual", [(1, "human", (2, 2, 20, 30)), (2, "human", (10, 5, 30, 35))])
    human = next(c["id"] for c in doc["categories"] if c["name"] == "human")
    results = [{"image_id": 1, "category_id": human, "bbox": [2, 2, 18, 28], "score": 0.9},
               {"image_id": 2, "category_id": human, "bbox": [40, 5, 15, 20], "score": 0.8}]
    gt, _ = write_coco(doc, tmp_path, "gt")
    data = PerImageEval.from_cocoeval(run_cocoeval(gt, results, "bbox"))
    k = list(data.classes).index("human")
    weights = np.array([[1, 1], [2, 0], [0, 2], [3, 1]])
    got = ap50(data, weights)[:, k]
    # {1, 2}: TP then FP, recall 1/2 at precision 1: 51 of 101 thresholds. {1, 1}: two TPs.
    # {2, 2}: two false alarms. {1, 1, 1, 2}: recall 3/4 at precision 1: 76 thresholds.
    assert got.tolist() == pytest.approx([100 * 51 / 101, 100.0, 0.0, 100 * 76 / 101])
    counts = resample_counts(2, 200, seed=0)
    samples = ap50(data, counts)[:, k]
    expected = {(1, 1): 100 * 51 / 101, (2, 0): 100.0, (0, 2): 0.0}
    for w, s in zip(counts, samples):
        assert s == pytest.approx(expected[tuple(w)])
    assert {tuple(w) for w in counts} == set(expected)  # all three resamples drawn


def test_identical_images_give_a_zero_width_interval(tmp_path):
    objects = [(i, "human", (5, 5, 25, 35)) for i in range(1, 7)]
    doc = coco_doc("individual", objects, n_images=6)
    human = next(c["id"] for c in doc["categories"] if c["name"] == "human")
    results = []
    for i in range(1, 7):  # in every image a false alarm ranked above the right box
        results += [{"image_id": i, "category_id": human, "bbox": [5, 5, 20, 30], "score": 0.7},
                    {"image_id": i, "category_id": human, "bbox": [40, 5, 15, 20], "score": 0.9}]
    gt, _ = write_coco(doc, tmp_path, "gt")
    ev = run_cocoeval(gt, results, "bbox")
    data = PerImageEval.from_cocoeval(ev)
    k = list(data.classes).index("human")
    point = per_class_ap50(ev)["human"]
    assert 0 < point < 100
    samples = ap50(data, resample_counts(6, 500, seed=1))[:, k]
    assert np.all(samples == samples[0]) and samples[0] == pytest.approx(point)
    lo, hi = interval(samples)
    assert lo == hi == pytest.approx(point)

    # The same test set with one image different: the interval opens.
    results[0]["bbox"] = [40, 20, 5, 5]
    data = PerImageEval.from_cocoeval(run_cocoeval(gt, results, "bbox"))
    lo, hi = interval(ap50(data, resample_counts(6, 500, seed=1))[:, k])
    assert lo < hi


def test_fixed_seed_reproduces_the_interval(tmp_path):
    rng = np.random.default_rng(3)
    doc, results = _random_case(rng, n_images=10)
    gt, _ = write_coco(doc, tmp_path, "gt")
    data = PerImageEval.from_cocoeval(run_cocoeval(gt, results, "bbox"))
    k = list(data.classes).index("rack")
    runs = [interval(ap50(data, resample_counts(10, 300, seed))[:, k]) for seed in (4, 4, 5)]
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]
    counts = resample_counts(10, 300, 4)
    assert counts.shape == (300, 10) and (counts.sum(axis=1) == 10).all()
    assert np.array_equal(counts, resample_counts(10, 300, 4))


def test_eval_data_file_round_trip_and_bad_file(tmp_path):
    rng = np.random.default_rng(8)
    doc, results = _random_case(rng)
    gt, _ = write_coco(doc, tmp_path, "gt")
    data = PerImageEval.from_cocoeval(run_cocoeval(gt, results, "bbox"))
    path = write_eval_data(tmp_path / "inference" / "evaldata.npz", {"bbox": data})
    back = read_eval_data(path)
    assert set(back) == {"bbox"}
    np.testing.assert_array_equal(ap50(back["bbox"]), ap50(data))
    assert back["bbox"].img_files.tolist() == data.img_files.tolist()
    assert not list(path.parent.glob(".*tmp*"))
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="bad.npz"):
        read_eval_data(bad)


def test_other_cocoeval_layouts_raise(tmp_path):
    rng = np.random.default_rng(1)
    doc, results = _random_case(rng)
    gt, _ = write_coco(doc, tmp_path, "gt")
    ev = run_cocoeval(gt, results, "bbox")
    per_class_ap50(ev)  # the default layout passes
    for change, match in (
        (lambda p: setattr(p, "iouThrs", np.array([0.75, 0.5])), "iouThrs"),
        (lambda p: setattr(p, "maxDets", [1, 10, 300]), "maxDets"),
        (lambda p: (setattr(p, "areaRngLbl", ["small", "all"]),
                    setattr(p, "areaRng", [p.areaRng[1], p.areaRng[0]])), "area"),
    ):
        ev = run_cocoeval(gt, results, "bbox")
        change(ev.params)
        with pytest.raises(LayoutError, match=match):
            per_class_ap50(ev)
        with pytest.raises(LayoutError, match=match):
            PerImageEval.from_cocoeval(ev)
