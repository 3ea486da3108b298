"""A sweep's wandb summary run: Table 2 of boxes and of masks (values, intervals, seeds, both
lookups) and the learning curves, in the sweep's group with job type "summary".

``write_summary`` is how a sweep ends (``tools/sweep.py`` on this machine, a SLURM job after the
array, ``make demo``): it writes ``table2.*``, ``table2_mask.*`` and ``curves.*`` into the
sweep folder and logs them into the summary run, which lies in the same ``wandb/`` tree as the
runs' (:func:`riskmap.engine.wandb_writer.wandb_root`), offline without an API key.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pandas as pd
import yaml

from riskmap.engine.run_files import CONFIG_FILE, SWEEP_FILE
from riskmap.engine.training import cpu_kind
from riskmap.engine.wandb_writer import (
    init_summary_run,
    log_table2,
    sweep_wandb_settings,
    wandb_mode,
)
from riskmap.experiments.costmap_table import log_table3
from riskmap.experiments.curves import CurvesError, log_curves, write_curves
from riskmap.experiments.navigation_table import log_table4
from riskmap.experiments.tables.formats import write_tables
from riskmap.experiments.tables.results import Bootstrap

# task -> (wandb key, file name in the sweep folder)
SUMMARY_TABLES = {"bbox": ("table2", "table2.tex"), "segm": ("table2_mask", "table2_mask.tex")}


def table_key(task: str) -> str:
    """The wandb key of Table 2 of ``task`` (``table2``, of masks ``table2_mask``)."""
    return SUMMARY_TABLES[task][0]


def summary_enabled(sweep_dir: str | os.PathLike) -> bool:
    """Whether the sweep's runs log to wandb (RISKMAP.WANDB.ENABLED, MODE not disabled)."""
    w = sweep_wandb_settings(sweep_dir)
    return bool(w["ENABLED"]) and wandb_mode(w["MODE"]) != "disabled"


def precision(kind: str) -> str:
    """"bf16" for :func:`~riskmap.engine.training.cpu_kind`'s "bf16 autocast", else "fp32"."""
    return "bf16" if kind.startswith("bf16") else "fp32"


def sweep_settings(sweep_dir: str | os.PathLike) -> dict:
    """The summary run's config from the sweep's ``sweep.json``: preset, runs, seeds (without
    ``--seeds``: the SEEDs of the runs' config.yaml), the overrides, and how CPU runs train
    on this machine with them (``cpu_kind``: "bf16 autocast" or "float32"; ``precision``:
    bf16 or fp32)."""
    path = Path(sweep_dir) / SWEEP_FILE
    try:
        info = json.loads(path.read_text()) if path.is_file() else {}
    except (OSError, ValueError):
        info = {}
    opts = [str(o) for o in info.get("opts") or []]
    seeds = info.get("seeds")
    if seeds is None:
        found = set()
        for config in sorted(Path(sweep_dir).glob(f"*/{CONFIG_FILE}")):
            try:
                seed = (yaml.safe_load(config.read_text()) or {}).get("SEED")
            except (OSError, yaml.YAMLError, AttributeError):
                continue
            if isinstance(seed, int):
                found.add(seed)
        seeds = sorted(found) or None
    kind = cpu_kind(opts)
    return {"preset": info.get("preset"), "runs": info.get("runs"), "seeds": seeds,
            "opts": opts, "cpu_kind": kind, "precision": precision(kind)}


def log_summary(sweep_dir: str | os.PathLike, frames: dict[str, pd.DataFrame],
                curves: dict | None = None, results: dict[str, pd.DataFrame] | None = None,
                media: dict[str, os.PathLike] | None = None, config: dict | None = None
                ) -> str:
    """Log ``frames`` (wandb key -> Table 2 DataFrame), ``curves`` (:func:`write_curves`'
    paths), ``results`` (``table3`` / ``table4``: their long DataFrames), ``media`` (wandb
    key -> a PNG, or an MP4 logged as ``wandb.Video``) and ``config`` (settings over
    :func:`sweep_settings`' into the run's config) into the sweep's summary run; returns a
    line saying where it went."""
    import wandb

    run = init_summary_run(sweep_dir)
    try:
        run.config.update({**sweep_settings(sweep_dir), **(config or {})},
                          allow_val_change=True)
        for key, frame in frames.items():
            log_table2(run, frame, key)
        if curves is not None:
            log_curves(run, curves["png"], curves["csv"])
        results = results or {}
        if "table3" in results:
            log_table3(run, results["table3"])
        if "table4" in results:
            log_table4(run, results["table4"])
        logged_media = []
        for key, path in (media or {}).items():
            path = Path(path)
            if not path.is_file():
                continue
            item = (wandb.Video(str(path), format=path.suffix.lstrip("."))
                    if path.suffix in (".mp4", ".gif") else wandb.Image(str(path)))
            run.log({key: item})
            logged_media.append(key)
        logged = ", ".join([*frames, *(["curves"] if curves is not None else []), *results,
                            *logged_media])
        return (f"wandb: {logged} logged into summary run {run.id} of group {run.group} "
                f"({run.settings.mode}; files in {Path(run.dir).parent})")
    finally:
        run.finish()


def write_summary(sweep_dir: str | os.PathLike, threads_per_run: int = 1,
                  bootstrap: Bootstrap | None = None, stream=sys.stderr) -> dict:
    """Table 2 of boxes and of masks and the learning curves, written into the sweep folder
    and, where its runs log to wandb, logged into its summary run. Returns
    ``{"tables": {key: write_tables' dict}, "curves": write_curves' dict or None,
    "wandb": the line of log_summary or None}``."""
    sweep_dir = Path(sweep_dir)
    tables = {}
    for task, (key, name) in SUMMARY_TABLES.items():
        tables[key] = write_tables(sweep_dir, sweep_dir / name, bootstrap=bootstrap, task=task)
    print(f"summary: wrote {', '.join(str(t['tex']) for t in tables.values())} "
          "(and .md, .csv)", file=stream)
    try:
        curves = write_curves(sweep_dir, threads_per_run=threads_per_run)
        print(f"summary: wrote {curves['png']}, {curves['csv']}", file=stream)
    except CurvesError as e:
        curves = None
        print(f"summary: no learning curves: {e}", file=stream)
    line = None
    if summary_enabled(sweep_dir):
        line = log_summary(sweep_dir, {k: t["frame"] for k, t in tables.items()}, curves)
        print(line, file=stream)
    return {"tables": tables, "curves": curves, "wandb": line}
