# Paper experiment: Mask R-CNN on the "individual" grouping, with live augmentation.
_BASE_: "Base-Industrial-MaskRCNN.yaml"
RISKMAP:
  GROUPING: "individual"
  AUGMENT:
    ENABLED: True
