"""Render arrays through submitit: 4 shards on a real local SLURM (one task requeued in the
middle of its shard) and as local processes (interrupted, then resumed), each compared with a
single-process render of the same seed. Tiny Cycles renders (96x54 pixels, 4 samples)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from inprocess import run_python, start_python, wait_for
from scenes import RENDER

from riskmap.data import exr
from riskmap.experiments.cluster import job_state
from riskmap.experiments.render_array import ARRAY_FILE, LOG_FOLDER, MANIFEST_FILE
from riskmap.render.dataset import is_complete, layout_dir, stem_of

# 24 images a shard, 0.25-0.5 s each: SLURM's requeue (SIGTERM) takes a second or two to
# reach the task, and with 12 a shard a fast machine finished the shard before it did
NUM, SHARDS = 48, 2
PER_SHARD = NUM // SHARDS
DATASET = ["--num-images", str(NUM), "--images-per-layout", "12", "--seed", "5",
           "--min-objects", "2", "--min-coverage", "0.1", "--resolution", "96x54",
           "--samples", "4", "--no-progress"]
ARRAY = ["--shards", str(SHARDS), "--cpus-per-shard", "1", "--mem-gb", "2",
         "--timeout-min", "30"]


def complete(out: Path) -> list[str]:
    """Stems of the complete images under ``out``."""
    return [stem_of(k, NUM) for k in range(NUM)
            if is_complete(layout_dir(out, k // 12), stem_of(k, NUM))]


def stamps(out: Path, stems) -> dict:
    """(inode, mtime) of every file of ``stems``: a re-rendered image gets new files."""
    got = {}
    for stem in stems:
        raw = layout_dir(out, int(stem) // 12)
        for sub, ext in (("images", "png"), ("index", "exr"), ("depth", "exr"),
                         ("cameras", "json")):
            st = (raw / sub / f"{stem}.{ext}").stat()
            got[(stem, sub)] = (st.st_ino, st.st_mtime_ns)
    return got


def assert_like_reference(out: Path, reference: Path) -> None:
    """Same layouts, ``scene.json`` mappings, cameras and index EXRs as the reference."""
    assert complete(out) == complete(reference) == [stem_of(k, NUM) for k in range(NUM)]
    for k in range(NUM):
        stem, a, b = stem_of(k, NUM), layout_dir(out, k // 12), layout_dir(reference, k // 12)
        assert json.loads((a / "scene.json").read_text()) == json.loads(
            (b / "scene.json").read_text())
        assert json.loads((a / "cameras" / f"{stem}.json").read_text()) == json.loads(
            (b / "cameras" / f"{stem}.json").read_text())
        assert np.array_equal(exr.read_index(a / "index" / f"{stem}.exr"),
                              exr.read_index(b / "index" / f"{stem}.exr")), stem


def rendered_per_stem(out: Path) -> Counter:
    """How often the shard logs report each image as rendered (all jobs, requeues included)."""
    lines = "".join(p.read_text(errors="replace") for p in (out / LOG_FOLDER).glob("*_log.out"))
    return Counter(re.findall(r"rendered image (\d+) ", lines))


def assert_manifest(out: Path) -> None:
    manifest = json.loads((out / MANIFEST_FILE).read_text())
    assert manifest["images"] == NUM and manifest["options"]["seed"] == 5
    assert [lay["folder"] for lay in manifest["layouts"]] == [f"layout_{n:04d}" for n in range(4)]
    assert sum(len(lay["images"]) for lay in manifest["layouts"]) == NUM


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The same dataset rendered by one process (the default, no --cluster)."""
    out = tmp_path_factory.mktemp("reference") / "raw"
    res = run_python(RENDER, "--out", out, *DATASET, "--threads", "1")
    assert res.returncode == 0, res.stderr[-3000:]
    return out


def test_slurm_array_with_a_requeued_task_equals_one_process(tmp_path, reference, slurm):
    out = tmp_path / "raw"
    env = slurm.env
    res = run_python(RENDER, "--out", out, *DATASET, "--cluster", "slurm", *ARRAY, env=env,
                     timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "job array" in res.stdout
    record = json.loads((out / LOG_FOLDER / ARRAY_FILE).read_text())
    jobs = {int(i): j for i, j in record["jobs"].items()}
    assert sorted(jobs) == list(range(SHARDS))
    assert len({j["job_id"].split("_")[0] for j in jobs.values()}) == 1, "one job array"

    # Requeue shard 1 once it has rendered an image (SIGTERM, then SIGKILL after KillWait).
    victim = 1
    mine = [stem_of(k, NUM) for k in range(victim, NUM, SHARDS)]
    wait_for(lambda: any(s in complete(out) for s in mine), 300, f"shard {victim}'s first image")
    before = [s for s in complete(out) if s in mine]
    early = complete(out)
    kept = stamps(out, early)
    refused = []

    def requeued() -> bool:
        done = subprocess.run(["scontrol", "requeue", jobs[victim]["job_id"]], env=env,
                              capture_output=True, text=True)
        refused.append(done.stderr.strip()) if done.returncode else None
        return done.returncode == 0

    wait_for(requeued, 30, f"scontrol requeue of shard {victim}", poll_s=1)
    assert len(before) < len(mine), f"shard {victim} finished before it could be requeued"

    ids = ",".join(j["job_id"] for j in jobs.values())

    def queue_empty() -> bool:
        q = subprocess.run(["squeue", "-h", "-o", "%i", "-j", ids], env=env, capture_output=True,
                           text=True)
        return q.returncode == 0 and not q.stdout.strip()

    wait_for(queue_empty, 420, "the render array to leave the queue", poll_s=1)
    status = run_python(RENDER, "--out", out, "--status", env=env)
    log = Path(jobs[victim]["stdout"]).read_text(errors="replace")
    assert status.returncode == 0, status.stderr
    assert f"{SHARDS}/{SHARDS} shards finished; manifest:" in status.stdout, (
        f"{status.stdout}\nrefusals {refused}\n{log[-3000:]}\n{slurm.log_tails()}")
    assert_manifest(out)
    assert_like_reference(out, reference)
    # The requeued task resumed mid-shard: its images from before stayed, none was redone.
    starts = [int(n) for n in re.findall(
        rf"shard {victim}/{SHARDS} of .*: (\d+)/{PER_SHARD} images", log)]
    assert len(starts) == 2 and 0 < starts[1] < PER_SHARD, starts
    assert stamps(out, early) == kept, "an image complete before the requeue was rewritten"
    counts = rendered_per_stem(out)
    assert sorted(counts) == [stem_of(k, NUM) for k in range(NUM)]
    assert set(counts.values()) == {1}, {s: n for s, n in counts.items() if n > 1}

    again = run_python(RENDER, "--out", out, *DATASET, "--cluster", "slurm", *ARRAY, env=env,
                       timeout=120)
    assert again.returncode == 0, again.stderr
    assert again.stdout.count("complete, skipped") == SHARDS and "job array" not in again.stdout


def test_local_array_interrupted_then_resumed_equals_one_process(tmp_path, reference):
    out = tmp_path / "raw"
    args = ["--out", out, *DATASET, "--cluster", "local", *ARRAY]
    # Two cores, one per shard: two tasks at a time. Ctrl-C the launcher mid-way.
    # As from a terminal: SIGINT at its default even where this run inherited it ignored (a
    # shell without job control starts background commands so, and children keep it).
    proc = start_python(RENDER, *args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                        text=True, start_new_session=True,
                        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    wait_for(lambda: len(complete(out)) >= 4 or proc.poll() is not None, 300, "four images")
    os.kill(proc.pid, signal.SIGINT)
    first = proc.communicate(timeout=120)[0]
    assert proc.returncode != 0, f"the launcher finished before it was interrupted:\n{first}"
    assert "interrupted, stopping job" in first, first
    partial = complete(out)
    assert 4 <= len(partial) < NUM
    kept = stamps(out, partial)
    record = json.loads((out / LOG_FOLDER / ARRAY_FILE).read_text())
    stopped = [j for j in record["jobs"].values() if job_state(j) is not None]
    wait_for(lambda: not any(job_state(j) for j in stopped), 60, "the stopped jobs to exit")
    res = run_python(RENDER, *args)
    assert res.returncode == 0, first + res.stdout + res.stderr
    assert "every shard finished; manifest:" in res.stdout
    assert_manifest(out)
    assert_like_reference(out, reference)
    assert stamps(out, partial) == kept, "an image complete before the interruption was rewritten"
    counts = rendered_per_stem(out)
    assert sorted(counts) == [stem_of(k, NUM) for k in range(NUM)]
    assert set(counts.values()) == {1}, {s: n for s, n in counts.items() if n > 1}


def test_bad_array_options_exit_2(tmp_path):
    out = tmp_path / "raw"
    bad = run_python(RENDER, "--out", out, *DATASET, "--shards", "4")
    assert bad.returncode == 2 and "--shards needs --cluster" in bad.stderr
    bad = run_python(RENDER, "--out", out, *DATASET, "--cluster", "debug", "--shard", "0/2")
    assert bad.returncode == 2 and "give --shards N instead" in bad.stderr
    bad = run_python(RENDER, "--out", out, "--status")
    assert bad.returncode == 2 and "has no render array" in bad.stderr and "Traceback" not in (
        bad.stderr)
    assert not out.exists()
    small = ["--out", out, *DATASET[2:], "--num-images", "2", "--cluster", "debug", "--shards", "2"]
    ok = run_python(RENDER, *small)
    assert ok.returncode == 0, ok.stderr[-3000:]
    assert "every shard finished" in ok.stdout and (out / MANIFEST_FILE).is_file()
    other = run_python(RENDER, *small, "--seed", "6")
    assert other.returncode == 2 and "other options (seed)" in other.stderr, other.stderr
