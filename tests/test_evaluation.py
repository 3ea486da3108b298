"""Per-class AP50, lookup (a) against the paper's Table 2, lookup (b) and results.json."""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pycocotools.mask as mask_util
import pytest
import torch
from detectron2.data import DatasetCatalog, MetadataCatalog
from inprocess import REPO, load_tool
from pycocotools.cocoeval import COCOeval
from tiny_runs import coco_doc, write_coco

from riskmap.classes import load_class_table
from riskmap.config import load_config
from riskmap.data.coco_builder import build_coco
from riskmap.data.synthetic import write_raw_dataset
from riskmap.engine.bootstrap import ap50, read_eval_data
from riskmap.engine.evaluation import (
    RiskmapEvaluator,
    build_results,
    class_nms,
    lookup_mean,
    per_class_ap50,
    remap_to_safety,
    run_cocoeval,
    write_results,
)

# The paper's Table 2 (bbox AP50 per class, percent): plain and augmented columns.
TABLE2_INDIVIDUAL = {
    "carton": (81.76, 75.91), "door": (73.63, 52.36), "door frame": (51.43, 21.50),
    "door handle": (53.82, 48.85), "drill": (68.72, 62.60), "europallet": (79.52, 73.71),
    "hammer": (43.70, 34.69), "human": (82.84, 78.83), "laptop": (66.52, 57.13),
    "lift truck": (87.78, 76.81), "office chair": (80.65, 69.67), "rack": (49.89, 36.67),
    "scooter": (40.16, 25.64), "shelf": (61.76, 50.16), "trolley": (70.95, 58.63),
    "trolley long": (81.63, 69.67),
}
TABLE2_TYPE = {
    "door": (82.80, 75.28), "human": (81.68, 71.13), "lift truck": (83.17, 77.07),
    "office chair": (83.67, 72.98), "scooter": (87.92, 76.70), "shelves": (59.14, 48.16),
    "trolleys": (76.20, 62.57), "tools": (61.12, 54.75), "transports": (37.33, 25.72),
}
# Its "safety class by lookup" rows: (plain, augmented).
TABLE2_LOOKUP = {
    "individual": {"dynamic": (73.92, 62.35), "human": (82.84, 78.83), "static": (66.06, 53.78)},
    "type": {"dynamic": (74.98, 65.55), "human": (81.68, 71.13), "static": (67.67, 55.37)},
}


@pytest.mark.parametrize("grouping,table", [("individual", TABLE2_INDIVIDUAL),
                                            ("type", TABLE2_TYPE)])
@pytest.mark.parametrize("column", [0, 1], ids=["plain", "augm"])
def test_lookup_mean_reproduces_table2(grouping, table, column):
    per_class = {c: v[column] for c, v in table.items()}
    got = lookup_mean(per_class, grouping)
    assert set(got) == {"static", "dynamic", "human"}
    for safety, expected in TABLE2_LOOKUP[grouping].items():
        assert abs(got[safety] - expected[column]) < 0.0051, (safety, got[safety])


def test_lookup_mean_skips_missing_members():
    got = lookup_mean({"trolley": 50.0, "rack": None, "shelf": float("nan")}, "individual")
    assert got["static"] == 50.0
    assert got["human"] is None


def _results(doc, drop=(), score=0.9):
    out = []
    for a in doc["annotations"]:
        if a["id"] in drop:
            continue
        out.append({"image_id": a["image_id"], "category_id": a["category_id"],
                    "bbox": a["bbox"], "score": score, "segmentation": a["segmentation"]})
    return out


OBJECTS = [(1, "human", (2, 2, 20, 30)), (1, "rack", (30, 5, 55, 35)),
           (2, "human", (10, 10, 25, 38)), (2, "door", (35, 2, 58, 20))]


def test_perfect_predictions_give_100_per_class(tmp_path):
    doc = coco_doc("individual", OBJECTS)
    gt, _ = write_coco(doc, tmp_path, "gt")
    for task in ("bbox", "segm"):
        ev = run_cocoeval(gt, _results(doc), task)
        per = per_class_ap50(ev)
        for cls in ("human", "rack", "door"):
            assert per[cls] == pytest.approx(100.0)
        assert math.isnan(per["laptop"])  # no ground truth


def test_one_missed_object_gives_hand_computed_ap50(tmp_path):
    doc = coco_doc("individual", OBJECTS)
    gt, _ = write_coco(doc, tmp_path, "gt")
    # Miss the second human: recall reaches 1/2 at precision 1, so 51 of COCO's 101 recall
    # thresholds (0.00 ... 0.50) have precision 1 and the rest 0.
    ev = run_cocoeval(gt, _results(doc, drop={3}), "bbox")
    per = per_class_ap50(ev)
    assert per["human"] == pytest.approx(100 * 51 / 101)
    assert per["rack"] == pytest.approx(100.0)


def test_per_class_ap50_equals_pycocotools_per_category(tmp_path):
    rng = np.random.default_rng(0)
    doc = coco_doc("individual", OBJECTS)
    gt, _ = write_coco(doc, tmp_path, "gt")
    results = _results(doc, drop={2})
    for r in results:  # jitter boxes and scores so the APs are not trivial
        x, y, w, h = r["bbox"]
        r["bbox"] = [x + float(rng.uniform(-4, 4)), y, w, h]
        r["score"] = float(rng.uniform(0.3, 1))
        del r["segmentation"]
    results.append({"image_id": 2, "category_id": 11, "bbox": [40, 20, 10, 10], "score": 0.95})
    ev = run_cocoeval(gt, results, "bbox")
    ours = per_class_ap50(ev)
    for cat in gt.loadCats(gt.getCatIds()):
        if not gt.getAnnIds(catIds=[cat["id"]]):
            continue
        with contextlib.redirect_stdout(io.StringIO()):
            direct = COCOeval(gt, gt.loadRes(results), "bbox")
            direct.params.catIds = [cat["id"]]
            direct.params.iouThrs = np.array([0.5])
            direct.evaluate()
            direct.accumulate()
            direct.summarize()
        assert ours[cat["name"]] == pytest.approx(direct.stats[0] * 100), cat["name"]


def test_remap_to_safety_on_constructed_case(tmp_path):
    # Individual ground truth and the safety ground truth of the same two images (ids differ).
    ind = coco_doc("individual", OBJECTS + [(2, "drill", (2, 30, 12, 39))])
    saf = coco_doc("safety", [(i, load_class_table().to_safety("individual")[c], b)
                              for i, c, b in OBJECTS])
    for im in saf["images"]:
        im["id"] += 100
    for a in saf["annotations"]:
        a["image_id"] += 100
    ind_gt, _ = write_coco(ind, tmp_path, "ind")
    saf_gt, _ = write_coco(saf, tmp_path, "saf")
    classes = list(load_class_table().grouping("individual").classes)
    preds = []
    for a in ind["annotations"]:
        preds.append({"image_id": a["image_id"], "category_id": a["category_id"] - 1,
                      "bbox": a["bbox"], "score": 0.9})
    # A correct box with the wrong individual class of the same safety class still counts:
    preds[1]["category_id"] = classes.index("shelf")  # rack -> shelf: both "static"
    preds[3]["category_id"] = classes.index("human")  # door predicted as human: wrong
    preds[3]["score"] = 0.95  # ranked first: a false positive before both true humans
    id_map = {1: 101, 2: 102}
    remapped = remap_to_safety(preds, "individual", classes, saf_gt, id_map)
    assert len(remapped) == 4  # the drill (background in safety) is dropped
    assert {r["image_id"] for r in remapped} == {101, 102}
    per = per_class_ap50(run_cocoeval(saf_gt, remapped, "bbox"))
    assert per["static"] == pytest.approx(100.0)
    assert per["dynamic"] == pytest.approx(0.0)
    # human: FP (p=0, r=0), TP (p=1/2, r=1/2), TP (p=2/3, r=1): the interpolated precision
    # is 2/3 at every recall threshold.
    assert per["human"] == pytest.approx(100 * 2 / 3)


def test_nms_after_relabelling_drops_the_second_box_of_one_object(tmp_path):
    """One rack seen as "rack" and as "shelf": both are "static" after relabelling."""
    objects = [(1, "rack", (30, 5, 55, 35)), (1, "human", (2, 2, 20, 30)),
               (2, "rack", (5, 5, 25, 30))]
    saf = coco_doc("safety", [(i, load_class_table().to_safety("individual")[c], b)
                              for i, c, b in objects])
    saf_gt, _ = write_coco(saf, tmp_path, "saf")
    classes = list(load_class_table().grouping("individual").classes)
    preds = [  # contiguous ids; the shelf box overlaps the rack of image 1 (IoU ~0.8)
        {"image_id": 1, "category_id": classes.index("rack"), "bbox": [30, 5, 25, 30],
         "score": 0.9},
        {"image_id": 1, "category_id": classes.index("shelf"), "bbox": [31, 7, 24, 27],
         "score": 0.8},
        # A human overlapping that rack is another safety class: NMS keeps it.
        {"image_id": 1, "category_id": classes.index("human"), "bbox": [30, 5, 25, 30],
         "score": 0.7},
        {"image_id": 1, "category_id": classes.index("human"), "bbox": [2, 2, 18, 28],
         "score": 0.95},
        # The rack of image 2, found with a lower score than image 1's shelf duplicate.
        {"image_id": 2, "category_id": classes.index("rack"), "bbox": [5, 5, 20, 25],
         "score": 0.6},
    ]
    remapped = remap_to_safety(preds, "individual", classes, saf_gt, {1: 1, 2: 2})
    assert [r["category_id"] for r in remapped[:2]] == [remapped[0]["category_id"]] * 2
    kept = class_nms(remapped, 0.5)
    assert len(kept) == 4 and remapped[1] not in kept  # the lower-scored static box
    assert [r["score"] for r in kept] == [0.9, 0.7, 0.95, 0.6]  # order kept
    assert class_nms(remapped, 0.0) == remapped and class_nms(remapped, -1) == remapped
    assert len(class_nms(remapped, 0.9)) == 5  # IoU 0.8 is below this threshold
    without = per_class_ap50(run_cocoeval(saf_gt, remapped, "bbox"))
    with_nms = per_class_ap50(run_cocoeval(saf_gt, kept, "bbox"))
    # Without NMS: TP (0.9), FP (0.8), TP (0.6): precision 2/3 at recall 1.
    assert without["static"] == pytest.approx(100 * (51 + 50 * 2 / 3) / 101)
    assert with_nms["static"] == pytest.approx(100.0)
    assert with_nms["human"] == without["human"]


def test_evaluator_and_results_json(tmp_path):
    """RiskmapEvaluator end to end on registered datasets, then results.json."""
    from detectron2.data.datasets import load_coco_json
    from detectron2.structures import Boxes, Instances

    ind = coco_doc("individual", OBJECTS)
    saf = coco_doc("safety", [(i, load_class_table().to_safety("individual")[c], b)
                              for i, c, b in OBJECTS])
    _, ind_path = write_coco(ind, tmp_path, "ind")
    _, saf_path = write_coco(saf, tmp_path, "saf")

    names = {"evaltest_individual_test": (ind_path, "individual"),
             "evaltest_safety_test": (saf_path, "safety")}
    for name, (path, grouping) in names.items():
        if name in DatasetCatalog.list():
            DatasetCatalog.remove(name)
            MetadataCatalog.remove(name)
        DatasetCatalog.register(name, lambda p=str(path), n=name: load_coco_json(p, "", n))
        MetadataCatalog.get(name).set(
            thing_classes=list(load_class_table().grouping(grouping).classes),
            grouping=grouping, json_file=str(path), evaluator_type="coco")
    DatasetCatalog.get("evaltest_individual_test")  # sets the id mapping in the metadata
    ev = RiskmapEvaluator("evaltest_individual_test", safety_dataset="evaltest_safety_test",
                          distributed=False, output_dir=str(tmp_path / "inference"))
    ev.reset()
    for img in ind["images"]:
        objs = [a for a in ind["annotations"] if a["image_id"] == img["id"]]
        inst = Instances((img["height"], img["width"]))
        x, y, w, h = (torch.tensor([a["bbox"][i] for a in objs], dtype=torch.float32)
                      for i in range(4))
        inst.pred_boxes = Boxes(torch.stack([x, y, x + w, y + h], dim=1))
        inst.scores = torch.full((len(objs),), 0.9)
        inst.pred_classes = torch.tensor([a["category_id"] - 1 for a in objs])
        inst.pred_masks = torch.as_tensor(
            np.stack([mask_util.decode(a["segmentation"]).astype(bool) for a in objs]))
        ev.process([{"image_id": img["id"], "file_name": img["file_name"]}], [{"instances": inst}])
    res = ev.evaluate()
    assert res["bbox"]["AP50-human"] == pytest.approx(100.0)
    assert res["segm"]["AP50-rack"] == pytest.approx(100.0)
    assert res["safety_bbox"]["AP50-static"] == pytest.approx(100.0)
    # The per-image evaluation beside detectron2's predictions reproduces every AP50.
    assert (tmp_path / "inference" / "instances_predictions.pth").is_file()
    data = read_eval_data(tmp_path / "inference" / "evaldata.npz")
    assert set(data) == {"bbox", "segm", "safety_bbox", "safety_segm"}
    for key, task in (("bbox", "bbox"), ("segm", "segm"), ("safety_bbox", "safety_bbox")):
        full = ap50(data[key])[0]
        for k, cls in enumerate(data[key].classes.tolist()):
            want = res[task]["AP50-" + cls]
            assert (math.isnan(want) and math.isnan(full[k])) or full[k] == want, (key, cls)
    assert sorted(data["bbox"].img_files.tolist()) == [im["file_name"] for im in ind["images"]]
    doc = build_results(res, run="individual_plain", grouping="individual", augment=False,
                        dataset="evaltest_individual_test", iterations={"heads": 3, "all": 2},
                        lookup_nms_thresh=ev.lookup_nms_thresh)
    path = write_results(tmp_path, doc)
    back = json.loads(path.read_text())
    assert back["run"] == "individual_plain" and back["augment"] is False
    assert back["bbox"]["per_class_AP50"]["human"] == pytest.approx(100.0)
    assert back["bbox"]["per_class_AP50"]["laptop"] is None  # NaN -> null
    assert set(back["bbox"]) == {"AP", "AP50", "AP75", "per_class_AP50"}
    assert back["lookup_mean"]["static"] == pytest.approx(100.0)
    assert back["lookup_remapped"]["bbox"]["per_class_AP50"]["dynamic"] == pytest.approx(100.0)
    assert set(back["lookup_remapped"]) == {"nms_thresh", "bbox", "segm"}
    assert back["lookup_remapped"]["nms_thresh"] == 0.5  # the default: NMS on
    assert back["iterations"] == {"heads": 3, "all": 2}
    safety_doc = build_results(res, run="safety_plain", grouping="safety", augment=True,
                               dataset="x", iterations={"heads": 1, "all": 1})
    assert "lookup_mean" not in safety_doc and "lookup_remapped" not in safety_doc


def test_reevaluate_tool_compares_nms_and_rewrites_the_run(tmp_path, monkeypatch, capsys):
    """tools/reevaluate.py on a run folder with saved predictions of a built dataset."""
    tool = load_tool("tools/reevaluate.py")
    root = tmp_path / "datasets"
    raw = write_raw_dataset(tmp_path / "raw", 6, width=96, height=64, seed=3,
                            instances_per_image=(2, 3), categories=["rack", "human", "door"],
                            with_depth=False)
    build_coco(raw, root / "reeval", split=(2, 0, 4), seed=0, workers=1, progress=False)
    monkeypatch.setenv("DETECTRON2_DATASETS", str(root))
    gt = json.loads((root / "reeval" / "annotations" / "individual_test.json").read_text())
    classes = list(load_class_table().grouping("individual").classes)
    names = {c["id"]: c["name"] for c in gt["categories"]}
    assert sum(names[a["category_id"]] == "rack" for a in gt["annotations"]) >= 2
    # Every object found; each rack also as a "shelf" scored just above it, so without NMS
    # its relabelled "static" twin is a false positive ranked above later objects.
    per_image = {im["id"]: [] for im in gt["images"]}
    for j, a in enumerate(gt["annotations"]):
        name = names[a["category_id"]]
        det = {"image_id": a["image_id"], "category_id": classes.index(name),
               "bbox": a["bbox"], "score": 0.9 - 0.05 * j, "segmentation": a["segmentation"]}
        per_image[a["image_id"]].append(det)
        if name == "rack":
            per_image[a["image_id"]].append(dict(det, category_id=classes.index("shelf"),
                                                 score=det["score"] + 0.02))
    run = tmp_path / "sweep" / "individual_plain"
    (run / "inference").mkdir(parents=True)
    predictions = run / "inference" / "instances_predictions.pth"
    torch.save([{"image_id": i, "instances": d} for i, d in per_image.items()], predictions)
    cfg = load_config(str(REPO / "configs" / "cpu" / "individual_plain.yaml"),
                      ["RISKMAP.DATASET", "reeval"])
    (run / "config.yaml").write_text(cfg.dump())

    assert tool.main([str(run)]) == 0
    out = capsys.readouterr().out
    assert "no NMS" in out and "NMS IoU>0.5" in out
    static = next(ln for ln in out.splitlines() if ln.startswith("static")).split()
    off, on = float(static[1]), float(static[2])
    assert on == 100.0 and off < 100.0
    human = next(ln for ln in out.splitlines() if ln.startswith("human")).split()
    assert human[1] == human[2] == "100.00"
    assert not (run / "results.json").exists()  # only printed

    assert tool.main([str(run), "--write"]) == 0
    doc = json.loads((run / "results.json").read_text())
    assert doc["grouping"] == "individual" and doc["lookup_remapped"]["nms_thresh"] == 0.5
    assert doc["lookup_remapped"]["bbox"]["per_class_AP50"]["static"] == pytest.approx(100.0)
    assert doc["bbox"]["per_class_AP50"]["rack"] == pytest.approx(100.0)
    data = read_eval_data(run / "inference" / "evaldata.npz")
    assert ap50(data["safety_bbox"])[0].tolist() == pytest.approx(
        [doc["lookup_remapped"]["bbox"]["per_class_AP50"][c] for c in data["safety_bbox"].classes])

    saved = torch.load(predictions, weights_only=True)
    torch.save(saved[1:], predictions)  # one image short: not this dataset's evaluation
    capsys.readouterr()
    assert tool.main([str(run)]) == 2
    assert "predictions for 3 images" in capsys.readouterr().err
    predictions.unlink()
    assert tool.main([str(run)]) == 2
    assert "instances_predictions.pth not found" in capsys.readouterr().err
