# CPU-scale experiment: small Mask R-CNN on the "type" grouping, without augmentation.
_BASE_: "Base-CPU-Long-MaskRCNN.yaml"
RISKMAP:
  GROUPING: "type"
  AUGMENT:
    ENABLED: False
