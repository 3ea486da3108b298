# The paper's set-up (section 4): Mask R-CNN R50-FPN from detectron2's COCO Mask R-CNN
# R50-FPN 3x weights, lr 1e-3, batch 2, momentum 0.9, native 1280x720 images,
# 10 epochs "heads" (ResNet frozen) then 5 epochs "all". The paper trained with matterport's
# Mask R-CNN; where the paper is silent this file follows that library's defaults
# (mrcnn/config.py Config, mrcnn/model.py MaskRCNN.train/compile), each cited below.
# Resolved schedule (tools/sweep.py --dry-run prints it):
#   heads: 10 epochs x 1000 = 10000 iterations, all: 5 epochs x 1000 = 5000 iterations,
#   lr 0.001 constant, no warm-up, gradients clipped to a global L2 norm of 5.0.
# The six experiment files set only RISKMAP.GROUPING and RISKMAP.AUGMENT.ENABLED.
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
    # Set per stage by riskmap.engine.training (heads: 5, all: 0).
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
  # matterport IMAGES_PER_GPU 2 x GPU_COUNT 1; LEARNING_RATE 0.001, LEARNING_MOMENTUM 0.9,
  # WEIGHT_DECAY 0.0001 (the paper's lr and batch are these defaults).
  IMS_PER_BATCH: 2
  BASE_LR: 0.001
  MOMENTUM: 0.9
  WEIGHT_DECAY: 0.0001
  # A constant learning rate in both stages: MaskRCNN.train() compiles keras SGD at
  # LEARNING_RATE and fits with only TensorBoard and ModelCheckpoint callbacks, so there is
  # no LR schedule and no warm-up, in "heads" as in "all".
  STEPS: ()
  WARMUP_ITERS: 0
  # GRADIENT_CLIP_NORM 5.0, given to keras SGD as clipnorm, which (Keras 2) scales all
  # gradients together to a global L2 norm of at most 5.0: "full_model" (riskmap.engine.training).
  CLIP_GRADIENTS:
    ENABLED: True
    CLIP_TYPE: "full_model"
    CLIP_VALUE: 5.0
    NORM_TYPE: 2.0
  # Set per stage from the epochs by riskmap.engine.training.
  MAX_ITER: 1
  CHECKPOINT_PERIOD: 1000
TEST:
  DETECTIONS_PER_IMAGE: 100
RISKMAP:
  DATASET: "industrial"
  # The paper's 10 + 5 epochs of matterport's STEPS_PER_EPOCH 1000 (fit_generator's
  # steps_per_epoch): an epoch is 1000 batches, not a pass over the training set.
  HEADS_EPOCHS: 10.0
  ALL_EPOCHS: 5.0
  STEPS_PER_EPOCH: 1000
# A fixed seed (detectron2's default, -1, draws one per run): a rerun repeats the run's
# sampling, initialisation and augmentation. tools/sweep.py --seeds S,... sets other seeds.
SEED: 0
# "" = runs/<config path below configs/, without .yaml>, e.g. runs/safety_aug.
OUTPUT_DIR: ""
VERSION: 2
