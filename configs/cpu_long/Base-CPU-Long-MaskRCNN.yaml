# The CPU-scale experiment (`python tools/demo.py --preset cpu-long`): the CPU preset's model
# and recipe on a larger rendered set (1056 renders: 864 training, 192 held out), with the
# budget of about 2 hours on a 2-core machine for the six runs. Only the dataset, the
# epochs and the unweighted loss differ from configs/cpu/.
_BASE_: "../cpu/Base-CPU-MaskRCNN.yaml"
RISKMAP:
  DATASET: "cpu_long"
  # As measured and published (docs/reports.md): before the CPU preset's class-weighted loss.
  CLASS_WEIGHT_POWER: 0.0
  # 864 training images at batch 4: 216 + 2376 iterations per run.
  HEADS_EPOCHS: 1.0
  ALL_EPOCHS: 11.0
  WANDB:
    PROJECT: "riskmap-cpu-long"
