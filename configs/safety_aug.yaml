# Paper experiment: Mask R-CNN on the "safety" grouping, with live augmentation.
_BASE_: "Base-Industrial-MaskRCNN.yaml"
RISKMAP:
  GROUPING: "safety"
  AUGMENT:
    ENABLED: True
