"""The class-weighted box classification loss (RISKMAP.CLASS_WEIGHT_POWER)."""

import math

import pytest
import torch
from detectron2.layers import ShapeSpec
from detectron2.modeling.roi_heads.fast_rcnn import FastRCNNOutputLayers
from detectron2.structures import Boxes, Instances
from detectron2.utils.events import EventStorage
from inprocess import REPO
from torch.nn import functional as F

from riskmap.config import ConfigError, load_config
from riskmap.modeling.class_weights import (
    ClassWeightedOutputLayers,
    class_counts,
    class_weights,
    use_class_weights,
)

CPU_SAFETY = str(REPO / "configs" / "cpu" / "safety_plain.yaml")


def test_weights_follow_the_power_of_inverse_frequency():
    w = class_weights([100, 400, 25], power=0.5, max_weight=10)
    mean = 175.0
    expected = [math.sqrt(mean / 100), math.sqrt(mean / 400), math.sqrt(mean / 25), 1.0]
    assert torch.allclose(w, torch.tensor(expected))
    assert torch.equal(class_weights([100, 400, 25], 0.0, 10), torch.ones(4))
    # inverse frequency, clipped; an absent class weighs as the rarest present one
    w = class_weights([1000, 10, 0], power=1.0, max_weight=10)
    assert w.tolist() == pytest.approx([0.505, 10.0, 10.0, 1.0])


def test_class_counts_read_contiguous_ids():
    dicts = [{"annotations": [{"category_id": 0}, {"category_id": 2}]},
             {"annotations": [{"category_id": 2}]}, {}]
    assert class_counts(dicts, 3) == [1, 0, 2]


def _predictor(num_classes=3):
    torch.manual_seed(0)
    return FastRCNNOutputLayers(ShapeSpec(channels=8), box2box_transform=_transform(),
                                num_classes=num_classes)


def _transform():
    from detectron2.modeling.box_regression import Box2BoxTransform

    return Box2BoxTransform(weights=(10.0, 10.0, 5.0, 5.0))


def _proposals(gt_classes):
    p = Instances((32, 32))
    n = len(gt_classes)
    p.proposal_boxes = Boxes(torch.tensor([[0.0, 0.0, 10.0, 10.0]] * n))
    p.gt_boxes = Boxes(torch.tensor([[1.0, 1.0, 11.0, 11.0]] * n))
    p.gt_classes = torch.tensor(gt_classes)
    return [p]


def test_weighted_loss_is_the_weighted_mean_and_keeps_box_loss():
    with EventStorage():  # detectron2's loss logs classification stats there
        _check_weighted_loss()


def _check_weighted_loss():
    pred = _predictor()
    x = torch.randn(5, 8)
    gt = [0, 2, 2, 3, 1]          # 3 = background
    proposals = _proposals(gt)
    plain = pred.losses(pred(x), proposals)
    weights = torch.tensor([1.0, 2.0, 4.0, 1.0])
    use_class_weights(_model(pred), weights)
    assert isinstance(pred, ClassWeightedOutputLayers)
    scores, _ = pred(x)
    got = pred.losses((scores, pred(x)[1]), proposals)
    per_roi = F.cross_entropy(scores, torch.tensor(gt), reduction="none")
    w = weights[torch.tensor(gt)]
    assert torch.allclose(got["loss_cls"], (w * per_roi).sum() / w.sum())
    assert not torch.allclose(got["loss_cls"], plain["loss_cls"])
    assert torch.equal(got["loss_box_reg"], plain["loss_box_reg"])
    # equal weights give detectron2's loss
    use_class_weights(_model(pred), torch.ones(4))
    assert torch.allclose(pred.losses(pred(x), proposals)["loss_cls"], plain["loss_cls"])


def test_weights_must_match_the_classes():
    with pytest.raises(ValueError, match="4 class weights for 5 classes"):
        use_class_weights(_model(_predictor(5)), torch.ones(4))
    with pytest.raises(TypeError, match="FastRCNNOutputLayers"):
        use_class_weights(_model(torch.nn.Linear(2, 2)), torch.ones(3))


def _model(pred):
    model = torch.nn.Module()
    model.roi_heads = torch.nn.Module()
    model.roi_heads.box_predictor = pred
    return model


def test_config_keys_are_checked():
    with pytest.raises(ConfigError, match="CLASS_WEIGHT_POWER must be >= 0"):
        load_config(CPU_SAFETY, ["RISKMAP.CLASS_WEIGHT_POWER", "-1"])
    with pytest.raises(ConfigError, match="CLASS_WEIGHT_MAX must be >= 1"):
        load_config(CPU_SAFETY, ["RISKMAP.CLASS_WEIGHT_MAX", "0.5"])
