# Paper experiment: Mask R-CNN on the "type" grouping, with live augmentation.
_BASE_: "Base-Industrial-MaskRCNN.yaml"
RISKMAP:
  GROUPING: "type"
  AUGMENT:
    ENABLED: True
