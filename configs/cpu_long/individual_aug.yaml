# CPU-scale experiment: small Mask R-CNN on the "individual" grouping, with live augmentation.
_BASE_: "Base-CPU-Long-MaskRCNN.yaml"
RISKMAP:
  GROUPING: "individual"
  AUGMENT:
    ENABLED: True
