"""The paper's six training runs as one submitit sweep, on SLURM or on this machine.

A sweep is a folder ``<runs_dir>/<sweep>/`` with one fixed run folder per config
(``individual_plain`` ... ``safety_aug``: every grouping of the class table, plain and
augmented) and submitit's logs in ``<runs_dir>/<sweep>/submitit/``. Each run is one submitit
job (on SLURM: one job array for the whole sweep) that trains with ``--resume``: a job that is
requeued (``scontrol requeue``, preemption, node failure) or that times out and is requeued by
:meth:`TrainingJob.checkpoint` continues from the last checkpoint in its run folder.
A run is finished when its ``results.json`` exists; submitting the sweep again skips finished
runs, skips runs whose job is still queued or running, and resumes the others.

``seeds`` (``tools/sweep.py --seeds 0,1,2``) trains every config once per seed: seed 0 in
the run's usual folder, seed s > 0 in ``<run>_s<s>/``, each with ``SEED <s>`` (and
``RISKMAP.RUN_NAME <run>_s<s>``); without ``seeds`` no SEED is set (detectron2's random one).

Presets choose the config folder: ``paper`` (alias ``default``) = ``configs/<run>.yaml``,
``cpu`` = ``configs/cpu/<run>.yaml`` (tiny CPU runs for the demo and the tests); any other
value is taken as a folder holding ``<run>.yaml`` files.
"""

from __future__ import annotations

import datetime
import json
import logging
import os
import pickle
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from riskmap.utils.atomic import write_json

logger = logging.getLogger(__name__)

REPO_ROOT = Path(__file__).resolve().parent.parent
VARIANTS = ("plain", "aug")
PRESETS = {"paper": "configs", "default": "configs", "cpu": "configs/cpu",
           "cpu-long": "configs/cpu_long"}
CLUSTERS = ("auto", "slurm", "local", "debug")
RESULTS_FILE = "results.json"
JOB_FILE = "job.json"
SWEEP_FILE = "sweep.json"
STAGES = ("heads", "all")


class SweepError(ValueError):
    """Bad sweep input (unknown run, missing config, bad option); the message names the fix."""


def seed_run_name(run: str, seed: int) -> str:
    """Folder of ``run`` trained with ``seed``: ``run`` itself for seed 0, else ``run_s<seed>``."""
    return run if seed == 0 else f"{run}_s{seed}"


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


def run_names() -> list[str]:
    """``<grouping>_<variant>`` for every grouping of the class table and each variant."""
    from riskmap.classes import load_class_table

    return [f"{g}_{v}" for g in load_class_table().names for v in VARIANTS]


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

    def command(self) -> str:
        """The equivalent shell command (what the job runs, for logs and ``--dry-run``)."""
        argv = [sys.executable, str(REPO_ROOT / "train_net.py"), *self.train_argv()]
        return shlex.join(_relative(a) for a in argv)

    @property
    def finished(self) -> bool:
        return (Path(self.output_dir) / RESULTS_FILE).is_file()


def _relative(arg: str) -> str:
    """Paths inside the current folder shown relative to it (shorter, machine-independent)."""
    try:
        return str(Path(arg).relative_to(Path.cwd())) if os.path.isabs(arg) else arg
    except ValueError:
        return arg


class TrainingJob:
    """A submitit job training one run; requeued jobs resume from their last checkpoint.

    In the manner of DETR's ``run_with_submitit.py``: ``__call__`` trains, ``checkpoint``
    (called by submitit on timeout or preemption signals) returns a resubmission of the same
    job, which resumes because the run folder is fixed and training always runs with
    ``--resume``.
    """

    def __init__(self, spec: RunSpec):
        self.spec = spec

    def __call__(self) -> dict:
        spec = self.spec
        results = Path(spec.output_dir) / RESULTS_FILE
        if results.is_file():
            # A job requeued just as it finished: nothing left to do.
            return json.loads(results.read_text())
        os.chdir(spec.workdir)
        from riskmap.utils.warnings_filter import filter_third_party_warnings

        filter_third_party_warnings()  # the job process is an entry point of its own
        if spec.cpus:
            import torch

            torch.set_num_threads(spec.cpus)
        from detectron2.engine import default_argument_parser

        from riskmap.engine import training

        args = default_argument_parser().parse_args(spec.train_argv())
        print(f"[sweep {spec.sweep}] run {spec.name}: {spec.command()}", flush=True)
        training.launch_training(args)
        if not results.is_file():
            raise RuntimeError(f"training of {spec.name} ended without writing {results}")
        return json.loads(results.read_text())

    def checkpoint(self):
        import submitit

        # detectron2 saves checkpoints periodically and the new job resumes from the last one.
        print(f"[sweep {self.spec.sweep}] requeueing run {self.spec.name}", flush=True)
        return submitit.helpers.DelayedSubmission(TrainingJob(self.spec))


# -- planning ------------------------------------------------------------------------------------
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
        return self.folder / "submitit"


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
    :func:`seed_run_name`), None: one run per config without a SEED override.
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
    from riskmap.config import load_config

    argv = spec.train_argv()
    return load_config(spec.config_file, argv[argv.index("OUTPUT_DIR"):])


def check_configs(sweep: Sweep) -> dict:
    """Merges every run's config with the overrides; raises :class:`SweepError` naming the run."""
    from riskmap.config import ConfigError

    out = {}
    for spec in sweep.runs:
        try:
            out[spec.name] = resolved_config(spec)
        except ConfigError as e:
            raise SweepError(f"run {spec.name} ({_relative(spec.config_file)}): {e}") from e
    return out


DRY_RUN_KEYS = (
    "SEED",
    "MODEL.DEVICE", "MODEL.WEIGHTS", "MODEL.RESNETS.NORM", "MODEL.FPN.NORM", "DATASETS.TRAIN",
    "DATASETS.TEST", "SOLVER.IMS_PER_BATCH", "SOLVER.BASE_LR", "INPUT.MIN_SIZE_TRAIN",
    "DATALOADER.NUM_WORKERS",
)


def describe_run(spec: RunSpec, cfg=None) -> str:
    """The run's config (file, overrides, the merged key settings and the resolved schedule
    of its stages, see :func:`riskmap.engine.training.describe_schedule`) and its command."""
    lines = [f"== {spec.name}", f"config:   {_relative(spec.config_file)}",
             f"output:   {_relative(spec.output_dir)}",
             f"override: {' '.join(spec.train_argv()[spec.train_argv().index('OUTPUT_DIR'):])}"]
    if cfg is not None:
        for key in DRY_RUN_KEYS:
            node = cfg
            for part in key.split("."):
                node = getattr(node, part, None)
            if node is not None:
                lines.append(f"  {key} = {node}")
        for key, value in sorted(_flatten(cfg.RISKMAP, "RISKMAP").items()):
            lines.append(f"  {key} = {value}")
        from riskmap.engine.training import describe_schedule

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


# -- submission ---------------------------------------------------------------------------------
def resolve_cluster(cluster: str) -> str:
    """``auto``: ``slurm`` where ``sbatch`` exists and a controller answers, else ``local``."""
    if cluster not in CLUSTERS:
        raise SweepError(f"unknown cluster {cluster!r}; use one of {', '.join(CLUSTERS)}")
    if cluster != "auto":
        return cluster
    if shutil.which("sbatch") is None:
        return "local"
    # Debian's slurm-wlm installs sbatch without a cluster; only a reachable one counts.
    ping = subprocess.run(["sinfo", "-h", "-o", "%P"], capture_output=True, text=True, timeout=30)
    return "slurm" if ping.returncode == 0 else "local"


@dataclass
class Resources:
    """Per-run resources; ``None`` leaves SLURM's defaults."""

    gpus_per_run: int = 1
    cpus_per_run: int | None = None
    mem_gb: float | None = None
    timeout_min: int = 24 * 60
    partition: str | None = None
    signal_delay_s: int = 120
    max_parallel: int | None = None
    max_timeouts: int = 30


def make_executor(cluster: str, sweep: Sweep, res: Resources):
    """A submitit executor writing its logs to ``<sweep>/submitit/``."""
    import submitit

    sweep.log_folder.mkdir(parents=True, exist_ok=True)
    # Jobs unpickle riskmap.experiments.sweep.TrainingJob: they must import riskmap from any folder.
    # Local jobs and sbatch (--export=ALL by default) inherit this environment.
    paths = os.environ.get("PYTHONPATH", "").split(os.pathsep)
    if str(REPO_ROOT) not in paths:
        os.environ["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT), *filter(None, paths)])
    # Each timeout requeues and resumes; submitit's default gives up after 3.
    ctor = {"slurm_max_num_timeout": res.max_timeouts} if cluster == "slurm" else {}
    executor = submitit.AutoExecutor(folder=sweep.log_folder, cluster=cluster, **ctor)
    params = dict(
        name=f"riskmap-{sweep.name}",
        timeout_min=res.timeout_min,
        nodes=1,
        tasks_per_node=1,  # multi-GPU runs spawn their workers with detectron2's launch
        gpus_per_node=res.gpus_per_run,
        cpus_per_task=res.cpus_per_run,
        mem_gb=res.mem_gb,
    )
    if cluster == "slurm":
        params.update(
            slurm_partition=res.partition,
            slurm_signal_delay_s=res.signal_delay_s,
            slurm_array_parallelism=res.max_parallel or 256,
        )
    executor.update_parameters(**params)
    return executor


def job_record(spec: RunSpec) -> dict | None:
    path = Path(spec.output_dir) / JOB_FILE
    return json.loads(path.read_text()) if path.is_file() else None


def _write_job_record(spec: RunSpec, job, cluster: str) -> dict:
    record = {
        "run": spec.name, "sweep": spec.sweep, "cluster": cluster, "job_id": str(job.job_id),
        "stdout": str(job.paths.stdout), "stderr": str(job.paths.stderr),
        "submitted": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": spec.command(),
    }
    write_json(Path(spec.output_dir) / JOB_FILE, record, indent=1)
    return record


def slurm_states(job_ids: Sequence[str]) -> dict[str, str]:
    """job id -> state of the jobs SLURM still lists (``squeue``; finished jobs are absent)."""
    if not job_ids or shutil.which("squeue") is None:
        return {}
    res = subprocess.run(
        ["squeue", "-h", "-r", "-t", "all", "-o", "%i %T", "-j", ",".join(job_ids)],
        capture_output=True, text=True,
    )
    states = {}
    for line in res.stdout.splitlines():
        parts = line.split()
        if len(parts) == 2:
            states[parts[0]] = parts[1]
    return states


ACTIVE_STATES = {"PENDING", "RUNNING", "CONFIGURING", "COMPLETING", "REQUEUED", "REQUEUE_FED",
                 "REQUEUE_HOLD", "RESIZING", "SUSPENDED", "SIGNALING", "STAGE_OUT"}


def _pid_alive(job_id: str) -> bool:
    try:
        os.kill(int(job_id), 0)
    except (ValueError, ProcessLookupError, PermissionError):
        return False
    return True


def job_state(record: dict | None, slurm: dict[str, str] | None = None) -> str | None:
    """The live state of a recorded job (``RUNNING``, ``PENDING``...), None if it is gone."""
    if record is None:
        return None
    if record["cluster"] == "slurm":
        states = slurm if slurm is not None else slurm_states([record["job_id"]])
        return states.get(record["job_id"])
    if record["cluster"] == "local":
        return "RUNNING" if _pid_alive(record["job_id"]) else None
    return None


def submit_sweep(sweep: Sweep, cluster: str, res: Resources, stream=sys.stdout) -> list:
    """Submits the unfinished runs that have no live job; returns ``(spec, job)`` pairs.

    On SLURM all runs go into one job array; locally the jobs are started by
    :func:`run_local` (which waits, since local jobs are children of this process).
    """
    sweep.folder.mkdir(parents=True, exist_ok=True)
    write_json(sweep.folder / SWEEP_FILE, {
        "name": sweep.name, "preset": sweep.preset, "cluster": cluster,
        "runs": [s.name for s in sweep.runs], "opts": sweep.opts, "seeds": sweep.seeds,
    }, indent=1)
    todo = []
    records = {s.name: job_record(s) for s in sweep.runs}
    live = slurm_states([r["job_id"] for r in records.values() if r and r["cluster"] == "slurm"])
    for spec in sweep.runs:
        if spec.finished:
            print(f"{spec.name}: finished ({_relative(spec.output_dir)}/{RESULTS_FILE}), skipped",
                  file=stream)
            continue
        state = job_state(records[spec.name], live)
        if state in ACTIVE_STATES or (state and records[spec.name]["cluster"] == "local"):
            job_id = records[spec.name]["job_id"]
            print(f"{spec.name}: job {job_id} is {state}, not submitted again", file=stream)
            continue
        resumed = any((Path(spec.output_dir) / st / "last_checkpoint").is_file() for st in STAGES)
        if resumed:
            print(f"{spec.name}: unfinished, resumes from its last checkpoint", file=stream)
        Path(spec.output_dir).mkdir(parents=True, exist_ok=True)
        todo.append(spec)
    if not todo:
        return []
    if cluster in ("local", "debug"):
        return run_local(sweep, todo, cluster, res, stream=stream)
    executor = make_executor(cluster, sweep, res)
    with executor.batch():
        jobs = [executor.submit(TrainingJob(spec)) for spec in todo]
    for spec, job in zip(todo, jobs):
        record = _write_job_record(spec, job, cluster)
        print(f"{spec.name}: job {job.job_id}  log {_relative(record['stdout'])}", file=stream)
    print(f"submitted {len(jobs)} runs as SLURM job array {jobs[0].job_id.split('_')[0]}; "
          f"logs in {_relative(str(sweep.log_folder))}/; "
          f"status: python tools/sweep.py --name {sweep.name} --status", file=stream)
    return list(zip(todo, jobs))


def run_local(sweep: Sweep, todo: list[RunSpec], cluster: str, res: Resources,
              stream=sys.stdout, poll_s: float = 2.0, report_s: float = 20.0) -> list:
    """Runs the jobs on this machine, ``max_parallel`` at a time, and waits for them.

    ``max_parallel`` defaults to ``cpu_count // cpus_per_run`` (1 when ``cpus_per_run`` is
    unset), so CPU runs do not fight over cores. Prints a progress line every ``report_s``.
    """
    executor = make_executor(cluster, sweep, res)
    if cluster == "debug":
        done = []
        for spec in todo:
            job = executor.submit(TrainingJob(spec))
            _write_job_record(spec, job, cluster)
            print(f"{spec.name}: running in this process", file=stream, flush=True)
            try:
                job.result()
            except Exception as e:
                print(f"{spec.name}: FAILED: {e}", file=stream, flush=True)
            done.append((spec, job))
        return done
    cpus = os.cpu_count() or 1
    parallel = res.max_parallel or (max(1, cpus // res.cpus_per_run) if res.cpus_per_run else 1)
    queue, running, finished = list(todo), [], []
    try:
        _local_loop(executor, queue, running, finished, parallel, stream, poll_s, report_s,
                    cluster)
    except BaseException:
        # Local jobs would outlive this process: stop them; a rerun resumes them.
        for spec, job, _ in running:
            print(f"{spec.name}: interrupted, stopping job {job.job_id}", file=stream, flush=True)
            job.cancel(check=False)
        raise
    return finished


def _local_loop(executor, queue, running, finished, parallel, stream, poll_s, report_s,
                cluster) -> None:
    started = time.monotonic()
    last_report = started
    while queue or running:
        while queue and len(running) < parallel:
            spec = queue.pop(0)
            job = executor.submit(TrainingJob(spec))
            record = _write_job_record(spec, job, cluster)
            print(f"{spec.name}: started (pid {job.job_id}), log {_relative(record['stdout'])}",
                  file=stream, flush=True)
            running.append((spec, job, time.monotonic()))
        time.sleep(poll_s)
        for item in list(running):
            spec, job, t0 = item
            if not job.done():
                continue
            running.remove(item)
            finished.append((spec, job))
            ok = spec.finished and job.exception() is None
            word = "finished" if ok else f"FAILED (see {_relative(str(job.paths.stderr))})"
            print(f"{spec.name}: {word} in {time.monotonic() - t0:.0f} s", file=stream, flush=True)
        if running and time.monotonic() - last_report >= report_s:
            last_report = time.monotonic()
            parts = [f"{s.name} {run_progress(s.output_dir) or 'starting'}" for s, _, _ in running]
            print(f"[{time.monotonic() - started:.0f} s] running: {'; '.join(parts)}; "
                  f"waiting: {len(queue)}, done: {len(finished)}", file=stream, flush=True)


# -- status -------------------------------------------------------------------------------------
def _last_json_line(path: Path) -> dict | None:
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 8192))
            lines = f.read().decode(errors="replace").splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        try:
            return json.loads(line)
        except json.JSONDecodeError:
            continue
    return None


def _max_iter(stage_dir: Path) -> int | None:
    cfg = stage_dir / "config.yaml"
    if not cfg.is_file():
        return None
    for line in cfg.read_text(errors="replace").splitlines():
        if line.strip().startswith("MAX_ITER:"):
            try:
                return int(line.split(":", 1)[1])
            except ValueError:
                return None
    return None


def run_progress(output_dir: str | os.PathLike) -> str:
    """The latest stage and iteration, e.g. ``all 120/400`` (from detectron2's metrics.json)."""
    out = ""
    for stage in STAGES:
        stage_dir = Path(output_dir) / stage
        last = _last_json_line(stage_dir / "metrics.json")
        if last and "iteration" in last:
            total = _max_iter(stage_dir)
            out = f"{stage} {last['iteration'] + 1}" + (f"/{total}" if total else "")
    return out


def _failure(record: dict) -> str | None:
    """The error of a finished submitit job from its result pickle, None if it did not fail."""
    from submitit.core.utils import JobPaths

    log_folder = Path(record["stdout"]).parent
    paths = JobPaths(log_folder, job_id=record["job_id"], task_id=0)
    try:
        with open(paths.result_pickle, "rb") as f:
            outcome, payload = pickle.load(f)
    except (OSError, pickle.UnpicklingError, ValueError, EOFError):
        return None
    if outcome == "error":
        lines = [ln for ln in str(payload).strip().splitlines() if ln.strip()]
        return lines[-1][:120] if lines else "error"
    return None


def sweep_status(folder: str | os.PathLike) -> list[dict]:
    """One row per run of the sweep in ``folder``: state, job, progress, AP50, log."""
    folder = Path(folder)
    meta = folder / SWEEP_FILE
    if meta.is_file():
        names = json.loads(meta.read_text())["runs"]
    else:
        names = sorted(p.name for p in folder.iterdir() if p.is_dir() and p.name != "submitit")
    if not names:
        raise SweepError(f"{folder} holds no runs; submit the sweep first")
    records = {n: job_record(RunSpec(n, folder.name, "", str(folder / n))) for n in names}
    live = slurm_states([r["job_id"] for r in records.values() if r and r["cluster"] == "slurm"])
    rows = []
    for name in names:
        run_dir = folder / name
        record = records[name]
        row = {"run": name, "state": "not submitted", "job": "", "progress": run_progress(run_dir),
               "bbox AP50": "", "log": ""}
        if record:
            row["job"] = record["job_id"]
            row["log"] = _relative(record["stdout"])
        results = run_dir / RESULTS_FILE
        if results.is_file():
            row["state"] = "finished"
            ap50 = json.loads(results.read_text()).get("bbox", {}).get("AP50")
            row["bbox AP50"] = "" if ap50 is None else f"{ap50:.1f}"
        elif record:
            state = job_state(record, live)
            if state:
                row["state"] = state.lower()
            else:
                error = _failure(record)
                row["state"] = f"failed: {error}" if error else "stopped (resubmit to resume)"
        rows.append(row)
    return rows


def format_status(rows: list[dict]) -> str:
    """The status rows as an aligned text table."""
    cols = list(rows[0])
    widths = {c: max(len(c), *(len(str(r[c])) for r in rows)) for c in cols}
    line = lambda r: "  ".join(str(r[c]).ljust(widths[c]) for c in cols).rstrip()
    return "\n".join([line({c: c for c in cols}), line({c: "-" * widths[c] for c in cols}),
                      *(line(r) for r in rows)])
