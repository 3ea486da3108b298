"""Names inside a run folder and a sweep folder: the one place that spells them.

A sweep folder ``runs/<sweep>/`` holds ``sweep.json`` and one run folder per run, named
``<grouping>_<variant>`` (``_s<seed>`` appended for seeds other than 0). A run folder holds
``job.json`` (the sweep's record of its job), ``results.json`` (written last: the run is
finished), ``log.txt`` and one folder per training stage with detectron2's ``metrics.json``,
``last_checkpoint`` and ``model_final.pth``, plus our ``evaluations.json`` (held-out
evaluations during training).
"""

from __future__ import annotations

import os
from pathlib import Path

from riskmap.classes import load_class_table

HEADS_STAGE = "heads"  # first stage: the ResNet frozen, FPN, RPN and ROI heads train
ALL_STAGE = "all"  # second stage: every layer trains, from the heads' final weights
STAGES = (HEADS_STAGE, ALL_STAGE)  # training stages, in order (paper: heads, then all layers)
FINAL_MODEL = "model_final.pth"  # detectron2's name for a stage's final weights
LAST_CHECKPOINT = "last_checkpoint"  # detectron2's tag of the newest checkpoint of a stage
METRICS_FILE = "metrics.json"  # detectron2's JSON lines per logged iteration (per stage)
EVALUATIONS_FILE = "evaluations.json"  # one JSON line per periodic evaluation (per stage)
RESULTS_FILE = "results.json"  # a run's final evaluation: written once it has finished
JOB_FILE = "job.json"  # the sweep's record of the job that trains the run
SWEEP_FILE = "sweep.json"  # the sweep's own record (cluster, runs)
LOG_FILE = "log.txt"  # detectron2's log of the run (all stages)
# The run's merged config (detectron2's default_setup) and, per stage, that stage's config
# (its SOLVER.MAX_ITER: the planned iterations the sweep status shows).
CONFIG_FILE = "config.yaml"
# Per safety class score thresholds chosen on the validation split
# (tools/choose_operating_points.py; riskmap.engine.operating_points).
OPERATING_POINTS_FILE = "operating_points.json"

# Run-name suffix -> whether the run trains with augmentation (results.json "augment").
VARIANTS = {"plain": False, "aug": True}


def run_name(grouping: str, variant: str) -> str:
    """Run folder name of a grouping and variant ("plain" or "aug"), e.g. ``type_aug``."""
    return f"{grouping}_{variant}"


def run_names() -> list[str]:
    """``<grouping>_<variant>`` for every grouping of the class table and each variant."""
    return [run_name(g, v) for g in load_class_table().names for v in VARIANTS]


def seed_run_name(run: str, seed: int) -> str:
    """Folder of ``run`` trained with ``seed``: ``run`` itself for seed 0, else ``run_s<seed>``."""
    return run if seed == 0 else f"{run}_s{seed}"


def final_weights(run_dir: str | os.PathLike) -> Path | None:
    """The last finished stage's ``model_final.pth`` of a run folder, or None."""
    for stage in reversed(STAGES):
        p = Path(run_dir) / stage / FINAL_MODEL
        if p.is_file():
            return p
    return None


def run_inputs(run_dir: str | os.PathLike) -> list[Path]:
    """The files of a run folder that its readers read (config, results, operating points,
    every stage's config, checkpoints and metrics, the saved predictions): what no command
    may write over with another output."""
    run = Path(run_dir)
    found = [run / CONFIG_FILE, run / RESULTS_FILE, run / OPERATING_POINTS_FILE, run / JOB_FILE]
    for stage in STAGES:
        found += [run / stage / n for n in (CONFIG_FILE, LAST_CHECKPOINT, METRICS_FILE,
                                             EVALUATIONS_FILE)]
        found += sorted((run / stage).glob("*.pth"))
    found += sorted((run / "inference").glob("*"))
    return [p for p in found if p.is_file()]


def check_not_run_input(out: str | os.PathLike, run_dirs, option: str) -> None:
    """ValueError naming ``option`` when ``out`` is one of the :func:`run_inputs` of
    ``run_dirs`` (one folder or several): the command would replace what it reads."""
    dirs = [run_dirs] if isinstance(run_dirs, (str, os.PathLike)) else list(run_dirs)
    target = Path(out).resolve()
    for d in dirs:
        if any(p.resolve() == target for p in run_inputs(d)):
            raise ValueError(f"{option} {out} is a file of the run {d} (what this command "
                             "reads); write the output elsewhere")
