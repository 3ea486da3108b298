# The CPU-scale experiment (`python tools/demo.py --preset cpu-long`): the CPU preset's model
# and recipe on a larger rendered set (1056 renders: 864 training, 192 held out), with the
# budget of about 2 hours on a 2-core machine for the six runs. Only the dataset, the
# epochs, the unweighted loss, the 128 px input, training every layer in stage "all" and
# detectron2's mask threshold differ from configs/cpu/.
_BASE_: "../cpu/Base-CPU-MaskRCNN.yaml"
INPUT:
  # As measured and published (docs/reports.md), like the three keys below: before the CPU
  # preset's 192 px input, frozen res3 and class-weighted loss.
  MIN_SIZE_TRAIN: (128,)
  MIN_SIZE_TEST: 128
RISKMAP:
  DATASET: "cpu_long"
  ALL_FREEZE_AT: 0
  MASK_THRESHOLD: 0.5
  CLASS_WEIGHT_POWER: 0.0
  # 864 training images at batch 4: 216 + 2376 iterations per run.
  HEADS_EPOCHS: 1.0
  ALL_EPOCHS: 11.0
  WANDB:
    PROJECT: "riskmap-cpu-long"
