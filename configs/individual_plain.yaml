# Paper experiment: Mask R-CNN on the "individual" grouping, on plain images.
_BASE_: "Base-Industrial-MaskRCNN.yaml"
RISKMAP:
  GROUPING: "individual"
  AUGMENT:
    ENABLED: False
