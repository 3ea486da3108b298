# CPU experiment: small Mask R-CNN on the "individual" grouping, with live augmentation.
_BASE_: "Base-CPU-MaskRCNN.yaml"
RISKMAP:
  GROUPING: "individual"
  AUGMENT:
    ENABLED: True
