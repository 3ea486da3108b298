#!/usr/bin/env python
"""The six training runs ({individual,type,safety}_{plain,aug}) as one submitit sweep.

Examples:
    python tools/sweep.py --name paper --partition gpu             # paper scale on SLURM
    python tools/sweep.py --name cpu --preset cpu --cluster local  # tiny CPU runs here
    python tools/sweep.py --name paper --dry-run SOLVER.BASE_LR 0.01
    python tools/sweep.py --name paper --status
    python tools/sweep.py --name cpu --preset cpu --seeds 0,1,2    # each run with three seeds

Runs go to <runs-dir>/<name>/<run>/, submitit's logs to <runs-dir>/<name>/submitit/.
Submitting again skips finished runs and resumes unfinished ones from their last checkpoint.
"""

import argparse
import logging
import sys
from pathlib import Path

from riskmap.utils.atomic import safe_name  # noqa: E402
from riskmap.utils.cli import check_folder, run_guarded  # noqa: E402
from riskmap.utils.help_format import parser  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.experiments import sweep  # noqa: E402
from riskmap.experiments.cluster import (  # noqa: E402
    add_resource_arguments,
    resource_problem,
    resources_from_args,
)
from riskmap.experiments.preflight import preflight, preflight_report  # noqa: E402


def parse_args(argv=None):
    p = parser(__doc__)
    p.add_argument("--cluster", default="auto", choices=sweep.CLUSTERS,
                   help="auto: slurm where sbatch reaches a controller, else local")
    p.add_argument("--name", default=None, help="sweep name = folder and wandb group "
                   "(default: the preset's name)")
    p.add_argument("--preset", default="paper",
                   help="paper|default: configs/<run>.yaml; cpu: configs/cpu/<run>.yaml; "
                   "cpu-long: configs/cpu_long/<run>.yaml; or a folder of <run>.yaml files")
    p.add_argument("--runs-dir", default="runs", help="parent folder of sweeps (default runs/)")
    p.add_argument("--only", action="extend", type=lambda v: [x for x in v.split(",") if x],
                   metavar="NAMES", help="subset of runs, comma-separated or repeated, "
                   "e.g. --only safety_plain,safety_aug")
    p.add_argument("--seeds", default=None, metavar="S,S,...",
                   help="train every run once per seed (config key SEED), e.g. 0,1,2; seed 0 "
                   "keeps the run's folder, seed s goes to <run>_s<s> (default: one run each, "
                   "with the config's SEED: 0 in every preset)")
    add_resource_arguments(p, "run", "default 1; 0 with --preset cpu or cpu-long; >1 uses "
                           "detectron2 launch", "torch threads")
    p.add_argument("--dry-run", action="store_true",
                   help="print each run's config and command, submit nothing")
    p.add_argument("--status", action="store_true", help="print the sweep's status table")
    p.add_argument("opts", nargs=argparse.REMAINDER, metavar="KEY VALUE",
                   help="config overrides for every run, e.g. SOLVER.BASE_LR 0.01")
    args = p.parse_args(argv)
    if args.name is None:
        args.name = Path(args.preset).name if args.preset not in sweep.PRESETS else args.preset
    try:  # the sweep's folder is --runs-dir/<name>: a name with a folder would leave it
        safe_name(args.name, "--name", "--runs-dir")
    except ValueError as e:
        p.error(str(e))
    if args.gpus_per_run is None:
        args.gpus_per_run = 0 if args.preset in ("cpu", "cpu-long") else 1
    if args.only is not None and not args.only:
        p.error("--only names no run; give run names, e.g. --only safety_plain,safety_aug")
    bad = resource_problem(args, "run")
    if bad:
        p.error(bad)
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        if args.status:
            rows = sweep.sweep_status(Path(args.runs_dir) / args.name)
            print(sweep.format_status(rows))
            return 0
        check_folder(args.runs_dir, args.name)  # a file in the way fails now, dry run too
        seeds = sweep.parse_seeds(args.seeds) if args.seeds is not None else None
        plan = sweep.plan_sweep(args.name, args.runs_dir, args.preset, args.only, args.opts,
                                args.gpus_per_run, args.cpus_per_run, seeds=seeds)
        configs = sweep.check_configs(plan)
        cluster = sweep.resolve_cluster(args.cluster)
        findings = preflight(plan.runs, configs, cluster)
        if args.dry_run:
            for spec in plan.runs:
                print(sweep.describe_run(spec, configs[spec.name]))
            print(f"dry run: {len(plan.runs)} runs of sweep {args.name!r}, nothing submitted")
            print(preflight_report(findings, cluster))
            return 2 if findings else 0
        if findings:
            print(f"error: {preflight_report(findings, cluster)}", file=sys.stderr)
            return 2
        res = resources_from_args(args, "run", args.gpus_per_run)
        print(f"sweep {args.name!r}: {len(plan.runs)} runs, preset {args.preset}, "
              f"cluster {cluster}, folder {plan.folder}")
        sweep.submit_sweep(plan, cluster, res)
        rows = sweep.sweep_status(plan.folder)
        print(sweep.format_status(rows))
        if cluster in ("local", "debug"):
            failed = [r["run"] for r in rows if r["run"] in {s.name for s in plan.runs}
                      and r["state"] != "finished"]
            if failed:
                print(f"error: runs not finished: {', '.join(failed)}", file=sys.stderr)
                return 1
        return 0
    except sweep.ClusterError as e:  # SweepError included
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(run_guarded(main, resumable=True))
