#!/usr/bin/env python
r"""Train and evaluate Mask R-CNN on one class grouping (the paper's experiments).

Examples:
    python train_net.py --config-file configs/safety_aug.yaml            # one paper run (GPU)
    python train_net.py --config-file configs/cpu/safety_plain.yaml \
        OUTPUT_DIR runs/try/safety_plain SOLVER.BASE_LR 0.01 RISKMAP.ALL_EPOCHS 2
    python train_net.py --config-file configs/cpu/safety_plain.yaml --resume \
        OUTPUT_DIR runs/try/safety_plain                                 # continue it
    python train_net.py --config-file configs/safety_aug.yaml --eval-only  # evaluate again

Stages "heads" then "all" in OUTPUT_DIR/heads and OUTPUT_DIR/all; results.json in
OUTPUT_DIR at the end (see riskmap.engine.training). Without CUDA, --num-gpus N runs N CPU
processes over gloo. Configs, presets and every key: docs/training.md.
"""

import sys
import textwrap

from riskmap.utils.cli import fail, run_guarded
from riskmap.utils.help_format import HelpFormatter
from riskmap.utils.warnings_filter import filter_third_party_warnings

# Before detectron2 is imported; at module level, so spawned --num-gpus workers run it too.
filter_third_party_warnings()

from detectron2.config import CfgNode, get_cfg  # noqa: E402
from detectron2.engine import default_argument_parser  # noqa: E402

from riskmap.config import ConfigError, add_riskmap_config  # noqa: E402
from riskmap.data.coco_builder import AnnotationFileError  # noqa: E402
from riskmap.engine.run_lock import RunLockedError  # noqa: E402
from riskmap.engine.training import launch_training  # noqa: E402
from riskmap.engine.weights import WeightsUnavailableError  # noqa: E402
from riskmap.utils.image import ImageReadError, worker_message  # noqa: E402

EMPTY = '""'  # how an empty default is written on the command line


def riskmap_keys(node: CfgNode, prefix: str = "RISKMAP") -> list[tuple[str, object]]:
    """(dotted key, default) of every RISKMAP.* key of riskmap.config, in definition order."""
    out = []
    for key, value in node.items():
        if isinstance(value, CfgNode):
            out += riskmap_keys(value, f"{prefix}.{key}")
        else:
            out.append((f"{prefix}.{key}", value))
    return out


def build_parser():
    """detectron2's ``default_argument_parser`` with this project's examples and keys as its
    epilog (detectron2's own epilog shows the script's absolute path and generic examples)."""
    keys = riskmap_keys(add_riskmap_config(get_cfg()).RISKMAP)
    width = max(len(k) for k, _ in keys)
    lines = [f"  {k:{width}s}  {EMPTY if v == '' else v}" for k, v in keys]
    keys_text = textwrap.fill(
        "KEY VALUE overrides take any detectron2 key and the project's RISKMAP.* keys, explained "
        "in docs/training.md (section Configs). Their defaults (riskmap/config.py; the config "
        "files set many of them):", 92)
    epilog = __doc__.split("\n", 2)[2] + "\n" + keys_text + "\n" + "\n".join(lines)
    p = default_argument_parser(epilog=epilog)
    p.description = __doc__.split("\n", 1)[0]
    p.formatter_class = HelpFormatter
    for action in p._actions:
        if action.dest == "opts":
            action.metavar = "KEY VALUE"
            action.help = ("config overrides as space-separated KEY VALUE pairs, e.g. "
                           "SOLVER.BASE_LR 0.01 RISKMAP.GROUPING type")
    return p


def cli(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        launch_training(args)
    except (ConfigError, WeightsUnavailableError, RunLockedError, AnnotationFileError,
            ImageReadError) as e:  # the last two: a dataset damaged since it was built
        return fail(worker_message(e))
    except KeyError as e:  # unknown dataset name: riskmap.data.datasets adds a hint
        return fail(str(e.args[0] if e.args else e))
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(cli, resumable=True))
