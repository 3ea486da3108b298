# Small Mask R-CNN for CPU (demo, tests): trains from scratch in minutes on small
# synthetic images. Same schedule shape as the paper (heads, then all) with few epochs.
# The six files beside it set only RISKMAP.GROUPING and RISKMAP.AUGMENT.ENABLED.
_BASE_: "../Base-Industrial-MaskRCNN.yaml"
MODEL:
  DEVICE: "cpu"
  WEIGHTS: ""
  BACKBONE:
    FREEZE_AT: 5
  RESNETS:
    # ResNet-18-style basic blocks with GroupNorm: trained from scratch there are no
    # statistics to freeze, and a frozen un-normalized ResNet diverges in stage "heads".
    DEPTH: 18
    RES2_OUT_CHANNELS: 64
    STEM_OUT_CHANNELS: 32
    NORM: "GN"
  FPN:
    OUT_CHANNELS: 64
    NORM: "GN"
  ANCHOR_GENERATOR:
    SIZES: [[16], [32], [64], [128], [256]]
  RPN:
    BATCH_SIZE_PER_IMAGE: 128
    PRE_NMS_TOPK_TRAIN: 500
    POST_NMS_TOPK_TRAIN: 200
    PRE_NMS_TOPK_TEST: 300
    POST_NMS_TOPK_TEST: 100
  ROI_HEADS:
    BATCH_SIZE_PER_IMAGE: 64
  ROI_BOX_HEAD:
    FC_DIM: 256
    # Fixed bilinear samples per bin: torchvision's CPU ROIAlign backward is slow otherwise.
    POOLER_SAMPLING_RATIO: 2
  ROI_MASK_HEAD:
    NUM_CONV: 2
    CONV_DIM: 64
    POOLER_SAMPLING_RATIO: 2
INPUT:
  MIN_SIZE_TRAIN: (128,)
  MAX_SIZE_TRAIN: 256
  MIN_SIZE_TEST: 128
  MAX_SIZE_TEST: 256
DATALOADER:
  NUM_WORKERS: 1
SOLVER:
  IMS_PER_BATCH: 4
  BASE_LR: 0.02
  # Its own schedule: a warm-up at the start of each stage (from scratch, lr 0.02) and no
  # gradient clipping.
  WARMUP_ITERS: 20
  CLIP_GRADIENTS:
    ENABLED: False
  CHECKPOINT_PERIOD: 20
TEST:
  DETECTIONS_PER_IMAGE: 50
RISKMAP:
  DATASET: "cpu_demo"
  # From scratch a frozen random ResNet has little to offer the heads: a short stage
  # "heads", then most of the budget on every layer (about 11 minutes for the demo's sweep).
  HEADS_EPOCHS: 2.0
  ALL_EPOCHS: 20.0
  # An epoch is a full pass over the (small) training set.
  STEPS_PER_EPOCH: 0
  WANDB:
    PROJECT: "riskmap-cpu"
