"""The EXR -> COCO builder on real EXR/PNG files, checked pixel for pixel with pycocotools."""

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from inprocess import REPO, run_python, run_tool
from PIL import Image
from pycocotools import mask as mask_utils
from pycocotools.coco import COCO

from riskmap.data.coco_builder import (
    DatasetBuildError,
    assign_splits,
    build_coco,
    coco_image_root,
    encode_instances,
    parse_split,
    split_counts,
)
from riskmap.data.exr import ExrError, read_index, write_exr

H, W = 40, 60
BUILD = "tools/build_coco.py"


def write_raw(raw: Path, frames: dict[str, np.ndarray], mapping: dict[int, str], size=None):
    """Write PNG + index EXR per frame and scene.json (pass index -> category)."""
    (raw / "images").mkdir(parents=True, exist_ok=True)
    for stem, index in frames.items():
        h, w = size or index.shape
        Image.fromarray(np.full((h, w, 3), 90, np.uint8)).save(raw / "images" / f"{stem}.png")
        write_exr(raw / "index" / f"{stem}.exr", {"index": index.astype(np.float32)})
    inst = {str(k): {"object": f"obj{k}", "category": c} for k, c in mapping.items()}
    (raw / "scene.json").write_text(json.dumps({"instances": inst}))


def frame_a() -> np.ndarray:
    """A rack with a hole, a shelf in two parts, a human occluding a carton, a laptop."""
    idx = np.zeros((H, W), np.int64)
    idx[2:20, 2:20] = 1            # rack (6 in Table 1) ...
    idx[8:14, 8:14] = 0            # ... with a hole
    idx[25:35, 2:8] = 2            # shelf, part one
    idx[25:35, 15:22] = 2          # shelf, part two (disconnected)
    idx[5:30, 30:45] = 3           # carton
    idx[10:38, 38:50] = 4          # human in front of the carton (occludes part of it)
    idx[30:34, 52:58] = 5          # laptop
    idx[0, 59] = 6                 # door frame: a single pixel, below min-area 2
    return idx


MAP_A = {1: "rack", 2: "shelf", 3: "carton", 4: "human", 5: "laptop", 6: "door frame"}


@pytest.fixture()
def simple_raw(tmp_path):
    raw = tmp_path / "raw" / "layout_0000"
    frames = {"000000": frame_a()}
    rng = np.random.default_rng(3)
    for k in range(1, 10):
        idx = np.zeros((H, W), np.int64)
        for j in range(1, 6):
            y, x = rng.integers(0, H - 8), rng.integers(0, W - 8)
            idx[y:y + 8, x:x + 8] = j
        frames[f"{k:06d}"] = idx
    write_raw(raw, frames, MAP_A)
    return tmp_path, frames


def test_pixel_perfect_masks_boxes_areas(simple_raw):
    tmp, frames = simple_raw
    out = tmp / "ds"
    r = run_tool(BUILD, "--src", str(tmp / "raw"), "--out", str(out), "--split", "10,0,0",
                 "--min-area", "2")
    assert r.returncode == 0, r.stderr
    coco = COCO(str(out / "annotations" / "individual_train.json"))
    classes = {c["id"]: c["name"] for c in coco.loadCats(coco.getCatIds())}
    assert len(classes) == 16 and classes[6] == "rack" and classes[16] == "shelf"
    checked = 0
    root = coco_image_root(out / "annotations" / "individual_train.json")
    for img in coco.loadImgs(coco.getImgIds()):
        stem = Path(img["file_name"]).stem
        truth = frames[stem]
        assert (root / img["file_name"]).is_file()
        anns = coco.loadAnns(coco.getAnnIds(imgIds=img["id"]))
        expected_ids = {int(v) for v in np.unique(truth) if v and (truth == v).sum() >= 2}
        assert {a["pass_index"] for a in anns} == expected_ids
        for a in anns:
            m = truth == a["pass_index"]
            dec = mask_utils.decode(a["segmentation"]).astype(bool)
            assert np.array_equal(dec, m), f"mask of {a['pass_index']} in {stem}"
            assert np.array_equal(coco.annToMask(a).astype(bool), m)
            ys, xs = np.nonzero(m)
            assert a["bbox"] == [xs.min(), ys.min(), xs.ptp() + 1, ys.ptp() + 1]
            assert a["area"] == m.sum() and a["iscrowd"] == 0
            assert classes[a["category_id"]] == MAP_A[a["pass_index"]]
            checked += 1
    assert checked >= 40
    # the hole and the two parts survive
    img0 = [i for i in coco.loadImgs(coco.getImgIds()) if i["file_name"].endswith("000000.png")][0]
    rack = [a for a in coco.loadAnns(coco.getAnnIds(imgIds=img0["id"])) if a["pass_index"] == 1][0]
    assert mask_utils.decode(rack["segmentation"])[10, 10] == 0 and rack["area"] == 18 * 18 - 36
    shelf = [a for a in coco.loadAnns(coco.getAnnIds(imgIds=img0["id"])) if a["pass_index"] == 2]
    assert shelf[0]["bbox"] == [2, 25, 20, 10] and shelf[0]["area"] == 60 + 70
    carton = [a for a in coco.loadAnns(coco.getAnnIds(imgIds=img0["id"])) if a["pass_index"] == 3]
    assert carton[0]["area"] == 25 * 15 - 20 * 7  # only the visible part


def test_coco_json_opens_with_pycocotools_and_its_image_root(tmp_path):
    """file_name is relative to the image root the json records (info.image_root, relative to
    the json's folder): pycocotools' loadImgs + that root finds every image, also once the
    dataset and its renders moved together; info and licenses are COCO's."""
    from riskmap.data.synthetic import write_raw_dataset

    write_raw_dataset(tmp_path / "renders" / "raw" / "layout_0000", 3, 32, 24, seed=0)
    write_raw_dataset(tmp_path / "renders" / "raw" / "layout_0001", 3, 32, 24, seed=1,
                      first_stem=3)
    r = run_tool(BUILD, "--src", str(tmp_path / "renders" / "raw" / "layout_0000"),
                 str(tmp_path / "renders" / "raw" / "layout_0001"),
                 "--out", str(tmp_path / "renders" / "datasets" / "mini"), "--split", "4,1,1",
                 "--license", "CC-BY-4.0", "--license-url", "https://example.org/cc-by-4.0")
    assert r.returncode == 0, r.stderr
    shutil.move(tmp_path / "renders", tmp_path / "moved")
    found = 0
    for ann in sorted((tmp_path / "moved" / "datasets" / "mini" / "annotations").glob("*.json")):
        coco = COCO(str(ann))
        info = coco.dataset["info"]
        assert info["image_root"] == "../../../raw"  # the folder holding both --src
        root = ann.parent / info["image_root"]
        for img in coco.loadImgs(coco.getImgIds()):
            assert re.fullmatch(r"layout_000[01]/images/\d{6}\.png", img["file_name"]), img
            assert (root / img["file_name"]).is_file()
            assert (root / img["depth_file"]).is_file() and (root / img["camera_file"]).is_file()
            assert img["license"] == 1
            found += 1
        assert coco_image_root(ann) == root.resolve()
        assert {"year", "version", "description", "contributor", "url",
                "date_created"} <= set(info)
        assert isinstance(info["year"], int) and re.fullmatch(r"\d{4}-\d\d-\d\d",
                                                             info["date_created"])
        assert info["date_created"].startswith(str(info["year"])) and info["version"] == "2"
        assert coco.dataset["licenses"] == [
            {"id": 1, "name": "CC-BY-4.0", "url": "https://example.org/cc-by-4.0"}]
    assert found == 3 * 6  # every image in each grouping (individual, type, safety)


def test_groupings_merge_and_drop(simple_raw):
    tmp, _ = simple_raw
    out = tmp / "ds"
    build_coco(tmp / "raw", out, split="10,0,0", min_area=1, progress=False)
    for g, expect in {
        "type": {1: "shelves", 2: "shelves", 3: "transports", 4: "human", 5: "tools"},
        "safety": {1: "static", 2: "static", 3: "dynamic", 4: "human"},
    }.items():
        data = json.loads((out / "annotations" / f"{g}_train.json").read_text())
        names = {c["id"]: c["name"] for c in data["categories"]}
        img0 = [i["id"] for i in data["images"] if i["file_name"].endswith("000000.png")][0]
        got = {a["pass_index"]: names[a["category_id"]] for a in data["annotations"]
               if a["image_id"] == img0}
        assert got == expect, g
    safety = json.loads((out / "annotations" / "safety_train.json").read_text())
    assert [c["name"] for c in safety["categories"]] == ["static", "dynamic", "human"]
    # laptop (tools) and door frame vanish in safety; rack and shelf are both shelves in type
    assert all(a["individual"] not in {"laptop", "door frame", "drill", "hammer", "door handle"}
               for a in safety["annotations"])


def test_object_grouping_holds_classes_and_distractors(tmp_path):
    """"object" is every instance as one class; distractors are in no grouping of the table."""
    raw = tmp_path / "raw" / "layout_0000"
    idx = frame_a()
    idx[36:40, 0:10] = 7  # a distractor
    write_raw(raw, {"000000": idx}, {**MAP_A, 7: "distractor"})
    out = tmp_path / "ds"
    build_coco(tmp_path / "raw", out, split="1,0,0", min_area=2, progress=False,
               groupings=["object", "individual"])
    obj = json.loads((out / "annotations" / "object_train.json").read_text())
    assert obj["categories"] == [{"id": 1, "name": "object", "supercategory": "object"}]
    assert sorted(a["pass_index"] for a in obj["annotations"]) == [1, 2, 3, 4, 5, 7]
    assert {a["category_id"] for a in obj["annotations"]} == {1}
    ind = json.loads((out / "annotations" / "individual_train.json").read_text())
    assert sorted(a["pass_index"] for a in ind["annotations"]) == [1, 2, 3, 4, 5]
    rows = (out / "stats.csv").read_text().splitlines()
    assert rows[-1] == "distractor,1,0,0,1" and rows[0] == "class,train,val,test,total"


def test_splits_disjoint_deterministic_and_shared(tmp_path, monkeypatch):
    from riskmap.data.synthetic import write_raw_dataset

    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1766361600")  # info.date_created, as in a rebuild

    write_raw_dataset(tmp_path / "raw" / "layout_0000", 12, 32, 24, seed=0)
    write_raw_dataset(tmp_path / "raw" / "layout_0001", 8, 32, 24, seed=1, first_stem=12)

    def splits(out, seed, spec="10,4,6"):
        build_coco(tmp_path / "raw", out, split=spec, seed=seed, progress=False)
        res = {}
        for g in ("individual", "type", "safety"):
            for s in ("train", "val", "test"):
                d = json.loads((out / "annotations" / f"{g}_{s}.json").read_text())
                res[g, s] = sorted((i["id"], i["file_name"]) for i in d["images"])
        return res

    a, b, c = splits(tmp_path / "a", 0), splits(tmp_path / "b", 0), splits(tmp_path / "c", 5)
    assert a == b
    assert a != c
    for g in ("individual", "type", "safety"):
        assert a[g, "train"] == a["individual", "train"]
        sets = [set(a[g, s]) for s in ("train", "val", "test")]
        assert [len(x) for x in sets] == [10, 4, 6]
        assert not (sets[0] & sets[1] or sets[0] & sets[2] or sets[1] & sets[2])
    f = splits(tmp_path / "f", 0, "0.5,0.25,0.25")
    assert [len(f["safety", s]) for s in ("train", "val", "test")] == [10, 5, 5]
    # rerun into the same folder (cache) gives identical files
    before = (tmp_path / "a" / "annotations" / "type_val.json").read_bytes()
    splits(tmp_path / "a", 0)
    assert (tmp_path / "a" / "annotations" / "type_val.json").read_bytes() == before
    stats = (tmp_path / "a" / "stats.csv").read_text().splitlines()
    assert stats[0] == "class,train,val,test,total" and len(stats) == 17


def test_stats_figure(tmp_path):
    from riskmap.data.synthetic import write_raw_dataset

    write_raw_dataset(tmp_path / "raw", 10, 32, 24, seed=0)
    build_coco(tmp_path / "raw", tmp_path / "ds", split="6,2,2", progress=False)
    png = tmp_path / "fig4.png"
    r = run_tool("tools/dataset_stats.py", tmp_path / "ds" / "stats.csv", "--out", png)
    assert r.returncode == 0, r.stderr
    assert Image.open(png).size[0] > 300


@pytest.mark.parametrize("case", [
    "missing_exr", "corrupt_exr", "no_index_channel", "size_mismatch", "unmapped_index",
    "unknown_category", "duplicate_stems", "split_too_large", "no_scene_json",
    "truncated_png", "fractional_index", "mixed_split",
])
def test_bad_input_clear_error_no_output(tmp_path, case):
    raw = tmp_path / "raw" / "l0"
    idx = np.zeros((H, W), np.int64)
    idx[5:10, 5:10] = 1
    mapping = {1: "human"}
    write_raw(raw, {"000000": idx, "000001": idx}, mapping)
    src = [str(tmp_path / "raw")]
    split = "1,0,1"
    expect = ""
    if case == "missing_exr":
        (raw / "index" / "000001.exr").unlink()
        expect = "000001.exr"
    elif case == "corrupt_exr":
        (raw / "index" / "000001.exr").write_bytes(b"v/1\x01 this is no exr")
        expect = "corrupt"
    elif case == "no_index_channel":
        write_exr(raw / "index" / "000001.exr", {"R": idx.astype(np.float32)})
        expect = "no index channel"
    elif case == "size_mismatch":
        Image.fromarray(np.zeros((H + 1, W, 3), np.uint8)).save(raw / "images" / "000001.png")
        expect = "000001.png is 60x41"
    elif case == "unmapped_index":
        bad = idx.copy()
        bad[20:25, 20:25] = 7
        write_exr(raw / "index" / "000001.exr", {"index": bad.astype(np.float32)})
        expect = "pass index 7 is not in"
    elif case == "unknown_category":
        write_raw(raw, {"000000": idx}, {1: "forklift"})
        expect = "unknown category 'forklift'"
    elif case == "duplicate_stems":
        write_raw(tmp_path / "raw" / "l1", {"000001": idx}, mapping)
        expect = "duplicate image stem '000001'"
    elif case == "split_too_large":
        split = "2,1,1"
        expect = "asks for 4 images but the raw data has 2"
    elif case == "no_scene_json":
        (raw / "scene.json").unlink()
        expect = "no scene.json"
    elif case == "truncated_png":  # the header (and size) intact, the pixel data cut short
        png = raw / "images" / "000001.png"
        png.write_bytes(png.read_bytes()[:-40])
        expect = "000001.png: PNG does not decode"
    elif case == "fractional_index":  # a resampled index pass
        bad = idx.astype(np.float32)
        bad[5, 5], bad[6, 6] = 3.3, 1.5
        write_exr(raw / "index" / "000001.exr", {"index": bad})
        expect = "000001.exr: 2 pixels of the index channel are not whole numbers"
    elif case == "mixed_split":
        split = "1,0.5,0.5"
        expect = "mixes counts and fractions"
    out = tmp_path / "ds"
    r = run_tool(BUILD, "--src", *src, "--out", str(out), "--split", split)
    assert r.returncode == 2, r.stderr  # tools/build_coco.py's exit status of a bad input
    assert expect in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert not (out / "annotations").exists() or not list((out / "annotations").iterdir())
    assert not (out / "stats.csv").exists()


def test_index_above_half_float_range(tmp_path):
    """Pass indices above 2048 survive (full float EXR), and big ids need no dense tables."""
    raw = tmp_path / "raw"
    idx = np.zeros((H, W), np.int64)
    idx[1:5, 1:5] = 70001
    idx[10:20, 10:20] = 2049
    write_raw(raw, {"000000": idx}, {70001: "drill", 2049: "hammer"})
    build_coco(raw, tmp_path / "ds", split="1,0,0", min_area=1, progress=False)
    d = json.loads((tmp_path / "ds" / "annotations" / "individual_train.json").read_text())
    assert sorted(a["pass_index"] for a in d["annotations"]) == [2049, 70001]


def test_encode_matches_pycocotools_on_random_labels():
    rng = np.random.default_rng(0)
    for _ in range(100):
        h, w = rng.integers(1, 30, 2)
        idx = rng.integers(0, 5, (h, w)) * (rng.random((h, w)) < 0.6)
        for inst in encode_instances(idx):
            m = np.asfortranarray((idx == inst["pass_index"]).astype(np.uint8))
            ref = mask_utils.encode(m)
            rle = mask_utils.frPyObjects({"counts": inst["counts"], "size": [int(h), int(w)]},
                                         int(h), int(w))
            assert rle["counts"] == ref["counts"]
            assert inst["bbox"] == [int(v) for v in mask_utils.toBbox(ref)]


def test_interrupted_build_leaves_no_partial_file_and_resumes(tmp_path, monkeypatch):
    from riskmap.data.synthetic import write_raw_dataset

    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1766361600")  # info.date_created of both builds

    write_raw_dataset(tmp_path / "raw", 30, 48, 32, seed=2)
    out = tmp_path / "ds"
    code = (
        "import os\n"
        "import riskmap.data.coco_builder as b\n"
        "orig = b.process_image; n = [0]\n"
        "def boom(*a):\n"
        "    n[0] += 1\n"
        "    if n[0] == 20: os._exit(9)\n"
        "    return orig(*a)\n"
        "b.process_image = boom\n"
        "b.build_coco({!r}, {!r}, split='20,5,5', workers=1, progress=False)\n"
    ).format(str(tmp_path / "raw"), str(out))
    r = run_python("-c", code)  # a process of its own: os._exit(9) ends it half-way
    assert r.returncode == 9
    assert not (out / "annotations").exists()
    cache = out / ".build_cache" / "images_minarea10.jsonl"
    assert len(cache.read_text().splitlines()) == 19
    summary = build_coco(tmp_path / "raw", out, split="20,5,5", workers=1, progress=False)
    assert summary["images"] == {"train": 20, "val": 5, "test": 5}
    fresh = tmp_path / "fresh"
    build_coco(tmp_path / "raw", fresh, split="20,5,5", workers=2, progress=False)
    for f in (out / "annotations").iterdir():
        assert f.read_bytes() == (fresh / "annotations" / f.name).read_bytes()


def test_rebuild_after_scene_json_edit_rechecks_the_mapping(simple_raw):
    """The cache key covers scene.json: a removed mapping fails clearly on a rebuild too."""
    tmp, _ = simple_raw
    out = tmp / "ds"
    args = ("--src", str(tmp / "raw"), "--out", str(out), "--split", "10,0,0", "--workers", "1")
    assert run_tool(BUILD, *args).returncode == 0
    scene = tmp / "raw" / "layout_0000" / "scene.json"
    data = json.loads(scene.read_text())
    del data["instances"]["2"]
    scene.write_text(json.dumps(data))
    r = run_tool(BUILD, *args)
    assert r.returncode == 2, r.stderr
    assert "000000.exr: pass index 2 is not in" in r.stderr and "scene.json" in r.stderr
    assert "Traceback" not in r.stderr


def test_cache_key_covers_the_class_table(simple_raw, monkeypatch):
    tmp, _ = simple_raw
    out = tmp / "ds"
    build_coco(tmp / "raw", out, split="10,0,0", workers=1, progress=False)
    cache = out / ".build_cache" / "images_minarea10.jsonl"
    assert len(cache.read_text().splitlines()) == 10
    build_coco(tmp / "raw", out, split="10,0,0", workers=1, progress=False)
    assert len(cache.read_text().splitlines()) == 10  # unchanged inputs: all from the cache
    table = tmp / "classes.csv"
    table.write_text((REPO / "datasets" / "classes.csv").read_text().replace("shelves", "racks"))
    monkeypatch.setenv("RISKMAP_CLASS_TABLE", str(table))
    build_coco(tmp / "raw", out, split="10,0,0", workers=1, progress=False)
    assert len(cache.read_text().splitlines()) == 20  # every image checked again
    data = json.loads((out / "annotations" / "type_train.json").read_text())
    assert "racks" in [c["name"] for c in data["categories"]]


def test_index_exr_with_fractional_values_is_an_error(tmp_path):
    """A real OpenEXR file holding 3.3 and 1.5 is rejected, naming the file and the count."""
    path = tmp_path / "index" / "000000.exr"
    arr = np.zeros((H, W), np.float32)
    arr[:5, :5] = 3.0
    arr[10:12, 10:12] = 3.3          # 4 pixels
    arr[20, 20:23] = 1.5             # 3 pixels
    write_exr(path, {"index": arr})
    with pytest.raises(ExrError, match=r"000000\.exr: 7 pixels of the index channel are not "
                       r"whole numbers"):
        read_index(path)
    arr[10:12, 10:12], arr[20, 20:23] = 3.0, 1.0
    write_exr(path, {"index": arr})
    got = read_index(path)
    assert got.dtype == np.int32 and np.array_equal(got, arr.astype(np.int32))


def test_index_exr_exact_range_and_uint_channels(tmp_path):
    import OpenEXR

    path = tmp_path / "a.exr"
    arr = np.zeros((4, 4), np.float32)
    arr[0, 0] = 2**24  # the largest float32 below which every integer is exact
    write_exr(path, {"index": arr})
    assert read_index(path)[0, 0] == 2**24
    arr[1, 1] = 2**24 + 2
    write_exr(path, {"index": arr})
    with pytest.raises(ExrError, match="1 pixels of the index channel are above 2\\*\\*24"):
        read_index(path)
    u = np.arange(16, dtype=np.uint32).reshape(4, 4) * 2**28
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION,
                       "type": OpenEXR.scanlineimage}, {"index": u}) as f:
        f.write(str(path))
    got = read_index(path)
    assert got.dtype == np.int64 and np.array_equal(got, u.astype(np.int64))


def test_group_split_keeps_groups_whole_and_nearest_counts():
    stems = [f"{k:03d}" for k in range(36 * 8)]
    groups = [k // 8 for k in range(36 * 8)]       # 36 layouts of 8 images
    a = assign_splits(stems, "192,0,96", 0, groups=groups)
    assert a == assign_splits(stems, "192,0,96", 0, groups=groups)
    assert a != assign_splits(stems, "192,0,96", 1, groups=groups)
    by_group = {}
    for stem, g in zip(stems, groups):
        by_group.setdefault(g, set()).add(a[stem])
    assert all(len(v) == 1 for v in by_group.values())
    assert [sum(v == s for v in a.values()) for s in ("train", "val", "test")] == [192, 0, 96]
    # 4 groups of 3 images, 6/3/3 asked: a group goes where its midpoint falls
    b = assign_splits(list("abcdefghijkl"), "6,3,3", 2, groups=[k // 3 for k in range(12)])
    assert [sum(v == s for v in b.values()) for s in ("train", "val", "test")] == [6, 3, 3]
    # 5 images asked of 2 groups of 3: the second group's midpoint (4.5) is inside
    c = assign_splits(list("abcdef"), "5,0,0", 0, groups=[0, 0, 0, 1, 1, 1])
    assert len(c) == 6
    # 4 asked: the second group's midpoint is past the end, so it is left out
    d = assign_splits(list("abcdef"), "4,0,0", 0, groups=[0, 0, 0, 1, 1, 1])
    assert len(d) == 3 and len({v for v in d.values()}) == 1


def test_split_by_layout_holds_out_whole_layouts(tmp_path):
    from riskmap.data.synthetic import write_raw_dataset

    for k in range(4):
        write_raw_dataset(tmp_path / "raw" / f"layout_{k:04d}", 5, 32, 24, seed=k,
                          first_stem=5 * k)
    r = run_tool(BUILD, "--src", str(tmp_path / "raw"), "--out", str(tmp_path / "ds"), "--split",
                 "10,5,5", "--split-by", "layout")
    assert r.returncode == 0, r.stderr
    layouts = {}
    for s in ("train", "val", "test"):
        d = json.loads((tmp_path / "ds" / "annotations" / f"safety_{s}.json").read_text())
        layouts[s] = {Path(i["file_name"]).parts[-3] for i in d["images"]}
        assert len(d["images"]) == 5 * len(layouts[s])
    assert [len(layouts[s]) for s in ("train", "val", "test")] == [2, 1, 1]
    assert not (layouts["train"] & (layouts["val"] | layouts["test"]))
    # a split that gets no whole layout: clear error, exit 2, nothing written
    r = run_tool(BUILD, "--src", str(tmp_path / "raw"), "--out", str(tmp_path / "bad"), "--split",
                 "18,1,1", "--split-by", "layout")
    assert r.returncode == 2 and "get no whole layout" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "bad" / "annotations").exists()


@pytest.mark.parametrize("spec, n, counts", [
    ("7500,1000,1500", 10000, (7500, 1000, 1500)),
    ("1,0,0", 5, (1, 0, 0)),              # counts, though they add up to 1
    (" 2, 1 ,0", 5, (2, 1, 0)),
    ((6, 1, 1), 8, (6, 1, 1)),
    ("0.75,0.1,0.15", 20, (15, 2, 3)),
    ("1.0,0.0,0.0", 5, (5, 0, 0)),
    (".5,.5,0.", 3, (2, 1, 0)),
    ("0.75,0.0,0.25", 64, (48, 0, 16)),
    ("0.5,0.5,0.0", 1, (1, 0, 0)),        # a zero fraction gets no image
    ((0.8, 0.1, 0.1), 7, (5, 1, 1)),      # 5.6, 0.7, 0.7: the two largest remainders
])
def test_split_counts_and_fractions(spec, n, counts):
    got = split_counts(parse_split(spec), n)
    assert got == counts and (sum(got) == n or not parse_split(spec).fractions)


@pytest.mark.parametrize("spec, message", [
    ("1,0.5,0.5", "mixes counts and fractions"),
    ((1, 0.5, 0.5), "mixes counts and fractions"),
    ("-1,2,3", "'-1' is not a count or a fraction"),
    ("+1,0,0", "'+1' is not a count or a fraction"),
    ("1e3,0,0", "'1e3' is not a count or a fraction"),
    ("nan,0.5,0.5", "'nan' is not a count or a fraction"),
    ("0.5,0.2,0.2", "fractions add up to 0.9, not 1"),
    ("0.75,0.5,0.25", "fractions add up to 1.5, not 1"),
    ((1.5, -0.5, 0.0), "fractions must be finite and >= 0"),
    ("7500,1000", "expected three values"),
    ("0,0,0", "asks for no image"),
    ("a,b,c", "'a' is not a count or a fraction"),
])
def test_ambiguous_split_is_an_error(spec, message):
    with pytest.raises(DatasetBuildError, match=re.escape(message)) as e:
        parse_split(spec)
    assert "whole numbers, the image counts" in str(e.value)


def test_split_one_zero_zero_is_one_image(simple_raw):
    tmp, _ = simple_raw
    r = run_tool(BUILD, "--src", str(tmp / "raw"), "--out", str(tmp / "ds"), "--split", "1,0,0")
    assert r.returncode == 0, r.stderr
    d = json.loads((tmp / "ds" / "annotations" / "safety_train.json").read_text())
    assert len(d["images"]) == 1
