"""The state of a sweep: its jobs (SLURM's queue, local pids), each run's progress and result.

Reads only: the sweep's ``sweep.json``, each run's ``job.json`` and ``results.json``,
detectron2's ``metrics.json`` of each stage and submitit's result pickles.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import yaml
from tabulate import tabulate

from riskmap.engine.run_files import (
    CONFIG_FILE,
    JOB_FILE,
    METRICS_FILE,
    RESULTS_FILE,
    STAGES,
    SWEEP_FILE,
)
from riskmap.experiments.cluster import relative_path, slurm_states, unfinished_job_state
from riskmap.experiments.sweep.plan import LOG_FOLDER, SweepError


def _read_object(path: Path) -> dict:
    """A JSON object file; SweepError naming it when it does not read as one."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as e:  # ValueError: not JSON, not UTF-8
        raise SweepError(f"{path}: unreadable ({' '.join(str(e).split())[:120]})") from None
    if not isinstance(doc, dict):
        raise SweepError(f"{path}: not a JSON object")
    return doc


def job_record(run_dir: str | os.PathLike) -> dict | None:
    """The sweep's record of the run's last job (``job.json``), None if it was never submitted;
    SweepError naming it when it is damaged."""
    path = Path(run_dir) / JOB_FILE
    if not path.is_file():
        return None
    doc = _read_object(path)
    if not all(isinstance(doc.get(k), str) for k in ("job_id", "cluster", "stdout")):
        raise SweepError(f"{path}: not a job record (job_id, cluster, stdout)")
    return doc


def _last_iteration(path: Path) -> int | None:
    """The highest ``iteration`` among the JSON lines of the file's last 8 KiB, None without one.

    The highest, not the last line's: metrics.json written before lines were kept in iteration
    order has a periodic evaluation's line (an earlier iteration) after the stage's last one.
    """
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 8192))
            lines = f.read().decode(errors="replace").splitlines()
    except OSError:
        return None
    found = None
    for line in lines:
        try:
            it = json.loads(line).get("iteration")
        except (json.JSONDecodeError, AttributeError):
            continue  # the first line may be cut; a line of another shape is no progress
        if isinstance(it, int) and not isinstance(it, bool) and (found is None or it > found):
            found = it
    return found


def _max_iter(stage_dir: Path) -> int | None:
    """SOLVER.MAX_ITER of the stage's ``config.yaml``; None without a readable one."""
    try:
        cfg = yaml.safe_load((stage_dir / CONFIG_FILE).read_text(errors="replace"))
    except (OSError, yaml.YAMLError):
        return None
    solver = cfg.get("SOLVER") if isinstance(cfg, dict) else None
    value = solver.get("MAX_ITER") if isinstance(solver, dict) else None
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def run_progress(output_dir: str | os.PathLike) -> str:
    """The latest stage and iteration, e.g. ``all 120/400`` (from detectron2's metrics.json)."""
    out = ""
    for stage in STAGES:
        stage_dir = Path(output_dir) / stage
        last = _last_iteration(stage_dir / METRICS_FILE)
        if last is not None:
            total = _max_iter(stage_dir)
            out = f"{stage} {last + 1}" + (f"/{total}" if total else "")
    return out


def sweep_status(folder: str | os.PathLike) -> list[dict]:
    """One row per run of the sweep in ``folder``: state, job, progress, AP50, log."""
    folder = Path(folder)
    if not folder.is_dir():
        raise SweepError(f"sweep folder {folder} not found; check --name and --runs-dir, or "
                         "submit the sweep first")
    meta = folder / SWEEP_FILE
    if meta.is_file():
        names = _read_object(meta).get("runs")
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise SweepError(f"{meta}: no list of run names 'runs'; submit the sweep again")
    else:
        names = sorted(p.name for p in folder.iterdir() if p.is_dir() and p.name != LOG_FOLDER)
    if not names:
        raise SweepError(f"{folder} holds no runs; submit the sweep first")
    records = {}
    problems = {}
    for n in names:
        try:
            records[n] = job_record(folder / n)
        except SweepError as e:  # one damaged record: that run's row says so
            records[n], problems[n] = None, str(e)
    live = slurm_states([r["job_id"] for r in records.values() if r and r["cluster"] == "slurm"])
    rows = []
    for name in names:
        run_dir = folder / name
        record = records[name]
        row = {"run": name, "state": "not submitted", "job": "", "progress": run_progress(run_dir),
               "bbox AP50": "", "log": ""}
        if record:
            row["job"] = record["job_id"]
            row["log"] = relative_path(record["stdout"])
        results = run_dir / RESULTS_FILE
        if results.is_file():
            row["state"] = "finished"
            try:
                bbox = _read_object(results).get("bbox")
                ap50 = bbox.get("AP50") if isinstance(bbox, dict) else None
                row["bbox AP50"] = f"{ap50:.1f}" if isinstance(ap50, (int, float)) else ""
            except SweepError as e:
                row["state"] = f"unreadable: {e}"
        elif record:
            row["state"] = unfinished_job_state(record, live)
        if name in problems:
            row["state"] = f"unreadable: {problems[name]}"
        rows.append(row)
    return rows


def format_status(rows: list[dict]) -> str:
    """The status rows as an aligned text table: a header line, dashes, one line per run
    starting with its name; every cell as text, left-aligned (job ids and AP50 included)."""
    return tabulate(rows, headers="keys", tablefmt="simple", disable_numparse=True,
                    stralign="left")
