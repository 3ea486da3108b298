"""Class-weighted classification loss of the box head, for rare classes (e.g. people).

The box head's softmax cross-entropy is weighted per ground-truth class: foreground class c
weighs ``(mean count / count_c) ** power`` (instances of the training set; background 1), so
``power`` 0 is detectron2's loss, 0.5 inverse square-root frequency, 1 inverse frequency. The
rule is the same for every grouping, so none is favoured. Box regression is left as it is.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import torch
from detectron2.layers import cat
from detectron2.modeling.roi_heads.fast_rcnn import FastRCNNOutputLayers
from torch import nn
from torch.nn import functional as F


def class_counts(dataset_dicts: Iterable[dict], num_classes: int) -> list[int]:
    """Instances per 0-based contiguous class id in detectron2 dataset dicts (crowd ones too)."""
    counts = [0] * num_classes
    for d in dataset_dicts:
        for a in d.get("annotations", ()):
            counts[a["category_id"]] += 1
    return counts


def class_weights(counts: Sequence[int], power: float, max_weight: float) -> torch.Tensor:
    """Loss weights of the classes and background (last), as described in the module.

    A class without instances weighs as the rarest present one; every weight is clipped to
    ``[1 / max_weight, max_weight]``.
    """
    n = torch.tensor([float(c) for c in counts])
    present = n[n > 0]
    if not len(present):
        return torch.ones(len(counts) + 1)
    n = torch.where(n > 0, n, present.min())
    w = (present.mean() / n) ** power
    w = w.clamp(1.0 / max_weight, max_weight)
    return torch.cat([w, torch.ones(1)])


class ClassWeightedOutputLayers(FastRCNNOutputLayers):
    """detectron2's box predictor whose ``loss_cls`` weighs each ROI by its class's weight
    (``class_weights``: ``num_classes + 1`` values, background last; mean over the ROIs'
    weights, as ``F.cross_entropy`` with ``weight`` does)."""

    class_weights: torch.Tensor

    def losses(self, predictions, proposals):
        losses = super().losses(predictions, proposals)
        if self.use_sigmoid_ce or not len(proposals):
            return losses
        scores, _ = predictions
        gt_classes = cat([p.gt_classes for p in proposals], dim=0)
        w = self.class_weights.to(device=scores.device, dtype=torch.float32)
        loss = F.cross_entropy(scores.float(), gt_classes, weight=w, reduction="mean")
        losses["loss_cls"] = loss * self.loss_weight.get("loss_cls", 1.0)
        return losses


def use_class_weights(model: nn.Module, weights: torch.Tensor) -> None:
    """Give ``model``'s box predictor (a ``FastRCNNOutputLayers``) the weighted loss, in place:
    same parameters and outputs, so checkpoints and inference do not change."""
    predictor = model.roi_heads.box_predictor
    if not isinstance(predictor, FastRCNNOutputLayers):
        raise TypeError(f"class weights need a FastRCNNOutputLayers box predictor, got "
                        f"{type(predictor).__name__}")
    if len(weights) != predictor.num_classes + 1:
        raise ValueError(f"{len(weights)} class weights for {predictor.num_classes} classes "
                         "and background")
    predictor.__class__ = ClassWeightedOutputLayers
    predictor.class_weights = weights
