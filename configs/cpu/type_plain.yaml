# CPU experiment: small Mask R-CNN on the "type" grouping, on plain images.
_BASE_: "Base-CPU-MaskRCNN.yaml"
RISKMAP:
  GROUPING: "type"
  AUGMENT:
    ENABLED: False
