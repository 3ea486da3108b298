"""Writers that never leave half outputs, outputs that stay in their folder (docs/guarantees.md).

A command killed (SIGKILL) or interrupted (SIGINT) once it has started writing leaves either
its old outputs or none; a rerun removes what the killed run left and gives a clean run's
outputs. The commands are held at the rename of their first output (``riskmap.utils.atomic
._rename`` replaced in the child by a wait that first writes a marker file), so each test
catches the command at the same point without timing luck.
"""

from __future__ import annotations

import json
import os
import re
import signal
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest
import yaml
from inprocess import REPO, run_python, run_tool, start_python, wait_for
from scenes import write_sequence

from riskmap.utils import atomic
from riskmap.utils.atomic import commit_together, remove_stale, safe_name, write_bytes
from riskmap.utils.cli import EXIT_INTERRUPTED, run_guarded, watch_output

COSTMAP = "tools/costmap.py"
# The child: the tool as `python tools/x.py ARGS` runs it, its renames held.
HOLD = r"""
import runpy, sys, time
from pathlib import Path
import riskmap.utils.atomic as atomic
marker, tool, *args = sys.argv[1:]
def hold(src, dst):
    Path(marker).write_text(f"{src}\n{dst}\n")
    time.sleep(600)
atomic._rename = hold
sys.argv = [tool, *args]
sys.path.insert(0, str(Path(tool).parent))
runpy.run_path(tool, run_name="__main__")
"""


def held_run(tmp_path: Path, sig: int, tool: str, *args, env: dict | None = None) -> int:
    """Run ``tool args`` until it renames its first output, send ``sig``; its exit status."""
    marker = tmp_path / f"held_{sig}"
    marker.unlink(missing_ok=True)
    proc = start_python("-c", HOLD, marker, REPO / tool, *[str(a) for a in args], env=env)
    try:
        wait_for(lambda: marker.is_file() or proc.poll() is not None, 240,
                 f"{tool} to start writing")
        assert proc.poll() is None, f"{tool} finished (exit {proc.returncode}) unheld"
        proc.send_signal(sig)
        return proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def snapshot(folder: Path) -> dict[str, bytes]:
    """Relative path -> bytes of every output under ``folder`` (none if it does not exist);
    hidden files and folders (a killed run's temp files: :func:`leftovers`) left out."""
    if not folder.exists():
        return {}
    files = {p.relative_to(folder): p for p in sorted(folder.rglob("*")) if p.is_file()}
    return {rel.as_posix(): p.read_bytes() for rel, p in files.items()
            if not any(part.startswith(".") for part in rel.parts)}


def leftovers(folder: Path) -> list[str]:
    return [p.name for p in folder.rglob(".*") if ".tmp" in p.name or ".old" in p.name]


def dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    proc = start_python("-c", "pass")
    proc.wait()
    return proc.pid


# ------------------------------------------------------------------------------ unit tests

def test_a_write_removes_a_killed_runs_temp_files_and_keeps_a_live_ones(tmp_path, live_process):
    dead = dead_pid()
    target = tmp_path / "m_costs.npy"
    stale = tmp_path / f".m_costs.npy.tmp{dead}.npy"
    live = tmp_path / f".m_costs.npy.tmp{live_process.pid}.npy"
    other = tmp_path / f".other.npy.tmp{dead}.npy"  # another output's: not this write's
    for p in (stale, live, other):
        p.write_bytes(b"half")
    write_bytes(target, b"complete")
    assert target.read_bytes() == b"complete"
    assert not stale.exists() and live.exists() and other.exists()


def test_a_crash_between_replace_dirs_renames_is_undone(tmp_path):
    dead = dead_pid()
    bag = tmp_path / "bag"
    old = tmp_path / f".bag.old{dead}"  # the old bag renamed aside, the new one not in yet
    old.mkdir()
    (old / "metadata.yaml").write_text("old")
    staged = tmp_path / f".bag.tmp{dead}" / "bag"
    staged.mkdir(parents=True)
    remove_stale(bag)
    assert (bag / "metadata.yaml").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]
    # with the target back, a stale .old folder is only removed
    old.mkdir()
    remove_stale(bag)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]


def test_commit_together_renames_every_output_at_its_end_or_none(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old a")
    with commit_together():
        atomic.write_text(a, "new a")
        atomic.write_text(b, "new b")
        assert a.read_text() == "old a" and not b.exists()  # staged, not renamed yet
    assert a.read_text() == "new a" and b.read_text() == "new b"
    with pytest.raises(KeyboardInterrupt), commit_together():
        atomic.write_text(a, "newer a")
        atomic.write_text(b, "newer b")
        raise KeyboardInterrupt
    assert a.read_text() == "new a" and b.read_text() == "new b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]


@pytest.mark.parametrize("bad", ["../x", "a/b", "/abs", "", ".", "..", "x\0y"])
def test_safe_name_refuses_a_name_with_a_folder(bad):
    with pytest.raises(ValueError, match="--name .* is not a plain file name.*--out"):
        safe_name(bad, "--name")


def test_safe_name_keeps_a_plain_name():
    for good in ("fused", "run.v2", "..x", "a b"):
        assert safe_name(good, "--name") == good


def test_ctrl_c_removes_the_empty_folders_the_command_created(tmp_path):
    out = tmp_path / "out"

    def main():
        watch_output(out)
        (out / "sub").mkdir(parents=True)
        raise KeyboardInterrupt

    assert run_guarded(main) == EXIT_INTERRUPTED
    assert not out.exists()


def test_name_with_a_folder_and_a_rosbag_onto_a_file_are_errors_before_any_work(tmp_path):
    seq = write_sequence(tmp_path / "seq")
    out = tmp_path / "out"
    cases = [
        (["--name", "../escaped"], "--name '../escaped' is not a plain file name"),
        (["--name", str(tmp_path / "abs")], "is not a plain file name"),
        (["--rosbag", tmp_path / "a_file"], "--rosbag .*a_file is a file; a ROS 2 bag is a "
                                            "folder"),
        (["--export-rosbag", tmp_path / "a_file"], "--export-rosbag .*a_file is a file"),
        (["--rosbag", seq], "is a folder of other files, not a ROS 2 bag"),
        (["--rosbag", out], "is the --out folder"),
    ]
    (tmp_path / "a_file").write_text("keep me")
    for extra, why in cases:
        r = run_tool(COSTMAP, "--sequence", seq, "--ground-truth", "--out", out, *extra)
        assert r.returncode == 2, (extra, r.stderr)
        last = r.stderr.strip().splitlines()[-1]
        assert "error: " in last and "Traceback" not in r.stderr, r.stderr  # argparse's
        assert re.search(why, last), (why, last)
        assert not out.exists() and not (tmp_path / "escaped_fusion.json").exists()
    assert (tmp_path / "a_file").read_text() == "keep me"


# ------------------------------------------------------------------------ killed commands

def drive_args(seq: Path, out: Path, *extra) -> list:
    return ["--sequence", seq, "--ground-truth", "--out", out, "--name", "d",
            "--video", out / "d.mp4", "--strip", out / "d_strip.png",
            "--rosbag", out / "d_bag", *extra]


def comparable(files: dict[str, bytes]) -> dict:
    """A drive's outputs as far as they are deterministic: the fusion json without its
    timings, the video and the bag by size class (their containers hold times)."""
    out = {}
    for name, data in files.items():
        if name.endswith("_fusion.json"):
            doc = json.loads(data)
            for r in doc["per_frame"]:
                r.pop("update_ms")
            doc.pop("update_ms")
            out[name] = json.dumps(doc, sort_keys=True)
        elif name.endswith("metadata.yaml"):
            meta = yaml.safe_load(data)["rosbag2_bagfile_information"]
            out[name] = (meta["message_count"],
                         sorted((t["topic_metadata"]["name"], t["message_count"])
                                for t in meta["topics_with_message_count"]))
        elif name.endswith((".mp4", ".mcap")):
            out[name] = len(data) > 0
        else:
            out[name] = data
    return out


def video_frames(path: Path) -> int:
    with imageio.get_reader(str(path)) as r:
        return sum(1 for _ in r)


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """(the synthetic sequence, a clean run's outputs folder)."""
    root = tmp_path_factory.mktemp("drive")
    seq = write_sequence(root / "seq")
    clean = root / "clean"
    r = run_tool(COSTMAP, *drive_args(seq, clean))
    assert r.returncode == 0, r.stderr
    return seq, clean


def test_a_killed_drive_leaves_the_old_outputs_and_a_rerun_equals_a_clean_run(drive, tmp_path):
    seq, clean = drive
    out = tmp_path / "out"
    r = run_tool(COSTMAP, *drive_args(seq, out, "--max-frames", "4"))  # the old outputs
    assert r.returncode == 0, r.stderr
    old = snapshot(out)
    assert {"d_fusion.json", "d.mp4", "d_strip.png", "d_bag/metadata.yaml"} <= set(old)
    rc = held_run(tmp_path, signal.SIGKILL, COSTMAP, *drive_args(seq, out))
    assert rc == -signal.SIGKILL
    assert snapshot(out) == old  # every output the old one: none half-written, no mix
    assert leftovers(out)  # what the kill left: the staged files and the staged bag
    r = run_tool(COSTMAP, *drive_args(seq, out))
    assert r.returncode == 0, r.stderr
    assert leftovers(out) == []
    assert comparable(snapshot(out)) == comparable(snapshot(clean))
    assert video_frames(out / "d.mp4") == video_frames(clean / "d.mp4") == 12


def test_an_interrupted_drive_leaves_no_outputs_and_no_folder(drive, tmp_path):
    seq, _ = drive
    out = tmp_path / "out"
    rc = held_run(tmp_path, signal.SIGINT, COSTMAP, *drive_args(seq, out))
    assert rc == EXIT_INTERRUPTED
    assert not out.exists()  # no outputs, no temp files, no empty folder


def test_a_killed_make_tables_keeps_the_old_tables_and_a_rerun_equals_a_clean_run(
        tiny_sweep, tmp_path):
    sweep, _ = tiny_sweep
    clean, out = tmp_path / "clean" / "t2.tex", tmp_path / "out" / "t2.tex"
    r = run_tool("tools/make_tables.py", sweep, "--out", clean, "--quiet", "--bootstrap", "20")
    assert r.returncode == 0, r.stderr
    r = run_tool("tools/make_tables.py", sweep, "--out", out, "--quiet", "--bootstrap", "0")
    assert r.returncode == 0, r.stderr
    old = snapshot(out.parent)
    assert set(old) == {"t2.tex", "t2.md", "t2.csv"}
    rc = held_run(tmp_path, signal.SIGKILL, "tools/make_tables.py", sweep, "--out", out,
                  "--quiet", "--bootstrap", "20")
    assert rc == -signal.SIGKILL
    assert snapshot(out.parent) == old and leftovers(out.parent)
    r = run_tool("tools/make_tables.py", sweep, "--out", out, "--quiet", "--bootstrap", "20")
    assert r.returncode == 0, r.stderr
    assert snapshot(out.parent) == snapshot(clean.parent) and leftovers(out.parent) == []


def test_an_interrupted_eval_costmap_leaves_no_table_and_a_rerun_equals_a_clean_run(
        tiny_sweep, tmp_path):
    sweep, datasets = tiny_sweep
    args = ["--datasets", datasets, "--bootstrap", "20", "--quiet"]
    clean, out = tmp_path / "clean" / "t3.tex", tmp_path / "out" / "t3.tex"
    r = run_tool("tools/eval_costmap.py", sweep, *args, "--out", clean)
    assert r.returncode == 0, r.stderr
    rc = held_run(tmp_path, signal.SIGINT, "tools/eval_costmap.py", sweep, *args, "--out", out)
    assert rc == EXIT_INTERRUPTED
    assert not out.parent.exists()  # no table, no temp file, no empty folder
    r = run_tool("tools/eval_costmap.py", sweep, *args, "--out", out)
    assert r.returncode == 0, r.stderr
    assert snapshot(out.parent) == snapshot(clean.parent)


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT], ids=["SIGKILL", "SIGINT"])
def test_an_interrupted_export_leaves_the_old_model_and_sidecar(tiny_sweep, tmp_path, sig):
    sweep, _ = tiny_sweep
    run, out = sweep / "safety_plain", tmp_path / "exp" / "m.ts"
    out.parent.mkdir()
    out.write_bytes(b"old model")
    out.with_name("m.ts.json").write_text("old sidecar")
    old = snapshot(out.parent)
    rc = held_run(tmp_path, sig, "tools/export_model.py", run, "--out", out,
                  env=dict(os.environ, WANDB_MODE="disabled"))
    assert rc == (-signal.SIGKILL if sig == signal.SIGKILL else EXIT_INTERRUPTED)
    assert snapshot(out.parent) == old
    if sig == signal.SIGINT:
        assert leftovers(out.parent) == []
        return
    r = run_python("tools/export_model.py", run, "--out", out)
    assert r.returncode == 0, r.stderr
    assert leftovers(out.parent) == []
    meta = json.loads(out.with_name("m.ts.json").read_text())
    assert meta["file"] == "m.ts" and out.stat().st_size > 10_000
    assert np.isfinite(meta["score_thresh"])
