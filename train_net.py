#!/usr/bin/env python
"""Train and evaluate Mask R-CNN on one class grouping (the paper's experiments).

    python train_net.py --config-file configs/safety_aug.yaml [--num-gpus N] [--resume]
        [--eval-only] [KEY VALUE ...]

Stages "heads" then "all" in OUTPUT_DIR/heads and OUTPUT_DIR/all; results.json in
OUTPUT_DIR at the end (see riskmap.engine.training). Without CUDA, --num-gpus N runs N CPU
processes over gloo.
"""

import sys

from riskmap.utils.cli import fail, run_guarded
from riskmap.utils.warnings_filter import filter_third_party_warnings

# Before detectron2 is imported; at module level, so spawned --num-gpus workers run it too.
filter_third_party_warnings()

from detectron2.engine import default_argument_parser  # noqa: E402

from riskmap.config import ConfigError  # noqa: E402
from riskmap.engine.run_lock import RunLockedError  # noqa: E402
from riskmap.engine.training import launch_training  # noqa: E402
from riskmap.engine.weights import WeightsUnavailableError  # noqa: E402


def cli(argv=None) -> int:
    args = default_argument_parser().parse_args(argv)
    try:
        launch_training(args)
    except (ConfigError, WeightsUnavailableError, RunLockedError) as e:
        return fail(str(e))
    except KeyError as e:  # unknown dataset name: riskmap.data.datasets adds a hint
        return fail(str(e.args[0] if e.args else e))
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(cli))
