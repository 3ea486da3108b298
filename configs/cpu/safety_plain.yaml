# CPU experiment: small Mask R-CNN on the "safety" grouping, on plain images.
_BASE_: "Base-CPU-MaskRCNN.yaml"
RISKMAP:
  GROUPING: "safety"
  AUGMENT:
    ENABLED: False
