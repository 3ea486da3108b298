# Paper experiment: Mask R-CNN on the "safety" grouping, on plain images.
_BASE_: "Base-Industrial-MaskRCNN.yaml"
RISKMAP:
  GROUPING: "safety"
  AUGMENT:
    ENABLED: False
