"""The sweep's preflight: whether every run can start, checked in seconds before submitting.

For each run of a planned sweep (its merged config):

- ``datasets``: every dataset of DATASETS.TRAIN and DATASETS.TEST is built under
  ``$DETECTRON2_DATASETS`` (the names riskmap registers) and holds images, the training
  sets annotations too;
- ``categories``: each dataset's COCO categories are the class table's classes of its
  grouping, in id order (a dataset built from an older table fails here, not in the job);
- ``weights``: MODEL.WEIGHTS is a file, or a URL that is cached or reachable (the offline
  message of :func:`riskmap.engine.weights.check_weights`);
- ``device``: MODEL.DEVICE cuda has a CUDA GPU here, for the runs this machine trains
  (``--cluster local`` and ``debug``);
- ``lock``: no live job trains into the run folder (:mod:`riskmap.engine.run_lock`) other
  than the sweep's own recorded job (a run whose job is still queued or running is skipped
  by the submission, as before).

Each JSON file, weights file and device is checked once however many runs share it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch

from riskmap.classes import ClassTable, load_class_table
from riskmap.data.datasets import datasets_root, discover
from riskmap.engine import run_lock
from riskmap.engine.run_lock import ACTIVE_SLURM_STATES
from riskmap.engine.weights import WeightsUnavailableError, check_weights
from riskmap.experiments.cluster import job_state, slurm_states
from riskmap.experiments.sweep.status import job_record

LOCAL_CLUSTERS = ("local", "debug")


@dataclass(frozen=True)
class Finding:
    """One failed check: the run, the check's name and what is wrong, with the fix."""

    run: str
    check: str
    message: str

    def __str__(self) -> str:
        return f"{self.run}: {self.check}: {self.message}"


def _coco_summary(json_file: str) -> tuple[int, int, list[str]]:
    """(images, annotations, category names in id order) of a COCO json."""
    data = json.loads(Path(json_file).read_text())
    cats = sorted(data.get("categories", []), key=lambda c: c["id"])
    return len(data.get("images", [])), len(data.get("annotations", [])), [c["name"] for c in cats]


def _dataset_problems(name: str, train: bool, found: dict, table: ClassTable,
                      cache: dict) -> list[tuple[str, str]]:
    info = found.get(name)
    if info is None:
        built = ", ".join(sorted(found)) or "none"
        others = sorted({i["dataset"] for i in found.values()})
        use = (f", or train on a built one: append RISKMAP.DATASET {others[0]} to the command"
               if others else "")
        return [("datasets", f"dataset {name} is not built under {datasets_root()} (built: "
                 f"{built}); build it with tools/build_coco.py or set DETECTRON2_DATASETS{use}")]
    if info["json_file"] not in cache:
        try:
            cache[info["json_file"]] = _coco_summary(info["json_file"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            cache[info["json_file"]] = e
    summary = cache[info["json_file"]]
    if isinstance(summary, Exception):
        return [("datasets", f"{info['json_file']}: unreadable COCO json ({summary}); rebuild "
                 "it with tools/build_coco.py")]
    images, annotations, names = summary
    out = []
    if images == 0 or (train and annotations == 0):
        what = "no images" if images == 0 else "no annotations"
        out.append(("datasets", f"dataset {name} ({info['json_file']}) has {what}; render more "
                    "images or change the split of tools/build_coco.py"))
    expected = list(table.grouping(info["grouping"]).classes)
    if names != expected:
        out.append(("categories", f"dataset {name} has categories {names}, the class table's "
                    f"{info['grouping']} grouping has {expected}; rebuild it with "
                    "tools/build_coco.py from the current datasets/classes.csv"))
    return out


def preflight(runs, configs: dict, cluster: str, table: ClassTable | None = None
              ) -> list[Finding]:
    """Every failed check of the sweep's ``runs`` (RunSpecs; ``configs``: name -> merged cfg);
    empty when every run can start. ``cluster``: the resolved cluster of the submission."""
    table = table or load_class_table()
    found = discover()
    findings: list[Finding] = []
    cache: dict = {}
    weights_seen: dict[str, str | None] = {}
    records = {s.name: job_record(s.output_dir) for s in runs}
    live = slurm_states([r["job_id"] for r in records.values() if r and r["cluster"] == "slurm"])
    for spec in runs:
        cfg = configs[spec.name]
        problems = []
        for names, train in ((cfg.DATASETS.TRAIN, True), (cfg.DATASETS.TEST, False)):
            for name in names:
                problems += _dataset_problems(name, train, found, table, cache)
        weights = cfg.MODEL.WEIGHTS
        if weights not in weights_seen:
            try:
                check_weights(weights)
                weights_seen[weights] = None
            except WeightsUnavailableError as e:
                weights_seen[weights] = str(e)
        if weights_seen[weights]:
            problems.append(("weights", weights_seen[weights]))
        if (cluster in LOCAL_CLUSTERS and str(cfg.MODEL.DEVICE).startswith("cuda")
                and not torch.cuda.is_available()):
            problems.append(("device", f"MODEL.DEVICE {cfg.MODEL.DEVICE} but this machine has "
                             "no CUDA GPU; pass MODEL.DEVICE cpu (or --preset cpu), or submit "
                             "with --cluster slurm to a GPU partition"))
        own_job_live = job_state(records[spec.name], live) in ACTIVE_SLURM_STATES
        holder = None if own_job_live else run_lock.live_holder(spec.output_dir)
        if holder is not None:
            problems.append(("lock", run_lock.locked_message(spec.output_dir, holder)))
        findings += [Finding(spec.name, check, message) for check, message in problems]
    return findings


def preflight_report(findings: list[Finding], cluster: str) -> str:
    """The preflight's findings as printed by ``tools/sweep.py`` (one line per problem)."""
    if not findings:
        return f"preflight ({cluster}): every run can start"
    runs = len({f.run for f in findings})
    lines = [f"preflight ({cluster}): {len(findings)} problem(s) in {runs} run(s), nothing "
             "submitted:"]
    lines += [f"  {f}" for f in findings]
    return "\n".join(lines)
