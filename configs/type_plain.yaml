# Paper experiment: Mask R-CNN on the "type" grouping, on plain images.
_BASE_: "Base-Industrial-MaskRCNN.yaml"
RISKMAP:
  GROUPING: "type"
  AUGMENT:
    ENABLED: False
