"""Submitting a sweep: the submitit job, executors, SLURM job arrays and the local scheduler.

Each run is one :class:`TrainingJob` that trains with ``--resume``, so a requeued job (or the
resubmission that :meth:`TrainingJob.checkpoint` returns on a timeout) continues from the last
checkpoint in its fixed run folder. Each submitted job is recorded in the run's ``job.json``.
"""

from __future__ import annotations

import datetime
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from detectron2.engine import default_argument_parser

from riskmap.engine import training
from riskmap.engine.run_files import JOB_FILE, LAST_CHECKPOINT, RESULTS_FILE, STAGES, SWEEP_FILE
from riskmap.engine.run_lock import ACTIVE_SLURM_STATES
from riskmap.experiments.sweep.plan import RunSpec, Sweep, SweepError, relative_path
from riskmap.experiments.sweep.status import (
    job_record,
    job_state,
    run_progress,
    slurm_states,
)
from riskmap.utils.atomic import write_json
from riskmap.utils.warnings_filter import filter_third_party_warnings

CLUSTERS = ("auto", "slurm", "local", "debug")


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
        filter_third_party_warnings()  # the job process is an entry point of its own
        if spec.cpus:
            torch.set_num_threads(spec.cpus)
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

    # Jobs unpickle riskmap.experiments.sweep.submit.TrainingJob, so they import riskmap from
    # any folder: the project is installed (pip install -e .) in the jobs' environment.
    sweep.log_folder.mkdir(parents=True, exist_ok=True)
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


def write_job_record(spec: RunSpec, job, cluster: str) -> dict:
    """Records the run's submitted job in ``job.json`` (read back by :func:`.status.job_record`)."""
    record = {
        "run": spec.name, "sweep": spec.sweep, "cluster": cluster, "job_id": str(job.job_id),
        "stdout": str(job.paths.stdout), "stderr": str(job.paths.stderr),
        "submitted": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "command": spec.command(),
    }
    write_json(Path(spec.output_dir) / JOB_FILE, record, indent=1)
    return record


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
    records = {s.name: job_record(s.output_dir) for s in sweep.runs}
    live = slurm_states([r["job_id"] for r in records.values() if r and r["cluster"] == "slurm"])
    for spec in sweep.runs:
        if spec.finished:
            print(f"{spec.name}: finished ({relative_path(spec.output_dir)}/{RESULTS_FILE}), "
                  "skipped", file=stream)
            continue
        state = job_state(records[spec.name], live)
        if state in ACTIVE_SLURM_STATES or (state and records[spec.name]["cluster"] == "local"):
            job_id = records[spec.name]["job_id"]
            print(f"{spec.name}: job {job_id} is {state}, not submitted again", file=stream)
            continue
        run_dir = Path(spec.output_dir)
        if any((run_dir / stage / LAST_CHECKPOINT).is_file() for stage in STAGES):
            print(f"{spec.name}: unfinished, resumes from its last checkpoint", file=stream)
        run_dir.mkdir(parents=True, exist_ok=True)
        todo.append(spec)
    if not todo:
        return []
    if cluster in ("local", "debug"):
        return run_local(sweep, todo, cluster, res, stream=stream)
    executor = make_executor(cluster, sweep, res)
    with executor.batch():
        jobs = [executor.submit(TrainingJob(spec)) for spec in todo]
    for spec, job in zip(todo, jobs):
        record = write_job_record(spec, job, cluster)
        print(f"{spec.name}: job {job.job_id}  log {relative_path(record['stdout'])}",
              file=stream)
    print(f"submitted {len(jobs)} runs as SLURM job array {jobs[0].job_id.split('_')[0]}; "
          f"logs in {relative_path(str(sweep.log_folder))}/; "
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
            write_job_record(spec, job, cluster)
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
            record = write_job_record(spec, job, cluster)
            print(f"{spec.name}: started (pid {job.job_id}), log {relative_path(record['stdout'])}",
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
            word = "finished" if ok else f"FAILED (see {relative_path(str(job.paths.stderr))})"
            print(f"{spec.name}: {word} in {time.monotonic() - t0:.0f} s", file=stream, flush=True)
        if running and time.monotonic() - last_report >= report_s:
            last_report = time.monotonic()
            parts = [f"{s.name} {run_progress(s.output_dir) or 'starting'}" for s, _, _ in running]
            print(f"[{time.monotonic() - started:.0f} s] running: {'; '.join(parts)}; "
                  f"waiting: {len(queue)}, done: {len(finished)}", file=stream, flush=True)
