"""``build_resnet_fpn_p4_backbone``: a ResNet-FPN whose extra max-pooled level comes from p4.

detectron2's ``build_resnet_fpn_backbone`` always max-pools ``p5`` into ``p6``, so it needs
``res5``. The CPU preset's ResNet-18 stops at ``res4`` (stride 16): ``res5`` holds three
quarters of its parameters (8.4 M of 11.2 M) for a 4x6-pixel map at 128 px input. Here the
top block max-pools ``p4`` into ``p5`` (stride 32), so the RPN still sees four levels
(p2..p5, strides 4..32) and the base weights stay small.
"""

from __future__ import annotations

from detectron2.layers import ShapeSpec
from detectron2.modeling import BACKBONE_REGISTRY
from detectron2.modeling.backbone import FPN
from detectron2.modeling.backbone.fpn import LastLevelMaxPool
from detectron2.modeling.backbone.resnet import build_resnet_backbone


@BACKBONE_REGISTRY.register()
def build_resnet_fpn_p4_backbone(cfg, input_shape: ShapeSpec):
    """ResNet (``MODEL.RESNETS``) + FPN (``MODEL.FPN``) + max-pool of the last FPN level."""
    bottom_up = build_resnet_backbone(cfg, input_shape)
    in_features = cfg.MODEL.FPN.IN_FEATURES
    top = LastLevelMaxPool()
    strides = bottom_up.output_shape()
    # FPN names its levels p<log2(stride)>; the pooled level is the last one's.
    top.in_feature = f"p{int(strides[in_features[-1]].stride).bit_length() - 1}"
    return FPN(bottom_up=bottom_up, in_features=in_features,
               out_channels=cfg.MODEL.FPN.OUT_CHANNELS, norm=cfg.MODEL.FPN.NORM,
               top_block=top, fuse_type=cfg.MODEL.FPN.FUSE_TYPE)
