"""Where submitit jobs run: SLURM, local processes or this process; shared by the training
sweep and the render arrays.

``auto`` picks SLURM where ``sbatch`` reaches a controller, else local processes. SLURM jobs
of one submission form one job array. Local jobs are child processes of the submitting
process, started at most ``parallel`` at a time by :func:`run_local_tasks`, which waits.
"""

from __future__ import annotations

import os
import pickle
import shutil
import signal
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from riskmap.utils.cli import first_number_problem
from riskmap.utils.process import pid_alive, squeue_states

CLUSTERS = ("auto", "slurm", "local", "debug")


class ClusterError(ValueError):
    """A cluster choice or job record that cannot be used; the message says what to do."""


def resolve_cluster(cluster: str) -> str:
    """``auto``: ``slurm`` where ``sbatch`` exists and a controller answers, else ``local``."""
    if cluster not in CLUSTERS:
        raise ClusterError(f"unknown cluster {cluster!r}; use one of {', '.join(CLUSTERS)}")
    if cluster != "auto":
        return cluster
    if shutil.which("sbatch") is None:
        return "local"
    # Debian's slurm-wlm installs sbatch without a cluster; only a reachable one counts.
    ping = subprocess.run(["sinfo", "-h", "-o", "%P"], capture_output=True, text=True, timeout=30)
    return "slurm" if ping.returncode == 0 else "local"


@dataclass
class Resources:
    """Per-job resources; ``None`` leaves SLURM's defaults. ``max_parallel`` caps the jobs
    running at once (SLURM's array parallelism; locally, see :func:`local_parallelism`)."""

    gpus_per_run: int = 1
    cpus_per_run: int | None = None
    mem_gb: float | None = None
    timeout_min: int = 24 * 60
    partition: str | None = None
    signal_delay_s: int = 120
    max_parallel: int | None = None
    max_timeouts: int = 30


def add_resource_arguments(parser, unit: str, gpus_help: str, threads: str) -> None:
    """The resource options of a launcher CLI, per ``unit`` (``run``, ``shard``): --partition,
    --gpus-per-<unit>, --cpus-per-<unit>, --mem-gb, --timeout-min, --max-parallel and
    --signal-delay-s. ``threads`` names what the cores set (e.g. "torch threads")."""
    parser.add_argument("--partition", default=None,
                        help="SLURM partition (default: the cluster's default partition)")
    parser.add_argument(f"--gpus-per-{unit}", type=int, default=None,
                        help=f"GPUs per {unit} ({gpus_help})")
    parser.add_argument(f"--cpus-per-{unit}", type=int, default=None,
                        help=f"CPU cores per {unit} (SLURM cpus-per-task; {threads}; default: "
                             f"none requested, the partition's default, and the {threads} use "
                             "every core)")
    parser.add_argument("--mem-gb", type=float, default=None,
                        help=f"memory per {unit} in GB (default: none requested, the "
                             "partition's default)")
    parser.add_argument("--timeout-min", type=int, default=24 * 60,
                        help="time limit per job in minutes; a timed-out job requeues and resumes "
                             "(default: %(default)s)")
    parser.add_argument("--max-parallel", type=int, default=None,
                        help=f"{unit}s at the same time (local default: cores // "
                             f"cpus-per-{unit}, else 1)")
    parser.add_argument("--signal-delay-s", type=int, default=120,
                        help="SLURM sends USR2 this long before the time limit (checkpoint + "
                             "requeue; default: %(default)s)")


def resource_problem(args, unit: str) -> str | None:
    """What is wrong with :func:`add_resource_arguments`' values (a message naming the
    option), or None: counts >= 1 (GPUs >= 0), memory a finite number > 0, times >= 1 minute
    and >= 0 s."""
    checks = ((f"--gpus-per-{unit}", getattr(args, f"gpus_per_{unit}"), dict(low=0)),
              (f"--cpus-per-{unit}", getattr(args, f"cpus_per_{unit}"), dict(low=1)),
              ("--mem-gb", args.mem_gb, dict(above=0.0)),
              ("--timeout-min", args.timeout_min, dict(low=1)),
              ("--max-parallel", args.max_parallel, dict(low=1)),
              ("--signal-delay-s", args.signal_delay_s, dict(low=0)))
    return first_number_problem(checks)


def resources_from_args(args, unit: str, gpus: int) -> Resources:
    """The :class:`Resources` of :func:`add_resource_arguments`' options, with ``gpus``."""
    return Resources(gpus_per_run=gpus, cpus_per_run=getattr(args, f"cpus_per_{unit}"),
                     mem_gb=args.mem_gb, timeout_min=args.timeout_min,
                     partition=args.partition, signal_delay_s=args.signal_delay_s,
                     max_parallel=args.max_parallel)


def local_parallelism(res: Resources) -> int:
    """Local jobs at once: ``max_parallel``, else cores // ``cpus_per_run`` (1 when unset), so
    CPU jobs do not fight over cores."""
    if res.max_parallel:
        return res.max_parallel
    return max(1, (os.cpu_count() or 1) // res.cpus_per_run) if res.cpus_per_run else 1


def make_executor(cluster: str, log_folder: str | os.PathLike, job_name: str, res: Resources):
    """A submitit executor writing its logs to ``log_folder``."""
    import submitit

    # Jobs unpickle riskmap's job classes, so they import riskmap from any folder: the project
    # is installed (pip install -e .) in the jobs' environment.
    Path(log_folder).mkdir(parents=True, exist_ok=True)
    # Each timeout requeues and resumes; submitit's default gives up after 3.
    ctor = {"slurm_max_num_timeout": res.max_timeouts} if cluster == "slurm" else {}
    executor = submitit.AutoExecutor(folder=log_folder, cluster=cluster, **ctor)
    params = dict(
        name=job_name,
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


def handle_timeout_signal_once() -> None:
    """Lets submitit's timeout/preemption handler (SIGUSR2) run at most once per job process.

    Called first thing in a job. SLURM signals every process of the job step, and processes
    forked from the job (DataLoader workers) inherit submitit's handler: each of them would
    checkpoint and ``scontrol requeue`` too. The second requeue fails on the already requeued
    job (or is killed by it), and SLURM records the job as FAILED instead of requeueing it. So
    the handler runs only in the job's own process, and only once there.
    """
    # submitit's own choice of signal (its SUBMITIT_PREEMPT_SIGNAL, USR2 by default)
    signum = getattr(signal, "SIG" + os.environ.get("SUBMITIT_PREEMPT_SIGNAL", "USR2"), None)
    handler = signal.getsignal(signum) if signum else None
    if not callable(handler):  # no handler installed: the debug executor runs in-process
        return
    owner = os.getpid()

    def handle_once(num, frame):
        if os.getpid() != owner:  # a forked worker: the job's process checkpoints for it
            return
        signal.signal(num, signal.SIG_IGN)
        handler(num, frame)

    signal.signal(signum, handle_once)


def slurm_states(job_ids: Sequence[str]) -> dict[str, str]:
    """job id -> state of the jobs SLURM still lists (``squeue``; finished jobs are absent);
    empty where squeue cannot tell."""
    return squeue_states(job_ids) or {}


def job_state(record: dict | None, slurm: dict[str, str] | None = None) -> str | None:
    """The live state (``RUNNING``, ``PENDING``...) of a job record with ``cluster`` and
    ``job_id`` keys (a local job's id is its pid); None if the job is gone."""
    if record is None:
        return None
    if record["cluster"] == "slurm":
        states = slurm if slurm is not None else slurm_states([record["job_id"]])
        return states.get(record["job_id"])
    if record["cluster"] == "local":
        # A local job's pid is a child of the submitting process: this user's.
        pid = str(record["job_id"])
        return "RUNNING" if pid.isdigit() and pid_alive(int(pid), own=True) else None
    return None


def job_failure(record: dict) -> str | None:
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


def unfinished_job_state(record: dict, slurm: dict[str, str] | None = None) -> str:
    """How a job whose outputs are incomplete stands: its live state in lower case
    (``running``, ``pending``...), ``failed: <error>``, or ``stopped (resubmit to resume)``."""
    state = job_state(record, slurm)
    if state:
        return state.lower()
    error = job_failure(record)
    return f"failed: {error}" if error else "stopped (resubmit to resume)"


@dataclass
class LocalTask:
    """One job for :func:`run_local_tasks`.

    ``job`` is the submitit callable; ``submitted(job)`` records the submitted job and returns
    its log path as printed; ``finished()`` says whether its outputs are complete; and
    ``progress()`` is a short text for the progress lines.
    """

    name: str
    job: object
    submitted: Callable[[object], str]
    finished: Callable[[], bool]
    progress: Callable[[], str]


def run_local_tasks(executor, tasks: list[LocalTask], cluster: str, parallel: int, stream,
                    poll_s: float = 2.0, report_s: float = 20.0) -> list:
    """Runs the tasks on this machine, ``parallel`` at a time, waits for them and returns
    ``(task, job)`` pairs. ``debug`` runs them one by one in this process. Prints a line per
    start and end and a progress line every ``report_s``. Interrupted (Ctrl-C), it stops the
    running jobs, since they would outlive this process; a rerun resumes them."""
    if cluster == "debug":
        done = []
        for task in tasks:
            job = executor.submit(task.job)
            task.submitted(job)
            print(f"{task.name}: running in this process", file=stream, flush=True)
            try:
                job.result()
            except Exception as e:
                print(f"{task.name}: FAILED: {e}", file=stream, flush=True)
            done.append((task, job))
        return done
    queue, running, finished = list(tasks), [], []
    try:
        _local_loop(executor, queue, running, finished, parallel, stream, poll_s, report_s)
    except BaseException:
        for task, job, _ in running:
            print(f"{task.name}: interrupted, stopping job {job.job_id}", file=stream, flush=True)
            job.cancel(check=False)
        raise
    return finished


def _local_loop(executor, queue, running, finished, parallel, stream, poll_s, report_s) -> None:
    started = time.monotonic()
    last_report = started
    while queue or running:
        while queue and len(running) < parallel:
            task = queue.pop(0)
            job = executor.submit(task.job)
            log = task.submitted(job)
            print(f"{task.name}: started (pid {job.job_id}), log {log}", file=stream, flush=True)
            running.append((task, job, time.monotonic()))
        time.sleep(poll_s)
        for item in list(running):
            task, job, t0 = item
            if not job.done():
                continue
            running.remove(item)
            finished.append((task, job))
            ok = task.finished() and job.exception() is None
            word = "finished" if ok else f"FAILED (see {relative_path(str(job.paths.stderr))})"
            print(f"{task.name}: {word} in {time.monotonic() - t0:.0f} s", file=stream, flush=True)
        if running and time.monotonic() - last_report >= report_s:
            last_report = time.monotonic()
            parts = [f"{t.name} {t.progress() or 'starting'}" for t, _, _ in running]
            print(f"[{time.monotonic() - started:.0f} s] running: {'; '.join(parts)}; "
                  f"waiting: {len(queue)}, done: {len(finished)}", file=stream, flush=True)


def relative_path(arg: str) -> str:
    """Paths inside the current folder shown relative to it (shorter, machine-independent)."""
    try:
        return str(Path(arg).relative_to(Path.cwd())) if os.path.isabs(arg) else arg
    except ValueError:
        return arg
