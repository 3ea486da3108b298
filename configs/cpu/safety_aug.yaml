# CPU experiment: small Mask R-CNN on the "safety" grouping, with live augmentation.
_BASE_: "Base-CPU-MaskRCNN.yaml"
RISKMAP:
  GROUPING: "safety"
  AUGMENT:
    ENABLED: True
