"""Costmap from a really trained (tiny, CPU) run: the --run path of tools/costmap.py."""

import numpy as np
import pytest
from inprocess import run_python


@pytest.fixture(scope="module")
def tiny_run(tiny_sweep):
    """The synthetic raw dataset of ``tiny_sweep`` and its run, trained on it for a moment."""
    sweep, datasets = tiny_sweep
    return datasets.parent / "raw", sweep / "safety_plain"


def test_cli_from_a_trained_run(tiny_run, tmp_path):
    raw, run = tiny_run
    out = tmp_path / "out"
    frame = lambda s: [str(raw / "images" / f"{s}.png"), str(raw / "depth" / f"{s}.exr"),
                       str(raw / "cameras" / f"{s}.json")]
    img, dep, cam = frame("000001")
    # A process of its own: the progress it logs (basicConfig, once a process) is checked.
    r = run_python("tools/costmap.py", "--run", run, "--image", img, "--depth", dep, "--camera",
                   cam, "--out", out, "--score-thresh", "0.0", "--size", "6", "6", "--prev-frame",
                   *frame("000000"), timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    for suffix in ("_semantic.pgm", "_semantic.yaml", "_classic.yaml", "_semantic_costs.npy",
                   "_classic_occupancy.npy", "_comparison.png"):
        assert (out / f"000001{suffix}").is_file(), suffix
    sem = np.load(out / "000001_semantic_costs.npy")
    assert sem.shape == (120, 120) and sem.dtype == np.uint8
    assert "frame 2/2" in r.stderr  # the earlier frame went through the model and the tracker
