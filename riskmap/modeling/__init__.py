"""Model components registered with detectron2 (the CPU preset's ResNet-18 FPN backbone)
and :func:`build_model`, detectron2's model with the CPU ROIAlign kernel of the config."""

from __future__ import annotations

from detectron2.modeling import build_model as build_detectron2_model
from torch import nn

from riskmap.modeling.mask_threshold import use_mask_threshold
from riskmap.modeling.roi_align import use_sparse_roi_align


def build_model(cfg) -> nn.Module:
    """detectron2's ``build_model``; on CPU, with ``RISKMAP.CPU_ROI_ALIGN "sparse"``, its ROI
    poolers use :class:`riskmap.modeling.roi_align.SparseROIAlign` (same outputs, faster);
    its masks are binarized at ``RISKMAP.MASK_THRESHOLD``."""
    model = build_detectron2_model(cfg)
    if cfg.MODEL.DEVICE == "cpu" and cfg.RISKMAP.CPU_ROI_ALIGN == "sparse":
        use_sparse_roi_align(model)
    use_mask_threshold(model, cfg.RISKMAP.MASK_THRESHOLD)
    return model
