"""Process and SLURM liveness (riskmap.utils.process): live, dead, zombie and reused pids, and
what squeue's answers mean."""

from __future__ import annotations

import os
import stat
from pathlib import Path

from inprocess import kill_to_zombie

from riskmap.utils.process import pid_alive, proc_start, squeue_states


def test_a_live_pid_is_alive_with_its_start_time_and_not_with_another(live_process):
    started = proc_start(live_process.pid)
    assert started is not None and started == proc_start(live_process.pid)
    assert pid_alive(live_process.pid) and pid_alive(live_process.pid, started)
    # The same pid, reused by a process that started at another time: not the one we knew.
    assert not pid_alive(live_process.pid, started + 12345)


def test_a_dead_pid_and_a_zombie_are_gone(live_process):
    started = proc_start(live_process.pid)
    kill_to_zombie(live_process)
    assert not pid_alive(live_process.pid) and not pid_alive(live_process.pid, started)
    live_process.wait()
    assert not pid_alive(live_process.pid) and proc_start(live_process.pid) is None
    assert not pid_alive(0) and not pid_alive(-1)  # process groups, not processes


def test_another_users_process_is_alive_unless_the_pid_was_ours(live_process, monkeypatch):
    def refuse(pid, sig):
        raise PermissionError(1, "Operation not permitted")  # what kill() says of it

    monkeypatch.setattr(os, "kill", refuse)
    assert pid_alive(live_process.pid) and not pid_alive(live_process.pid, own=True)


def _fake_squeue(folder: Path, script: str) -> None:
    exe = folder / "squeue"
    exe.write_text(f"#!/bin/sh\n{script}\n")
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)


def test_squeue_states_parse_and_tell_gone_from_unknown(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    assert squeue_states(["5"]) is None  # no squeue here: cannot tell
    assert squeue_states([]) == {}
    _fake_squeue(tmp_path, f'echo "$*" > {tmp_path}/args; printf "77_3 RUNNING\\n77_4 PENDING\\n"')
    assert squeue_states(["77_3", "77_4"]) == {"77_3": "RUNNING", "77_4": "PENDING"}
    assert "-j 77_3,77_4" in (tmp_path / "args").read_text()
    # Jobs that left the controller's memory: gone; any other failure: cannot tell.
    _fake_squeue(tmp_path, 'echo "slurm_load_jobs error: Invalid job id specified" >&2; exit 1')
    assert squeue_states(["5"]) == {}
    _fake_squeue(tmp_path, 'echo "Unable to contact slurm controller" >&2; exit 1')
    assert squeue_states(["5"]) is None
