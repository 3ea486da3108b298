"""Planning a sweep: presets, run specs, the merged configs and the ``--dry-run`` text.

Nothing here has side effects: :func:`plan_sweep` only names folders and builds
:class:`RunSpec` objects; :mod:`.submit` creates the folders and starts the jobs.
"""

from __future__ import annotations

import os
import shlex
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from riskmap.classes import REPO_ROOT
from riskmap.config import ConfigError, load_config
from riskmap.engine.run_files import RESULTS_FILE, run_names, seed_run_name
from riskmap.engine.training import cpu_amp_opts, describe_schedule
from riskmap.experiments.cluster import ClusterError, relative_path

PRESETS = {"paper": "configs", "default": "configs", "cpu": "configs/cpu",
           "cpu-long": "configs/cpu_long"}
# Presets whose configs train on the CPU with SOLVER.AMP.ENABLED False: the plan turns bf16
# autocast on only where this CPU has it natively (emulated it is 8.5x slower than float32).
CPU_PRESETS = ("cpu", "cpu-long")
LOG_FOLDER = "submitit"  # submitit's logs and pickles, in the sweep folder


class SweepError(ClusterError):
    """Bad sweep input (unknown run, missing config, bad option); the message names the fix."""


def parse_seeds(text: str) -> list[int]:
    """``"0,1,2"`` -> [0, 1, 2]; SweepError for anything but distinct integers >= 0."""
    try:
        seeds = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise SweepError(f"--seeds takes comma-separated integers >= 0, e.g. 0,1,2; got {text!r}"
                         ) from None
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise SweepError(f"--seeds takes distinct integers >= 0, e.g. 0,1,2; got {text!r}")
    return seeds


def preset_dir(preset: str) -> Path:
    """The config folder of ``preset`` (a preset name, or a folder of ``<run>.yaml`` files)."""
    folder = Path(PRESETS.get(preset, preset))
    if not folder.is_absolute():
        folder = (REPO_ROOT / folder) if preset in PRESETS else folder.absolute()
    if not folder.is_dir():
        raise SweepError(
            f"preset {preset!r}: config folder {folder} not found; use one of "
            f"{sorted(PRESETS)} or a folder holding <run>.yaml files"
        )
    return folder


@dataclass
class RunSpec:
    """One run of a sweep: its config, fixed output folder and resources.

    ``num_gpus`` is the number of training processes per run (detectron2 ``launch``; 1 on a
    CPU); ``cpus`` limits torch's threads (None: torch's default); ``workdir`` is the folder
    the job runs in (relative dataset paths such as ``./datasets`` resolve against it).
    """

    name: str
    sweep: str
    config_file: str
    output_dir: str
    opts: list[str] = field(default_factory=list)
    num_gpus: int = 1
    cpus: int | None = None
    workdir: str = "."

    seed: int | None = None

    def train_argv(self) -> list[str]:
        """Arguments for detectron2's ``default_argument_parser`` (always resuming)."""
        return [
            "--config-file", self.config_file,
            "--resume",
            "--num-gpus", str(self.num_gpus),
            # "auto" picks a free port, so several multi-GPU jobs can share a node.
            "--dist-url", "auto",
            "OUTPUT_DIR", self.output_dir,
            "RISKMAP.WANDB.GROUP", self.sweep,
            *self.opts,
        ]

    def overrides(self) -> list[str]:
        """The ``KEY VALUE`` config overrides of :meth:`train_argv` (from ``OUTPUT_DIR`` on)."""
        argv = self.train_argv()
        return argv[argv.index("OUTPUT_DIR"):]

    def command(self) -> str:
        """The equivalent shell command (what the job runs, for logs and ``--dry-run``)."""
        argv = [sys.executable, str(REPO_ROOT / "train_net.py"), *self.train_argv()]
        return shlex.join(relative_path(a) for a in argv)

    @property
    def finished(self) -> bool:
        return (Path(self.output_dir) / RESULTS_FILE).is_file()


@dataclass
class Sweep:
    """A planned sweep: its folder and the runs it holds (``only`` already applied)."""

    name: str
    folder: Path
    preset: str
    runs: list[RunSpec]
    opts: list[str] = field(default_factory=list)  # the overrides common to every run
    seeds: list[int] | None = None

    @property
    def log_folder(self) -> Path:
        return self.folder / LOG_FOLDER


def plan_sweep(
    name: str,
    runs_dir: str | os.PathLike = "runs",
    preset: str = "paper",
    only: Sequence[str] | None = None,
    opts: Sequence[str] = (),
    gpus_per_run: int = 1,
    cpus_per_run: int | None = None,
    seeds: Sequence[int] | None = None,
) -> Sweep:
    """The runs of sweep ``name`` in ``<runs_dir>/<name>/`` (no side effects).

    ``opts`` are ``KEY VALUE`` config overrides given to every run; ``gpus_per_run`` = 0 means
    CPU training (one process); ``seeds``: one run per config and seed (folders
    :func:`~riskmap.engine.run_files.seed_run_name`), None: one run per config without a
    SEED override. A preset of ``CPU_PRESETS`` gets ``SOLVER.AMP.ENABLED True`` in ``opts``
    where this machine's CPU has native bfloat16, unless ``opts`` set it
    (:func:`~riskmap.engine.training.cpu_amp_opts`).
    """
    if not name or "/" in name or name.startswith("."):
        raise SweepError(f"bad sweep name {name!r}: use a plain folder name such as 'paper'")
    if len(opts) % 2:
        raise SweepError(f"config overrides must be KEY VALUE pairs; got {list(opts)}")
    keys = [k for k in opts[::2] if k in ("OUTPUT_DIR", "RISKMAP.WANDB.GROUP")]
    if keys:
        raise SweepError(f"{keys} are set by the sweep (run folder, sweep name); drop them")
    if seeds is not None:
        seeds = list(seeds)
        if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
            raise SweepError(f"seeds must be distinct integers >= 0, got {seeds}")
        keys = [k for k in opts[::2] if k in ("SEED", "RISKMAP.RUN_NAME")]
        if keys:
            raise SweepError(f"{keys} are set per seed by --seeds; drop them")
    if preset in CPU_PRESETS:
        opts = [*opts, *cpu_amp_opts(opts)]
    names = run_names()
    if only:
        unknown = [n for n in only if n not in names]
        if unknown:
            raise SweepError(f"unknown runs {unknown} in --only; valid runs: {', '.join(names)}")
        names = [n for n in names if n in only]
    configs = preset_dir(preset)
    folder = Path(runs_dir).absolute() / name
    runs = []
    for run in names:
        config = configs / f"{run}.yaml"
        if not config.is_file():
            raise SweepError(f"preset {preset!r}: config {config} for run {run!r} not found")
        for seed in seeds if seeds is not None else [None]:
            folder_name = run if seed is None else seed_run_name(run, seed)
            extra = [] if seed is None else ["SEED", str(seed)]
            if seed:
                extra += ["RISKMAP.RUN_NAME", folder_name]
            runs.append(RunSpec(
                name=folder_name, sweep=name, config_file=str(config),
                output_dir=str(folder / folder_name), opts=[*opts, *extra],
                num_gpus=max(1, gpus_per_run), cpus=cpus_per_run, workdir=str(Path.cwd()),
                seed=seed,
            ))
    return Sweep(name=name, folder=folder, preset=preset, runs=runs, opts=list(opts),
                 seeds=seeds)


def resolved_config(spec: RunSpec):
    """The run's merged config as training builds it (validates the file and the overrides)."""
    return load_config(spec.config_file, spec.overrides())


def check_configs(sweep: Sweep) -> dict:
    """Merges every run's config with the overrides; raises :class:`SweepError` naming the run."""
    out = {}
    for spec in sweep.runs:
        try:
            out[spec.name] = resolved_config(spec)
        except ConfigError as e:
            raise SweepError(f"run {spec.name} ({relative_path(spec.config_file)}): {e}") from e
    return out


DRY_RUN_KEYS = (
    "SEED",
    "MODEL.DEVICE", "MODEL.WEIGHTS", "MODEL.RESNETS.NORM", "MODEL.FPN.NORM", "DATASETS.TRAIN",
    "DATASETS.TEST", "SOLVER.IMS_PER_BATCH", "SOLVER.BASE_LR", "SOLVER.AMP.ENABLED",
    "INPUT.MIN_SIZE_TRAIN", "DATALOADER.NUM_WORKERS",
)


def describe_run(spec: RunSpec, cfg=None) -> str:
    """The run's config (file, overrides, the merged key settings and the resolved schedule
    of its stages, see :func:`riskmap.engine.training.describe_schedule`) and its command."""
    lines = [f"== {spec.name}", f"config:   {relative_path(spec.config_file)}",
             f"output:   {relative_path(spec.output_dir)}",
             f"override: {' '.join(spec.overrides())}"]
    if cfg is not None:
        for key in DRY_RUN_KEYS:
            node = cfg
            for part in key.split("."):
                node = getattr(node, part, None)
            if node is not None:
                lines.append(f"  {key} = {node}")
        for key, value in sorted(_flatten(cfg.RISKMAP, "RISKMAP").items()):
            lines.append(f"  {key} = {value}")
        lines.extend(describe_schedule(cfg))
    lines.append(f"command:  {spec.command()}")
    return "\n".join(lines)


def _flatten(node, prefix: str) -> dict:
    out = {}
    for key, value in node.items():
        if hasattr(value, "items"):
            out.update(_flatten(value, f"{prefix}.{key}"))
        else:
            out[f"{prefix}.{key}"] = value
    return out
