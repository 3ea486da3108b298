# CPU experiment: small Mask R-CNN on the "type" grouping, with live augmentation.
_BASE_: "Base-CPU-MaskRCNN.yaml"
RISKMAP:
  GROUPING: "type"
  AUGMENT:
    ENABLED: True
