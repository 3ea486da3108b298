"""The costmaps of a rendered drive equal, cell for cell, those the code made before the layer
refactor (``tests/golden_costmaps.py``: every variant, fused, rolling, full recompute and
single frames)."""

import json

import golden_costmaps as golden
import numpy as np

from riskmap.costmap.params import CostmapParams, apply_overrides
from riskmap.costmap.pipeline.drive import fuse_sequence
from riskmap.costmap.pipeline.sequence import path_grid


def test_costmaps_equal_the_golden_ones():
    expected = json.loads(golden.DIGESTS.read_text())
    got = golden.compute()
    assert got.keys() == expected.keys()
    wrong = [k for k in expected if got[k] != expected[k]]
    assert not wrong, f"{len(wrong)} of {len(expected)} costmaps differ, e.g. {wrong[:5]}"


def test_the_drive_exercises_people_and_decay():
    """Not vacuous: people are tracked within range and labels decay in a variant."""
    frames = golden.load_frames()
    params = apply_overrides(CostmapParams(), golden.VARIANTS["dilated_decay"][0])
    grid = path_grid(np.array([[f.robot.x, f.robot.y] for f in frames]), params, 0.05)
    out = list(fuse_sequence(frames, params, grid))
    assert any(fr.humans for fr in out)
    assert sum(fr.update.decayed for fr in out) > 0
