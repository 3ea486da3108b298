"""Run-folder locks: a live holder refuses a second training, a dead one is taken over."""

from __future__ import annotations

import json
import os
import socket

import pytest
from inprocess import REPO, kill_to_zombie, run_python

from riskmap.engine import run_lock
from riskmap.engine.run_lock import LockHolder, RunLockedError
from riskmap.utils.process import proc_start


def _holder_of(proc) -> LockHolder:
    return LockHolder(pid=proc.pid, host=socket.gethostname(),
                      started=proc_start(proc.pid), since="2026-01-01T00:00:00")


def test_acquire_writes_the_holder_and_release_removes_it(tmp_path, monkeypatch):
    monkeypatch.delenv("SLURM_JOB_ID", raising=False)
    monkeypatch.delenv("SLURM_ARRAY_JOB_ID", raising=False)
    me = run_lock.acquire(tmp_path / "run")
    data = json.loads((tmp_path / "run" / run_lock.LOCK_FILE).read_text())
    assert data["pid"] == os.getpid() and data["host"] == socket.gethostname()
    assert data["slurm_job"] is None
    run_lock.acquire(tmp_path / "run")  # this process again: its own lock, no refusal
    run_lock.release(tmp_path / "run", me)
    assert not (tmp_path / "run" / run_lock.LOCK_FILE).exists()


def test_a_live_holder_refuses_and_is_named(tmp_path, live_process):
    run_lock.acquire(tmp_path, _holder_of(live_process))
    with pytest.raises(RunLockedError) as e:
        run_lock.acquire(tmp_path)
    assert f"pid {live_process.pid} on {socket.gethostname()}" in str(e.value)
    assert f"kill {live_process.pid}" in str(e.value)
    assert run_lock.live_holder(tmp_path).pid == live_process.pid
    # release by someone else leaves the holder's lock alone
    run_lock.release(tmp_path, run_lock.current_holder())
    assert run_lock.read_lock(tmp_path).pid == live_process.pid


def test_a_dead_holder_is_taken_over(tmp_path, live_process):
    dead = _holder_of(live_process)
    live_process.kill()
    live_process.wait()
    run_lock.acquire(tmp_path, dead)
    assert run_lock.live_holder(tmp_path) is None
    me = run_lock.acquire(tmp_path)
    assert run_lock.read_lock(tmp_path).pid == me.pid == os.getpid()


def test_a_zombie_holder_is_taken_over(tmp_path, live_process):
    """A holder that exited but was never reaped (its parent died where PID 1 does not reap)
    trains no more: its lock is stale."""
    zombie = _holder_of(live_process)
    kill_to_zombie(live_process)
    run_lock.acquire(tmp_path, zombie)
    assert run_lock.live_holder(tmp_path) is None
    assert run_lock.acquire(tmp_path).pid == os.getpid()


def test_a_reused_pid_is_not_the_holder(tmp_path, live_process):
    """A live pid whose process started at another time than the lock says: stale."""
    reused = _holder_of(live_process)
    reused.started = (reused.started or 0) + 12345
    run_lock.acquire(tmp_path, reused)
    assert run_lock.live_holder(tmp_path) is None
    run_lock.acquire(tmp_path)


def test_a_requeued_slurm_job_takes_its_own_lock_back(tmp_path, live_process, monkeypatch):
    """Same SLURM job id (a requeue: new pid, maybe another node) -> its lock, even while the
    old pid lives; another job id with a live pid -> refused."""
    monkeypatch.setattr(run_lock, "_slurm_active", lambda job: None)  # no squeue answer here
    old = _holder_of(live_process)
    old.slurm_job = "77_3"
    run_lock.acquire(tmp_path, old)
    monkeypatch.setenv("SLURM_ARRAY_JOB_ID", "77")
    monkeypatch.setenv("SLURM_ARRAY_TASK_ID", "3")
    assert run_lock.acquire(tmp_path).slurm_job == "77_3"
    run_lock.acquire(tmp_path, old)
    monkeypatch.setenv("SLURM_ARRAY_TASK_ID", "4")
    with pytest.raises(RunLockedError, match="SLURM job 77_3"):
        run_lock.acquire(tmp_path)


def test_train_net_refuses_a_locked_run_folder(tmp_path, live_process):
    out = tmp_path / "run"
    run_lock.acquire(out, _holder_of(live_process))
    res = run_python("train_net.py", "--config-file",
                     REPO / "configs" / "cpu" / "safety_plain.yaml", "OUTPUT_DIR", out,
                     "MODEL.WEIGHTS", "", timeout=300, cwd=tmp_path)
    assert res.returncode == 2, res.stderr[-3000:]
    assert f"pid {live_process.pid}" in res.stderr and "Traceback" not in res.stderr
    assert sorted(p.name for p in out.iterdir()) == [run_lock.LOCK_FILE], "nothing written"
