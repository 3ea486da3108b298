# Small Mask R-CNN for CPU (demo, tests): trains from scratch in minutes on small
# synthetic images. Same schedule shape as the paper (heads, then all) with few epochs.
# The six files beside it set only RISKMAP.GROUPING and RISKMAP.AUGMENT.ENABLED.
_BASE_: "../Base-Industrial-MaskRCNN.yaml"
MODEL:
  DEVICE: "cpu"
  WEIGHTS: ""
  BACKBONE:
    # ResNet up to res4 + FPN with p5 max-pooled from p4 (riskmap/backbone.py): res5 would
    # hold 3/4 of the parameters for a 4x6-pixel map at 128 px, and cost 1.5x the step time.
    NAME: "build_resnet_fpn_p4_backbone"
    FREEZE_AT: 5
  RESNETS:
    # ResNet-18-style basic blocks with GroupNorm: trained from scratch there are no
    # statistics to freeze, and a frozen un-normalized ResNet diverges in stage "heads".
    DEPTH: 18
    RES2_OUT_CHANNELS: 64
    STEM_OUT_CHANNELS: 32
    NORM: "GN"
    OUT_FEATURES: ["res2", "res3", "res4"]
  FPN:
    IN_FEATURES: ["res2", "res3", "res4"]
    OUT_CHANNELS: 64
    NORM: "GN"
  ANCHOR_GENERATOR:
    SIZES: [[16], [32], [64], [128]]
  RPN:
    IN_FEATURES: ["p2", "p3", "p4", "p5"]
    BATCH_SIZE_PER_IMAGE: 128
    PRE_NMS_TOPK_TRAIN: 500
    POST_NMS_TOPK_TRAIN: 200
    PRE_NMS_TOPK_TEST: 300
    POST_NMS_TOPK_TEST: 100
  ROI_HEADS:
    IN_FEATURES: ["p2", "p3", "p4"]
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
  WARMUP_ITERS: 20
  CHECKPOINT_PERIOD: 20
TEST:
  DETECTIONS_PER_IMAGE: 50
  # Evaluate on the held-out split every N iterations over both stages (learning curves,
  # tools/plot_curves.py); 0 = only the final evaluation. Each one costs a test-set pass.
  EVAL_PERIOD: 0
RISKMAP:
  DATASET: "cpu_demo"
  # From scratch a frozen random ResNet has little to offer the heads: a short stage
  # "heads", then most of the budget on every layer (about 11 minutes for the demo's sweep).
  HEADS_EPOCHS: 2.0
  ALL_EPOCHS: 20.0
  WANDB:
    PROJECT: "riskmap-cpu"
