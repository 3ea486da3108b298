"""detectron2 registration of built datasets."""

import os

import pytest
from inprocess import run_python

from riskmap.data.coco_builder import build_coco
from riskmap.data.synthetic import write_raw_dataset


@pytest.fixture()
def built_root(tmp_path):
    write_raw_dataset(tmp_path / "mini" / "raw", 10, 40, 30, seed=4)
    build_coco(tmp_path / "mini" / "raw", tmp_path / "mini", split="6,2,2", progress=False)
    return tmp_path


def test_registered_names_counts_and_metadata(built_root):
    from detectron2.data import DatasetCatalog, MetadataCatalog

    from riskmap.data.datasets import register_all

    names = register_all(built_root)
    assert sorted(names) == sorted(f"mini_{g}_{s}" for g in ("individual", "type", "safety")
                                   for s in ("train", "val", "test"))
    for g, n in (("individual", 16), ("type", 9), ("safety", 3)):
        dicts = DatasetCatalog.get(f"mini_{g}_train")
        assert len(dicts) == 6
        meta = MetadataCatalog.get(f"mini_{g}_train")
        assert len(meta.thing_classes) == n and meta.grouping == g
        assert all(0 <= a["category_id"] < n for d in dicts for a in d["annotations"])
    meta = MetadataCatalog.get("mini_type_test")
    assert meta.thing_classes[3] == "shelves" and meta.safety_classes[3] == "static"
    assert meta.safety_classes[2] is None  # tools
    assert MetadataCatalog.get("mini_safety_val").thing_classes == ["static", "dynamic", "human"]
    d = DatasetCatalog.get("mini_individual_val")[0]
    assert d["width"] == 40 and d["height"] == 30 and d["annotations"]
    import os

    assert os.path.isfile(d["file_name"])
    seg = d["annotations"][0]["segmentation"]
    assert isinstance(seg, dict) and "counts" in seg  # RLE: train with INPUT.MASK_FORMAT bitmask
    # individual and safety hold the same images
    ind = {x["file_name"] for x in DatasetCatalog.get("mini_individual_test")}
    assert ind == {x["file_name"] for x in DatasetCatalog.get("mini_safety_test")}
    # the image root the json records (the raw folder) is detectron2's image_root
    assert MetadataCatalog.get("mini_safety_test").image_root == str(
        (built_root / "mini" / "raw").resolve())


def test_dataset_of_an_older_build_is_still_read(built_root, caplog):
    """A json of an older build (file_name relative to the dataset folder, no image_root)
    still registers with its images found, and says how to rebuild it."""
    import json
    import os

    from detectron2.data import DatasetCatalog

    from riskmap.data.datasets import register_all

    ann = built_root / "mini" / "annotations" / "safety_val.json"
    data = json.loads(ann.read_text())
    root = ann.parent / data["info"].pop("image_root")
    for img in data["images"]:
        img["file_name"] = os.path.relpath(root / img["file_name"], built_root / "mini")
    assert data["images"][0]["file_name"].startswith("raw/")
    ann.write_text(json.dumps(data))
    register_all(built_root)
    dicts = DatasetCatalog.get("mini_safety_val")
    assert len(dicts) == 2 and all(os.path.isfile(d["file_name"]) for d in dicts)
    assert "older tools/build_coco.py" in caplog.text and "rebuild with" in caplog.text


def test_unknown_name_hint(built_root):
    from riskmap.data.datasets import get_dataset_dicts

    with pytest.raises(KeyError) as e:
        get_dataset_dicts("mini_safety_tran", built_root)
    msg = str(e.value)
    assert "mini_safety_tran" in msg and "not registered" in msg  # detectron2's own words
    assert "mini_safety_train" in msg and "tools/build_coco.py" in msg


def test_registration_in_a_fresh_process(built_root):
    """Import of riskmap.data.datasets registers under DETECTRON2_DATASETS (as workers see it)."""
    code = ("import riskmap.data.datasets\nfrom detectron2.data import DatasetCatalog\n"
            "print(len(DatasetCatalog.get('mini_safety_train')))")
    env = dict(os.environ, DETECTRON2_DATASETS=str(built_root))
    r = run_python("-c", code, env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "6"
