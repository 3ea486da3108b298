"""The one dataset-name helper: ``<dataset>_<grouping>_<split>`` built and parsed."""

import pytest
from inprocess import run_python

from riskmap.classes import SAFETY, load_class_table
from riskmap.config import dataset_names, load_config
from riskmap.data import coco_builder
from riskmap.data.names import SPLITS, DatasetName, DatasetNameError
from riskmap.engine.evaluation import safety_dataset_name

GROUPINGS = load_class_table().names


def test_splits_shared_by_builder_and_names():
    assert SPLITS == ("train", "val", "test")
    assert coco_builder.SPLITS is SPLITS


@pytest.mark.parametrize("dataset", ["industrial", "my_data", "safety"])
@pytest.mark.parametrize("grouping", GROUPINGS)
@pytest.mark.parametrize("split", SPLITS)
def test_round_trip(dataset, grouping, split):
    name = DatasetName(dataset, grouping, split)
    assert name.name == str(name) == f"{dataset}_{grouping}_{split}"
    assert DatasetName.parse(name.name) == name


def test_table_groupings_are_the_valid_ones():
    assert {"individual", "type", SAFETY} <= set(GROUPINGS)
    assert DatasetName.parse("industrial_type_val") == DatasetName("industrial", "type", "val")


@pytest.mark.parametrize("bad", [
    "industrial_safety",         # no split
    "industrial_safety_holdout",  # unknown split
    "industrial_kind_test",       # unknown grouping
    "safety_test",                # no dataset
    "_safety_test",               # empty dataset
    "industrial",
    "",
])
def test_bad_names_refused(bad):
    with pytest.raises(DatasetNameError) as e:
        DatasetName.parse(bad)
    msg = str(e.value)
    assert repr(bad) in msg
    assert all(g in msg for g in GROUPINGS) and all(s in msg for s in SPLITS)


@pytest.mark.parametrize("parts", [("", SAFETY, "test"), ("industrial", "kind", "test"),
                                   ("industrial", SAFETY, "holdout")])
def test_bad_parts_refused(parts):
    with pytest.raises(DatasetNameError, match="valid groupings: .*valid splits"):
        DatasetName(*parts)


def test_of_annotation(tmp_path):
    ann = tmp_path / "industrial" / "annotations" / "type_test.json"
    assert DatasetName.of_annotation(ann) == DatasetName("industrial", "type", "test")
    with pytest.raises(DatasetNameError, match="object_test.json"):
        DatasetName.of_annotation(tmp_path / "industrial" / "annotations" / "object_test.json")


def test_config_names_through_the_helper():
    cfg = load_config(None, ["RISKMAP.DATASET", "my_data", "RISKMAP.GROUPING", "type",
                             "RISKMAP.EVAL_SPLIT", "val"])
    assert dataset_names(cfg) == ("my_data_type_train", "my_data_type_val")
    assert cfg.DATASETS.TRAIN == ("my_data_type_train",)
    assert cfg.DATASETS.TEST == ("my_data_type_val",)


def test_safety_dataset_name():
    assert safety_dataset_name("my_data_individual_val") == "my_data_safety_val"
    assert safety_dataset_name("my_data_safety_test") is None
    with pytest.raises(DatasetNameError, match="'my_data_val'"):
        safety_dataset_name("my_data_val")


def test_config_does_not_import_the_builder():
    code = ("import sys, riskmap.config; "
            "print('riskmap.data.coco_builder' in sys.modules)")
    out = run_python("-c", code, check=True)
    assert out.stdout.strip() == "False"
