# The paper's set-up (section 4): Mask R-CNN R50-FPN from detectron2's COCO Mask R-CNN
# R50-FPN 3x weights, lr 1e-3, batch 2, momentum 0.9, native 1280x720 images,
# 10 epochs "heads" (ResNet frozen) then 5 epochs "all". The six experiment files set
# only RISKMAP.GROUPING and RISKMAP.AUGMENT.ENABLED.
MODEL:
  META_ARCHITECTURE: "GeneralizedRCNN"
  # detectron2.model_zoo.get_checkpoint_url("COCO-InstanceSegmentation/mask_rcnn_R_50_FPN_3x.yaml").
  # Offline: fetch it and pass MODEL.WEIGHTS /path/to/model_final_f10217.pkl.
  WEIGHTS: "https://dl.fbaipublicfiles.com/detectron2/COCO-InstanceSegmentation/mask_rcnn_R_50_FPN_3x/137849600/model_final_f10217.pkl"
  MASK_ON: True
  PIXEL_MEAN: [103.530, 116.280, 123.675]
  PIXEL_STD: [1.0, 1.0, 1.0]
  BACKBONE:
    NAME: "build_resnet_fpn_backbone"
    # Set per stage by riskmap.training (heads: 5, all: 0).
    FREEZE_AT: 5
  RESNETS:
    DEPTH: 50
    OUT_FEATURES: ["res2", "res3", "res4", "res5"]
  FPN:
    IN_FEATURES: ["res2", "res3", "res4", "res5"]
  ANCHOR_GENERATOR:
    SIZES: [[32], [64], [128], [256], [512]]
    ASPECT_RATIOS: [[0.5, 1.0, 2.0]]
  RPN:
    IN_FEATURES: ["p2", "p3", "p4", "p5", "p6"]
    PRE_NMS_TOPK_TRAIN: 2000
    PRE_NMS_TOPK_TEST: 1000
    POST_NMS_TOPK_TRAIN: 1000
    POST_NMS_TOPK_TEST: 1000
  ROI_HEADS:
    NAME: "StandardROIHeads"
    IN_FEATURES: ["p2", "p3", "p4", "p5"]
    # NUM_CLASSES is set from the class table for RISKMAP.GROUPING.
  ROI_BOX_HEAD:
    NAME: "FastRCNNConvFCHead"
    NUM_FC: 2
    POOLER_RESOLUTION: 7
  ROI_MASK_HEAD:
    NAME: "MaskRCNNConvUpsampleHead"
    NUM_CONV: 4
    POOLER_RESOLUTION: 14
INPUT:
  # Native 1280x720: shortest side 720, longest 1280 (no rescaling).
  MIN_SIZE_TRAIN: (720,)
  MAX_SIZE_TRAIN: 1280
  MIN_SIZE_TEST: 720
  MAX_SIZE_TEST: 1280
  # Flips are part of the augmentation (RISKMAP.AUGMENT), not of plain runs.
  RANDOM_FLIP: "none"
  MASK_FORMAT: "bitmask"
DATALOADER:
  NUM_WORKERS: 4
SOLVER:
  IMS_PER_BATCH: 2
  BASE_LR: 0.001
  MOMENTUM: 0.9
  WEIGHT_DECAY: 0.0001
  # Constant learning rate after a short warm-up, as in the paper's schedule.
  STEPS: ()
  WARMUP_ITERS: 100
  # Set per stage from the epochs by riskmap.training.
  MAX_ITER: 1
  CHECKPOINT_PERIOD: 1000
TEST:
  DETECTIONS_PER_IMAGE: 100
RISKMAP:
  DATASET: "industrial"
  HEADS_EPOCHS: 10.0
  ALL_EPOCHS: 5.0
# "" = runs/<config path below configs/, without .yaml>, e.g. runs/safety_aug.
OUTPUT_DIR: ""
VERSION: 2
