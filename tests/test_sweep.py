"""The sweep through real SLURM (a private single-node cluster), the local executor and --dry-run.

Real parts only: munged + slurmctld + slurmd on localhost, sbatch job arrays, ``scontrol
requeue`` and a USR2 signal in the middle of training, detectron2 training of the CPU preset on a
tiny synthetic dataset.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import time
from pathlib import Path

import pytest
from inprocess import REPO, run_python, run_tool, wait_for
from tiny_runs import offline_runs

from riskmap.config import load_config
from riskmap.data.coco_builder import build_coco
from riskmap.data.synthetic import write_raw_dataset
from riskmap.engine import training
from riskmap.engine.run_files import STAGES, run_names
from riskmap.experiments import sweep

SWEEP = "tools/sweep.py"
# Tiny CPU runs (64 px, 2 + 6 iterations) with a checkpoint every 2 iterations, so a job can be
# interrupted after its first checkpoint of stage "all" and still have iterations left.
TINY = [
    "RISKMAP.HEADS_EPOCHS", "0.5", "RISKMAP.ALL_EPOCHS", "1.5", "SOLVER.IMS_PER_BATCH", "1",
    "SOLVER.CHECKPOINT_PERIOD", "2", "SOLVER.WARMUP_ITERS", "1", "INPUT.MIN_SIZE_TRAIN", "(64,)",
    "INPUT.MAX_SIZE_TRAIN", "64", "INPUT.MIN_SIZE_TEST", "64", "INPUT.MAX_SIZE_TEST", "64",
]
# The SLURM test interrupts a run between its first checkpoint of stage "all" (4 images, so 4
# iterations an epoch) and its end. At 0.15-0.2 s an iteration (bf16 CPU), 6 iterations left
# under a second for that and 40 about 6 s; float32 CPUs run these steps in 0.05-0.1 s, where
# CI lost the race with 80. 240 iterations leave at least 12 s.
TINY_INTERRUPTIBLE = [*TINY, "RISKMAP.ALL_EPOCHS", "60"]


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory) -> Path:
    """A tiny synthetic dataset (64x64 images) under the CPU preset's dataset name."""
    root = tmp_path_factory.mktemp("datasets")
    raw = root / "raw"
    write_raw_dataset(raw, num_images=8, width=64, height=64, seed=0)
    name = load_config(str(REPO / "configs" / "cpu" / "safety_plain.yaml")).RISKMAP.DATASET
    build_coco(raw, root / name, split="4,2,2", seed=0, workers=1)
    return root


def _env(dataset_root: Path, extra: dict | None = None) -> dict:
    env = {**os.environ, "DETECTRON2_DATASETS": str(dataset_root), "WANDB_MODE": "offline"}
    env.update(extra or {})
    return env


def _checkpoints(run_dir: Path) -> list[Path]:
    """The periodic checkpoint of the last stage (``all``) that a resume continues from.

    Read from detectron2's ``last_checkpoint`` tag, which is written after the file: a
    checkpoint file alone may not be tagged yet when the job is interrupted.
    """
    tag = run_dir / STAGES[-1] / "last_checkpoint"
    if not tag.is_file():
        return []
    name = tag.read_text().strip()
    return [tag.parent / name] if name and name != "model_final.pth" else []


def _log_text(run_dir: Path) -> str:
    return "\n".join(p.read_text(errors="replace") for p in sorted(run_dir.rglob("log.txt")))


def _final_iterations(run_dir: Path) -> dict[str, int]:
    """stage -> last iteration + 1 in detectron2's metrics.json of that stage."""
    out = {}
    for metrics in sorted(run_dir.glob("*/metrics.json")):
        its = [json.loads(line).get("iteration") for line in metrics.read_text().splitlines()
               if line.strip().startswith("{")]
        its = [i for i in its if i is not None]
        if its:
            out[metrics.parent.name] = max(its) + 1
    return out


def _diagnostics(folder: Path, env: dict, lines: int = 8) -> str:
    """The queue and each run's files and log tail, for a failure message."""
    queue = subprocess.run(["squeue", "-h", "-o", "%i %T %R"], env=env, capture_output=True,
                           text=True)
    out = [f"squeue: {queue.stdout.strip() or queue.stderr.strip() or '(empty)'}"]
    for name in run_names():
        run = folder / name
        files = sorted(str(p.relative_to(run)) for p in run.rglob("*") if p.is_file()
                       and p.suffix != ".txt") if run.is_dir() else []
        tail = _log_text(run).splitlines()[-lines:] if run.is_dir() else []
        job = run / "job.json"
        if job.is_file():  # submitit's stderr holds what killed a job before its log began
            err = Path(json.loads(job.read_text())["stderr"])
            tail += err.read_text(errors="replace").splitlines()[-lines:] if err.is_file() else []
        out.append(f"--- {name}: {files}\n" + "\n".join(tail))
    return "\n".join(out)


def test_dry_run_prints_configs_and_commands_and_submits_nothing(tmp_path, dataset_root):
    env = _env(dataset_root)
    res = run_tool(SWEEP, "--preset", "cpu", "--name", "dry", "--runs-dir", tmp_path / "runs",
                   "--dry-run", "SOLVER.BASE_LR", "0.0123", env=env, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "preflight (local): every run can start" in res.stdout
    names = run_names()
    assert len(names) == 6
    for name in names:
        assert f"== {name}" in res.stdout
        assert f"configs/cpu/{name}.yaml" in res.stdout
        assert re.search(rf"OUTPUT_DIR \S*runs/dry/{name}\b", res.stdout)
    assert res.stdout.count("--resume") == 6
    assert res.stdout.count("SOLVER.BASE_LR = 0.0123") == 6
    assert res.stdout.count("RISKMAP.WANDB.GROUP = dry") == 6
    # The resolved schedule: full passes over the training images that have annotations.
    for name in names:
        grouping = name.rsplit("_", 1)[0]
        coco = json.loads((dataset_root / "cpu_demo" / "annotations" / f"{grouping}_train.json")
                          .read_text())
        images = len({a["image_id"] for a in coco["annotations"]})
        per_epoch = -(-images // 4)  # ceil over the CPU preset's batch of 4
        block = res.stdout.split(f"== {name}\n")[1].split("\n== ")[0]
        assert f"an epoch is a full pass over the training set ({images} images" in block
        assert f"stage heads: 1 epochs = {per_epoch} iterations, FREEZE_AT 5" in block
        # Stage "all" of the CPU preset keeps res3 and below frozen (RISKMAP.ALL_FREEZE_AT 3).
        assert f"stage all: 6 epochs = {6 * per_epoch} iterations, FREEZE_AT 3" in block
        assert block.count("no gradient clipping") == 2
    assert not (tmp_path / "runs").exists()

    bad = run_tool(SWEEP, "--preset", "cpu", "--dry-run", "--only", "nosuch_run", env=env,
                   cwd=tmp_path)
    assert bad.returncode == 2 and "nosuch_run" in bad.stderr and "safety_aug" in bad.stderr
    bad = run_tool(SWEEP, "--preset", "cpu", "--dry-run", "SOLVER.NO_SUCH_KEY", "1", env=env,
                   cwd=tmp_path)
    assert bad.returncode == 2 and "SOLVER.NO_SUCH_KEY" in bad.stderr
    bad = run_tool(SWEEP, "--preset", "nosuch", "--dry-run", env=env, cwd=tmp_path)
    assert bad.returncode == 2 and "nosuch" in bad.stderr


@pytest.mark.parametrize("native", [True, False])
def test_cpu_presets_turn_bf16_on_only_on_a_native_bf16_cpu(tmp_path, monkeypatch, native):
    """The plan records the choice in each run's overrides (so in its resolved config and the
    dry run); the user's own SOLVER.AMP.ENABLED wins; the paper preset is left alone."""
    monkeypatch.setattr(training, "cpu_has_native_bf16", lambda: native)
    for preset in sweep.CPU_PRESETS:
        plan = sweep.plan_sweep("s", tmp_path, preset, only=["type_aug"])
        spec = plan.runs[0]
        assert ("SOLVER.AMP.ENABLED" in spec.overrides()) is native
        assert sweep.resolved_config(spec).SOLVER.AMP.ENABLED is native
        assert f"SOLVER.AMP.ENABLED = {native}" in sweep.describe_run(
            spec, sweep.resolved_config(spec))
    own = sweep.plan_sweep("s", tmp_path, "cpu", only=["type_aug"],
                           opts=["SOLVER.AMP.ENABLED", str(not native)])
    assert own.runs[0].overrides().count("SOLVER.AMP.ENABLED") == 1
    assert sweep.resolved_config(own.runs[0]).SOLVER.AMP.ENABLED is not native
    paper = sweep.plan_sweep("s", tmp_path, "paper", only=["type_aug"])
    assert "SOLVER.AMP.ENABLED" not in paper.runs[0].overrides()


def test_seeds_plan_distinct_runs(tmp_path, dataset_root):
    plain = sweep.plan_sweep("s", tmp_path, "cpu", only=["type_aug"])
    seeded = sweep.plan_sweep("s", tmp_path, "cpu", only=["type_aug"], seeds=[0, 1, 2],
                              opts=["SOLVER.BASE_LR", "0.01"])
    assert [r.name for r in plain.runs] == ["type_aug"] and "SEED" not in plain.runs[0].opts
    assert [r.name for r in seeded.runs] == ["type_aug", "type_aug_s1", "type_aug_s2"]
    assert seeded.runs[0].output_dir == plain.runs[0].output_dir  # seed 0 keeps its folder
    assert len({r.output_dir for r in seeded.runs}) == 3
    cfgs = sweep.check_configs(seeded)
    for seed, spec in enumerate(seeded.runs):
        cfg = cfgs[spec.name]
        assert cfg.SEED == seed and cfg.OUTPUT_DIR == spec.output_dir
        assert cfg.RISKMAP.RUN_NAME == spec.name and cfg.SOLVER.BASE_LR == 0.01
    assert len(sweep.plan_sweep("s", tmp_path, "cpu", seeds=[0, 1]).runs) == 12
    with pytest.raises(sweep.SweepError, match="SEED"):
        sweep.plan_sweep("s", tmp_path, "cpu", seeds=[0, 1], opts=["SEED", "3"])
    for bad in ("1,1", "0,-1", "a,b", ""):
        with pytest.raises(sweep.SweepError, match="--seeds"):
            sweep.parse_seeds(bad)

    env = _env(dataset_root)
    res = run_tool(SWEEP, "--preset", "cpu", "--name", "dry", "--runs-dir", tmp_path / "runs",
                   "--dry-run", "--seeds", "0,1", "--only", "safety_aug", env=env, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "== safety_aug\n" in res.stdout and "== safety_aug_s1\n" in res.stdout
    assert re.search(r"OUTPUT_DIR \S*runs/dry/safety_aug_s1\b", res.stdout)
    assert "SEED = 0" in res.stdout and "SEED = 1" in res.stdout
    assert "2 runs of sweep" in res.stdout
    bad = run_tool(SWEEP, "--preset", "cpu", "--dry-run", "--seeds", "0,x", env=env, cwd=tmp_path)
    assert bad.returncode == 2 and "--seeds" in bad.stderr and "Traceback" not in bad.stderr


def test_dry_run_prints_the_paper_schedule_without_datasets(tmp_path):
    """The paper preset's schedule needs no dataset; the CPU preset's says it is unknown. The
    preflight then names what is missing and the dry run exits 2."""
    env = _env(tmp_path / "no_datasets")
    # Fresh processes: this one may have registered the datasets of other tests.
    res = run_python(SWEEP, "--dry-run", "--only", "safety_aug", "--runs-dir", tmp_path / "runs",
                     env=env, cwd=tmp_path, timeout=300)
    assert res.returncode == 2, res.stderr
    assert "preflight (" in res.stdout and "nothing submitted" in res.stdout
    assert "safety_aug: datasets: dataset industrial_safety_train is not built" in res.stdout
    assert "safety_aug: weights: " in res.stdout
    sched = res.stdout[res.stdout.index("schedule:"):res.stdout.index("command:")].splitlines()
    assert sched == [
        "schedule: SOLVER.IMS_PER_BATCH 2, RISKMAP.STEPS_PER_EPOCH 1000 iterations per epoch",
        "  stage heads: 10 epochs = 10000 iterations, FREEZE_AT 5, init "
        "https://dl.fbaipublicfiles.com/detectron2/COCO-InstanceSegmentation/"
        "mask_rcnn_R_50_FPN_3x/137849600/model_final_f10217.pkl",
        "    lr 0.001 constant, no warm-up, gradient clipping: L2 norm of all gradients "
        "together <= 5 (full_model)",
        "  stage all: 5 epochs = 5000 iterations, FREEZE_AT 0, init heads/model_final.pth",
        "    lr 0.001 constant, no warm-up, gradient clipping: L2 norm of all gradients "
        "together <= 5 (full_model)",
    ]
    # The config's header comment states the same schedule.
    header = (REPO / "configs" / "Base-Industrial-MaskRCNN.yaml").read_text()
    assert "heads: 10 epochs x 1000 = 10000 iterations, all: 5 epochs x 1000 = 5000" in header
    assert "lr 0.001 constant, no warm-up, gradients clipped to a global L2 norm of 5.0" in header

    res = run_python(SWEEP, "--dry-run", "--preset", "cpu", "--only", "safety_plain",
                     "--runs-dir", tmp_path / "runs", env=env, cwd=tmp_path, timeout=300)
    assert res.returncode == 2, res.stderr
    assert "safety_plain: datasets: dataset cpu_demo_safety_train is not built" in res.stdout
    assert "iterations unknown: training set cpu_demo_safety_train is not registered" in res.stdout
    assert "stage heads: 1 epochs = unknown iterations" in res.stdout
    assert "warm-up min(iterations, 20) iterations" in res.stdout
    assert "Traceback" not in res.stderr


def test_local_cluster_runs_and_rerun_skips_finished(tmp_path, dataset_root):
    """One run; then --seeds 0,1 adds only seed 1; Table 2 from both: mean, std, intervals."""
    env = _env(dataset_root)
    base = ["--cluster", "local", "--preset", "cpu", "--name", "loc", "--runs-dir",
            str(tmp_path / "runs"), "--only", "safety_plain"]
    # Score threshold 0: even a barely trained model detects something, so AP has values.
    opts = [*TINY, "MODEL.ROI_HEADS.SCORE_THRESH_TEST", "0.0"]
    args = [*base, *opts]
    res = run_python(SWEEP, *args, env=env, cwd=tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    folder = tmp_path / "runs" / "loc"
    run = folder / "safety_plain"
    results = json.loads((run / "results.json").read_text())
    assert results["grouping"] == "safety" and results["augment"] is False
    assert "safety_plain: finished" in res.stdout
    assert (folder / "submitit").is_dir()
    # The run's config as trained: the wandb group is the sweep's name (wandb runs offline).
    assert re.search(r"^\s+GROUP: loc$", (run / "config.yaml").read_text(), re.M)
    assert (run / "inference" / "evaldata.npz").is_file()
    # The sweep ends with its summary: tables and curves in its folder, the wandb summary run in
    # the same wandb/ tree as the run's own (one `wandb sync runs/<sweep>/wandb/offline-run-*`).
    assert "summary: wrote" in res.stderr + res.stdout
    assert all((folder / f).is_file() for f in ("table2.csv", "table2_mask.csv", "curves.png"))
    logged = offline_runs(folder)
    assert sorted(logged) == ["summary", "train"] and not (run / "wandb").exists(), logged
    assert logged["summary"][0]["group"] == "loc"
    assert "table2_mask/safety_plain/average/average" in logged["summary"][0]["summary"]

    # Seed 0 is the run above (same folder, skipped); seed 1 trains beside it.
    seeded = [*base, "--seeds", "0,1", *opts]
    res = run_python(SWEEP, *seeded, env=env, cwd=tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "safety_plain: finished" in res.stdout and "skipped" in res.stdout
    assert "safety_plain_s1: started" in res.stdout
    seed1 = folder / "safety_plain_s1"
    assert json.loads((seed1 / "results.json").read_text())["run"] == "safety_plain_s1"
    assert re.search(r"^SEED: 1$", (seed1 / "config.yaml").read_text(), re.M)
    first = [json.loads((r / "heads" / "metrics.json").read_text().splitlines()[0])
             for r in (run, seed1)]
    assert first[0]["total_loss"] != first[1]["total_loss"]  # two distinct trainings
    both = [json.loads((r / "results.json").read_text())["bbox"]["per_class_AP50"]
            for r in (run, seed1)]
    with_values = {c for c, v in both[0].items() if v is not None and both[1][c] is not None}
    assert with_values, both

    table = run_python("tools/make_tables.py", folder, "--quiet", "--bootstrap", "200", env=env,
                       cwd=tmp_path, timeout=300)
    assert table.returncode == 0, table.stderr
    assert "does not match" not in table.stderr and "evaldata" not in table.stderr
    csv = (folder / "table2.csv").read_text().splitlines()
    header = csv[0].split(",")
    rows = [dict(zip(header, line.split(","))) for line in csv[1:]]
    valued = [r for r in rows if r["grouping"] == "safety" and r["plain"] != "\u2013"]
    assert {r["class"] for r in valued if r["section"] == "class"} == set(both[0]) & {
        c for c, v in both[0].items() if v is not None}
    for r in valued:  # every value: an interval; where both seeds have one: mean +- std
        assert r["plain_lo"] != "\u2013" and float(r["plain_lo"]) <= float(r["plain_hi"]), r
        if r["section"] == "average" or r["class"] in with_values:
            assert r["plain_seeds_n"] == "2", r
    assert "\u00b1" in (folder / "table2.md").read_text()

    again = run_python(SWEEP, *seeded, env=env, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert again.stdout.count("skipped") == 2 and "started" not in again.stdout


def test_timeout_signal_reaches_submitits_handler_once():
    """SLURM signals the job and its forked DataLoader workers, maybe more than once: only
    the job's own process may checkpoint and requeue, once."""
    import signal

    from riskmap.experiments.cluster import handle_timeout_signal_once

    calls = []
    previous = signal.signal(signal.SIGUSR2, lambda num, frame: calls.append(num))
    try:
        handle_timeout_signal_once()
        worker = os.fork()
        if worker == 0:  # a forked worker that receives the signal too
            os.kill(os.getpid(), signal.SIGUSR2)
            time.sleep(0.1)
            os._exit(10 + len(calls))
        assert os.waitpid(worker, 0)[1] >> 8 == 10, "the forked worker ran the handler"
        os.kill(os.getpid(), signal.SIGUSR2)
        os.kill(os.getpid(), signal.SIGUSR2)
        time.sleep(0.1)
    finally:
        signal.signal(signal.SIGUSR2, previous)
    assert calls == [signal.SIGUSR2]


def test_slurm_sweep_runs_to_the_end_and_requeued_jobs_resume(tmp_path, dataset_root, slurm):
    env = _env(dataset_root, {"SLURM_CONF": str(slurm.conf)})
    runs_dir = tmp_path / "runs"
    # Three of the six runs: two to interrupt, one that runs straight through (each costs
    # 240 iterations; all six took 112-209 s of the suite).
    names = [*run_names()[:2], run_names()[-1]]
    args = ["--cluster", "slurm", "--preset", "cpu", "--name", "slurmtest", "--runs-dir",
            str(runs_dir), "--only", ",".join(names), "--cpus-per-run", "1", "--mem-gb", "3",
            "--timeout-min", "60", *TINY_INTERRUPTIBLE, "RISKMAP.WANDB.ENABLED", "False"]
    res = run_python(SWEEP, *args, env=env, cwd=tmp_path, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    folder = runs_dir / "slurmtest"
    jobs = {json.loads((folder / n / "job.json").read_text())["run"]:
            json.loads((folder / n / "job.json").read_text()) for n in names}
    assert len({j["job_id"].split("_")[0] for j in jobs.values()}) == 1, "one job array"
    assert "job array" in res.stdout

    # Interrupt two runs after their first checkpoint: SLURM's own requeue (SIGTERM, then
    # SIGKILL) and the preemption/timeout signal that makes submitit call checkpoint().
    # The first two array tasks start together (two cores, one per run).
    requeued, signalled = names[:2]
    interrupt = {
        requeued: ["scontrol", "requeue", jobs[requeued]["job_id"]],
        signalled: ["scancel", "--signal=USR2", jobs[signalled]["job_id"]],
    }

    errors = []
    refused_at: dict[str, float] = {}
    requeued_states = {"PENDING", "REQUEUED", "REQUEUE_HOLD", "REQUEUE_FED"}

    def took_effect(name: str) -> bool:
        """Whether an interruption SLURM refused ("Job can not be altered now") was delivered
        anyway: the job was requeued, or submitit's checkpoint() logged its requeue."""
        state = subprocess.run(["squeue", "-h", "-j", jobs[name]["job_id"], "-o", "%T"],
                               env=env, capture_output=True, text=True).stdout.strip()
        out = Path(jobs[name]["stdout"])
        logged = out.is_file() and f"requeueing run {name}" in out.read_text(errors="replace")
        return state in requeued_states or (name == signalled and logged)

    def interrupt_after_checkpoint():
        for name in list(interrupt):
            stage_all = folder / name / STAGES[-1]
            if name in refused_at:
                # Give a refused but delivered signal time to show before sending another:
                # a second USR2 makes submitit's handler run twice.
                if took_effect(name):
                    del interrupt[name]
                    continue
                if time.monotonic() - refused_at[name] < 3:
                    continue
            if (stage_all / "model_final.pth").is_file():
                raise AssertionError(f"{name} finished stage all before it could be interrupted;"
                                     f" widen TINY_INTERRUPTIBLE\n{_diagnostics(folder, env)}")
            if not _checkpoints(folder / name):
                continue
            try:
                # scancel retries a refused signal ("Job can not be altered now") for up to a
                # minute: cut it short so the other run is still polled and interrupted.
                done = subprocess.run(interrupt[name], env=env, capture_output=True, text=True,
                                      timeout=3)
            except subprocess.TimeoutExpired as e:
                done = subprocess.CompletedProcess(e.cmd, 1, "", f"{e.cmd[0]}: timed out")
            if done.returncode == 0:
                del interrupt[name]
            else:
                errors.append(done.stderr.strip())
                refused_at[name] = time.monotonic()
        return not interrupt

    try:
        wait_for(interrupt_after_checkpoint, 300, f"checkpoints of {requeued} and {signalled}",
                 poll_s=0.1)
    except AssertionError as exc:
        raise AssertionError(f"{exc}; still to interrupt {sorted(interrupt)}, refusals {errors}"
                             f"\n{_diagnostics(folder, env)}\n{slurm.log_tails()}") from None

    # The sweep ends with its summary: one more job, after the array.
    summary_job = re.search(r"^summary: job (\d+) after array", res.stdout, re.M)
    assert summary_job, res.stdout
    ids = [j["job_id"] for j in jobs.values()] + [summary_job.group(1)]

    def queue_empty():
        out = subprocess.run(["squeue", "-h", "-o", "%i", "-j", ",".join(ids)], env=env,
                             capture_output=True, text=True)
        return out.returncode == 0 and not out.stdout.strip()

    wait_for(queue_empty, 420, "the sweep's jobs to leave the queue", poll_s=2)
    status = run_python(SWEEP, "--status", "--name", "slurmtest", "--runs-dir", runs_dir, env=env,
                        cwd=tmp_path)
    assert status.returncode == 0, status.stderr
    for name in names:
        run = folder / name
        assert (run / "results.json").is_file(), (
            f"{name} unfinished:\n{status.stdout}\n{_diagnostics(folder, env, lines=30)}"
            f"\nrefusals {errors}\n{slurm.log_tails()}")
        results = json.loads((run / "results.json").read_text())
        assert results["run"] == name
        assert _final_iterations(run) == {k: v for k, v in results["iterations"].items() if v}
        assert re.search(rf"^{name}\s+finished", status.stdout, re.M), status.stdout

    for name in (requeued, signalled):
        starts = [int(m) for m in re.findall(r"Starting training from iteration (\d+)",
                                             _log_text(folder / name))]
        assert any(s > 0 for s in starts), f"{name} did not resume from a checkpoint: {starts}"
    out = Path(jobs[signalled]["stdout"]).read_text()
    assert f"requeueing run {signalled}" in out, "checkpoint() was not called"

    # The summary job's Table 2 and curves (no wandb summary run: these runs log to no wandb).
    assert (folder / "table2.csv").is_file() and (folder / "table2_mask.csv").is_file(), (
        f"{_diagnostics(folder, env)}\n{slurm.log_tails()}")
    assert (folder / "curves.png").is_file() and not (folder / "wandb").exists()

    again = run_python(SWEEP, *args, env=env, cwd=tmp_path, timeout=120)
    assert again.returncode == 0, again.stderr
    assert again.stdout.count("skipped") == len(names) and "job array" not in again.stdout


def test_a_sweep_name_with_a_folder_is_refused_before_any_work(tmp_path):
    r = run_tool("tools/sweep.py", "--name", "../escaped", "--runs-dir", tmp_path / "runs",
                 "--dry-run")
    assert r.returncode == 2 and "--name '../escaped'" in r.stderr and "--runs-dir" in r.stderr
    assert not (tmp_path / "runs").exists() and not (tmp_path / "escaped").exists()
