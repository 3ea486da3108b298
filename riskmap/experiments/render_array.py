"""Rendering one dataset as a submitit job array: task i renders shard i/N into the same folder.

Shard i holds the images k with k mod N == i (:meth:`RenderSettings.shard_images`), so every
task renders into the same ``layout_NNNN/`` folders, and each image lands exactly where a
single-process render puts it, with the same pixels and annotations. A requeued task (SLURM's
requeue, preemption, or the resubmission :meth:`RenderShardJob.checkpoint` returns before a
time limit) skips the images already complete. When every image exists, ``manifest.json``
lists the layouts and images; ``tools/build_coco.py`` reads the folder as it is.

Files: ``<out>/submitit/`` holds submitit's logs and ``render_array.json`` (the dataset's
options and each shard's job), and ``<out>/manifest.json`` the finished dataset.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import sys
from pathlib import Path

from tabulate import tabulate

from riskmap.engine.run_lock import ACTIVE_SLURM_STATES
from riskmap.experiments.cluster import (
    ClusterError,
    LocalTask,
    Resources,
    handle_timeout_signal_once,
    job_state,
    local_parallelism,
    make_executor,
    relative_path,
    run_local_tasks,
    slurm_states,
    unfinished_job_state,
)
from riskmap.render.dataset import is_complete, layout_dir, render_settings, stem_of
from riskmap.render.settings import RenderSettings
from riskmap.utils.atomic import write_json
from riskmap.utils.warnings_filter import filter_third_party_warnings

LOG_FOLDER = "submitit"
ARRAY_FILE = "render_array.json"
MANIFEST_FILE = "manifest.json"
# Options that do not change what is rendered; any other option differing from the folder's
# record would mix two datasets in one folder.
_RUN_ONLY = ("shard", "progress", "threads", "device")


def dataset_options(settings: RenderSettings) -> dict:
    """The options that define the rendered dataset, as JSON values (paths as text)."""
    out = {}
    for f in dataclasses.fields(settings):
        if f.name in _RUN_ONLY or f.name == "out":
            continue
        value = getattr(settings, f.name)
        out[f.name] = str(value) if isinstance(value, Path) else (
            list(value) if isinstance(value, tuple) else value)
    return out


def shard_settings(settings: RenderSettings, shard: int, shards: int,
                   threads: int | None = None) -> RenderSettings:
    """``settings`` for task ``shard`` of ``shards`` (no progress bar: a job writes a log)."""
    return dataclasses.replace(settings, shard=(shard, shards), progress=False,
                               threads=settings.threads if threads is None else threads)


def shard_done(settings: RenderSettings) -> tuple[int, int]:
    """(complete, total) images of the shard that ``settings.shard`` names."""
    mine = settings.shard_images()
    done = sum(is_complete(layout_dir(settings.out, settings.layout_of(k)),
                           stem_of(k, settings.num_images)) for k in mine)
    return done, len(mine)


def write_manifest_if_complete(settings: RenderSettings) -> Path | None:
    """Writes ``<out>/manifest.json`` once every image of the dataset is complete; returns
    its path, or None while images are missing. Layouts and images in render order."""
    whole = dataclasses.replace(settings, shard=(0, 1))
    layouts: dict[int, list[str]] = {}
    for k in whole.shard_images():
        number, stem = whole.layout_of(k), stem_of(k, whole.num_images)
        if not is_complete(layout_dir(whole.out, number), stem):
            return None
        layouts.setdefault(number, []).append(stem)
    manifest = {
        "images": whole.num_images,
        "options": dataset_options(whole),
        "layouts": [{"layout": n, "folder": layout_dir(Path("."), n).name, "images": stems}
                    for n, stems in layouts.items()],
    }
    path = whole.out / MANIFEST_FILE
    if path.is_file() and json.loads(path.read_text()) == manifest:
        return path
    return write_json(path, manifest, indent=1)


class RenderShardJob:
    """A submitit job rendering one shard; requeued, it resumes with the missing images.

    Like :class:`riskmap.experiments.sweep.submit.TrainingJob`: ``__call__`` renders, and
    ``checkpoint`` (called by submitit on timeout or preemption signals) returns the same job,
    which skips the images complete on disk.
    """

    def __init__(self, settings: RenderSettings):
        self.settings = settings

    def __call__(self) -> dict:
        handle_timeout_signal_once()
        filter_third_party_warnings()  # the job process is an entry point of its own
        s = self.settings
        i, n = s.shard
        done, total = shard_done(s)
        print(f"[render] shard {i}/{n} of {s.out}: {done}/{total} images already complete",
              flush=True)

        def logged(stem: str, layout: int, seconds: float) -> None:
            print(f"[render] shard {i}/{n}: rendered image {stem} (layout {layout}) "
                  f"in {seconds:.2f} s", flush=True)

        summary = render_settings(s, on_image=logged)
        print(f"[render] shard {i}/{n}: {len(summary.rendered)} rendered, "
              f"{len(summary.skipped)} already complete", flush=True)
        if write_manifest_if_complete(s):
            print(f"[render] every shard is complete: {s.out / MANIFEST_FILE}", flush=True)
        return {"shard": i, "rendered": len(summary.rendered), "skipped": len(summary.skipped)}

    def checkpoint(self):
        import submitit

        i, n = self.settings.shard
        print(f"[render] requeueing shard {i}/{n}", flush=True)
        return submitit.helpers.DelayedSubmission(RenderShardJob(self.settings))


def _is_live(job: dict, slurm: dict[str, str]) -> bool:
    state = job_state(job, slurm)
    return state in ACTIVE_SLURM_STATES or (state is not None and job["cluster"] == "local")


def _read_record(out: Path) -> dict | None:
    path = out / LOG_FOLDER / ARRAY_FILE
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except ValueError:
        raise ClusterError(f"{path} is not valid JSON; delete it to submit the array "
                           "again (rendered images are kept)") from None


def submit_render_array(settings: RenderSettings, shards: int, cluster: str, res: Resources,
                        stream=sys.stdout) -> list:
    """Submits the shards of ``settings`` that are incomplete and have no live job.

    On SLURM they form one job array (returns at once); locally they run as processes,
    :func:`.cluster.local_parallelism` at a time (waits). Returns ``(shard, job)`` pairs.
    A folder already rendered with other dataset options is refused.
    """
    if shards < 1:
        raise ClusterError(f"--shards must be >= 1, got {shards}")
    # Jobs may start in another folder (sbatch --chdir, a requeue on another node's mount).
    settings = dataclasses.replace(settings, out=settings.out.absolute(), scene=(
        settings.scene.absolute() if settings.scene else None), hdri=(
        settings.hdri.absolute() if settings.hdri else None))
    out = settings.out
    options = dataset_options(settings)
    record = _read_record(out)
    if record is not None and record["options"] != options:
        changed = sorted(k for k in options if record["options"].get(k) != options[k])
        raise ClusterError(
            f"{out} holds a render array with other options ({', '.join(changed)}); repeat "
            f"its command (see {out / LOG_FOLDER / ARRAY_FILE}) or render into a new --out")
    jobs = dict(record["jobs"]) if record else {}
    live = slurm_states([j["job_id"] for j in jobs.values() if j["cluster"] == "slurm"])
    running = {i: j for i, j in jobs.items() if _is_live(j, live)}
    if record is not None and record["shards"] != shards:
        if running:
            raise ClusterError(
                f"{out} is being rendered as {record['shards']} shards (jobs "
                f"{', '.join(j['job_id'] for j in running.values())}); keep --shards "
                f"{record['shards']} or wait for them to end")
        jobs, running = {}, {}  # the images do not depend on the shards: only the jobs do
    threads = res.cpus_per_run or 0
    todo = []
    for i in range(shards):
        s = shard_settings(settings, i, shards, threads)
        done, total = shard_done(s)
        if done == total:
            print(f"shard {i}/{shards}: {total} images complete, skipped", file=stream)
            continue
        if str(i) in running:
            print(f"shard {i}/{shards}: job {running[str(i)]['job_id']} is live, not "
                  "submitted again", file=stream)
            continue
        todo.append(s)
    log_folder = out / LOG_FOLDER

    def write_record() -> None:
        write_json(log_folder / ARRAY_FILE, {
            "shards": shards, "cluster": cluster, "options": options, "jobs": jobs,
            "updated": datetime.datetime.now(datetime.timezone.utc).isoformat(
                timespec="seconds"),
        }, indent=1)

    if not todo:
        # Every image already there (one process rendered them, or an array of other
        # --shards): recorded all the same, so that --status and the local status after
        # this call describe the array asked for instead of finding none.
        if record is None or record["shards"] != shards:
            write_record()
        write_manifest_if_complete(settings)
        return []
    executor = make_executor(cluster, log_folder, f"render-{out.name}", res)

    def save(s: RenderSettings, job) -> str:
        jobs[str(s.shard[0])] = {"cluster": cluster, "job_id": str(job.job_id),
                                 "stdout": str(job.paths.stdout),
                                 "stderr": str(job.paths.stderr)}
        write_record()
        return relative_path(str(job.paths.stdout))

    if cluster in ("local", "debug"):
        def task(s: RenderSettings) -> LocalTask:
            return LocalTask(f"shard {s.shard[0]}/{shards}", RenderShardJob(s),
                             lambda job: save(s, job),
                             lambda: shard_done(s)[0] == shard_done(s)[1],
                             lambda: "{}/{} images".format(*shard_done(s)))

        done = run_local_tasks(executor, [task(s) for s in todo], cluster,
                               local_parallelism(res), stream)
        write_manifest_if_complete(settings)
        return [(t.job.settings.shard[0], job) for t, job in done]
    with executor.batch():
        submitted = [executor.submit(RenderShardJob(s)) for s in todo]
    for s, job in zip(todo, submitted):
        log = save(s, job)
        print(f"shard {s.shard[0]}/{shards}: job {job.job_id}  log {log}", file=stream)
    print(f"submitted {len(submitted)} shards as SLURM job array "
          f"{submitted[0].job_id.split('_')[0]}; logs in {relative_path(str(log_folder))}/; "
          f"status: python tools/render_dataset.py --out {relative_path(str(out))} --status",
          file=stream)
    return [(s.shard[0], job) for s, job in zip(todo, submitted)]


def render_array_status(out: str | Path) -> tuple[list[dict], Path | None]:
    """One row per shard of the render array in ``out`` (state, job, images, log), and the
    manifest's path once every image is complete."""
    out = Path(out)
    record = _read_record(out)
    if record is None:
        raise ClusterError(f"{out} has no render array ({out / LOG_FOLDER / ARRAY_FILE}); "
                           "submit one with --cluster and --shards")
    opts = record["options"]
    settings = RenderSettings(
        out=out, num_images=opts["num_images"], width=opts["width"], height=opts["height"],
        samples=opts["samples"], seed=opts["seed"], images_per_layout=opts["images_per_layout"])
    live = slurm_states([j["job_id"] for j in record["jobs"].values()
                         if j["cluster"] == "slurm"])
    rows = []
    for i in range(record["shards"]):
        done, total = shard_done(shard_settings(settings, i, record["shards"]))
        job = record["jobs"].get(str(i))
        state = "finished" if done == total else (
            unfinished_job_state(job, live) if job else "not submitted")
        rows.append({"shard": f"{i}/{record['shards']}", "state": state,
                     "job": job["job_id"] if job else "", "images": f"{done}/{total}",
                     "log": relative_path(job["stdout"]) if job else ""})
    return rows, write_manifest_if_complete(settings)


def format_render_status(rows: list[dict]) -> str:
    """The shard rows as an aligned text table (one line per shard)."""
    return tabulate(rows, headers="keys", tablefmt="simple", disable_numparse=True,
                    stralign="left")
