"""A drive's progress: ``tools/costmap.py --sequence`` logs no INFO line per frame (the frame's
counts are DEBUG) and shows a tqdm bar of the frames, with the last update's ms, on stderr
where stderr is a terminal or ``progress=True`` asks for it; never otherwise."""

import contextlib
import io
import logging
import re

import pytest
from inprocess import run_python
from scenes import FRAMES, write_sequence

from riskmap.costmap.params import CostmapParams
from riskmap.costmap.pipeline.drive import fuse_to_sinks
from riskmap.costmap.pipeline.sequence import ground_truth_detector, path_grid, sequence_frames
from riskmap.data.sequence import read_sequence

PER_FRAME = re.compile(r"frame \d{6} \(t = ")


@pytest.fixture(scope="module")
def seq_raw(tmp_path_factory):
    return write_sequence(tmp_path_factory.mktemp("seq") / "raw" / "layout_0000")


def test_the_tool_logs_no_line_per_frame_and_no_bar_off_a_terminal(seq_raw, tmp_path):
    r = run_python("tools/costmap.py", "--sequence", seq_raw.parent, "--ground-truth",
                   "--out", tmp_path / "fused", "--max-frames", "4", timeout=300)
    assert r.returncode == 0, r.stderr
    assert "fused 4 frames" in r.stdout
    both = r.stdout + r.stderr
    assert not PER_FRAME.search(both), both
    assert "frame/s" not in r.stderr and "fuse:" not in r.stderr  # a pipe: no bar


def test_the_bar_counts_the_frames_with_the_update_ms_and_debug_keeps_the_counts(seq_raw,
                                                                                 caplog):
    seq = read_sequence(seq_raw)
    params = CostmapParams().for_ground_truth()
    grid = path_grid(seq.robot[:, :2], params, 0.05)
    frames = lambda: sequence_frames(seq, ground_truth_detector(seq))
    err = io.StringIO()
    with contextlib.redirect_stderr(err), caplog.at_level(logging.DEBUG):
        summary = fuse_to_sinks(frames(), params, grid, total=FRAMES, progress=True)
    assert summary.frames == FRAMES
    bar = err.getvalue().replace("\r", "\n").splitlines()
    assert any("fuse: 100%" in line and f"{FRAMES}/{FRAMES}" in line for line in bar), bar
    assert re.search(r"\d+\.\d ms", bar[-1] or bar[-2]), bar
    debug = [r for r in caplog.records if PER_FRAME.search(r.getMessage())]
    assert len(debug) == FRAMES and {r.levelno for r in debug} == {logging.DEBUG}
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        fuse_to_sinks(frames(), params, grid, total=FRAMES, progress=False)
    assert err.getvalue() == ""
