# CPU experiment: small Mask R-CNN on the "individual" grouping, on plain images.
_BASE_: "Base-CPU-MaskRCNN.yaml"
RISKMAP:
  GROUPING: "individual"
  AUGMENT:
    ENABLED: False
