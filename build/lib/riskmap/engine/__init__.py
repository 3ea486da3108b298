"""Engine: two-stage detectron2 training, weights and checkpoints, evaluation (per-class AP50,
both lookups, bootstrap data), the wandb writer, the predictor and the run-folder names.
Builds on ``riskmap.data`` and ``riskmap.modeling``; never imports ``riskmap.experiments``."""
