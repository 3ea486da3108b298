# CPU-scale experiment: small Mask R-CNN on the "safety" grouping, without augmentation.
_BASE_: "Base-CPU-Long-MaskRCNN.yaml"
RISKMAP:
  GROUPING: "safety"
  AUGMENT:
    ENABLED: False
