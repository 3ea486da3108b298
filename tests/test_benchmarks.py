"""The benchmarks' baselines: OpenCV's EDT + cost table gives our costs, and each bench script
prints its baselines (tiny sizes; no timing is asserted; each script in a process of its own, as
it sets the process's threads and times its CPU)."""

import json
import re

import numpy as np
import pytest
import torch
from inprocess import REPO, load_tool, run_python

from riskmap.config import load_config
from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.inflation import inflate_layers, layer_kernel, opencv_inflate_layers
from riskmap.costmap.layers.obstacle import ObstacleGrid
from riskmap.costmap.master import semantic_costmap
from riskmap.costmap.params import CostmapParams
from riskmap.costmap.types import Human


def test_opencv_baseline_equals_fast_inflation_on_random_maps():
    rng = np.random.default_rng(5)
    for trial in range(20):
        h, w = (int(v) for v in rng.integers(1, 200, 2))
        res = float(rng.choice([0.02, 0.05, 0.1]))
        inscribed = float(rng.uniform(0.0, 0.4))
        # Radii on whole cells put cells exactly on the radius (3-4-5 offsets among others).
        layers = [(b, float(rng.choice([rng.uniform(0.0, 2.0), res * rng.integers(1, 20)])),
                   float(rng.uniform(0.0, 10.0))) for b in range(int(rng.integers(1, 5)))]
        bits = np.zeros((h, w), np.uint8)
        for b, _, _ in layers:
            bits[rng.random((h, w)) < rng.choice([0.0, 0.001, 0.01, 0.3])] |= np.uint8(1 << b)
        kernels = [layer_kernel(b, inscribed, r, k, res) for b, r, k in layers]
        assert np.array_equal(opencv_inflate_layers(bits, kernels),
                              inflate_layers(bits, kernels)), (trial, h, w, res, layers)


def test_opencv_baseline_at_exact_radius_and_far_from_obstacles():
    # One obstacle in a large grid: cells exactly 2 m away (40 cells; 24-32-40 offsets) keep
    # the last cost, 40.01 cells get 0, and distances far beyond the table stay free.
    bits = np.zeros((1500, 1500), np.uint8)
    bits[50, 50] = 1
    kern = [layer_kernel(0, 0.3, 2.0, 3.0, 0.05)]
    costs = opencv_inflate_layers(bits, kern)
    assert np.array_equal(costs, inflate_layers(bits, kern))
    assert costs[50, 90] == costs[50 + 24, 50 + 32] == kern[0].lut[1600] > 0
    assert costs[50 + 1, 90] == 0 and costs[1499, 1499] == 0


def test_semantic_opencv_method_equals_fast_and_rejects_unknown_method():
    rng = np.random.default_rng(9)
    params = CostmapParams()
    grid = GridSpec(260, 210, 0.05, -1.0, 2.0)
    obs = ObstacleGrid.empty(grid)
    for cls in ("static", "dynamic", "human", "default"):
        obs.add_mask(cls, rng.random(grid.shape) < 0.003)
    unknown = np.zeros(grid.shape, bool)
    unknown[:40] = True
    humans = [Human(3.0, 5.0, 1.0, -0.5), Human(8.0, 4.0)]
    fast = semantic_costmap(obs, params, humans, unknown)
    assert np.array_equal(semantic_costmap(obs, params, humans, unknown, method="opencv"), fast)
    assert np.array_equal(semantic_costmap(obs, params, humans, unknown, method="scipy"), fast)
    with pytest.raises(ValueError, match="method must be"):
        semantic_costmap(obs, params, method="nav2")


def test_bench_costmap_prints_opencv_baseline_for_both_updates():
    out = run_python("tools/bench_costmap.py", "--cells", 200, "--resolution", 0.5, "--repeat", 2,
                     check=True).stdout
    assert "2 rounds (2 with scipy)" in out  # the reference gets as many rounds by default
    assert "published for another machine" in out
    for scene in ("[hall]", "[clutter]"):
        part = out.split(scene)[1].split("\n[")[0]
        semantic, single = part.split(" one 2 m layer, all obstacles:")
        for block in (semantic, single):
            assert "opencv EDT + cost table (baseline)" in block
            assert "scipy EDT + formula (reference)" in block
            assert "speed-up vs opencv:" in block and "speed-up vs scipy:" in block
            assert block.count("costs equal: yes") == 2
        assert " semantic update:" in semantic
        assert "0 cells differ from ours" in single


def test_bench_coco_times_both_baselines_on_the_same_images():
    out = run_python("tools/bench_coco.py", "--images", 2, "--width", 160, "--height", 90,
                     "--workers", 2, "--build-rounds", 1, check=True).stdout
    assert ("every path on the same 2 images, one untimed warm-up image first; the one-core "
            "paths interleaved image by image") in out
    for line in ("baseline: polygons (pycococreator-style), 1 core",
                 "baseline: pycocotools.mask.encode per instance, 1 core",
                 "ours: builder per image (decode+RLE+bbox), 1 core",
                 "ours vs polygon baseline, 1 core:",
                 "ours vs pycocotools.mask.encode baseline, 1 core:",
                 # the whole build against the one-core baseline with one worker, like for like
                 "ours: whole build (all groupings, JSON), 1 worker",
                 "ours vs polygon baseline, whole build, 1 core each:",
                 "ours: whole build (all groupings, JSON), 2 workers",
                 "whole build / bare decode, 2 workers each:"):
        assert line in out, line
    assert "ours vs polygon baseline, whole build:" not in out  # was 2 workers against 1 core


def test_bench_train_step_times_the_presets_stage_all_by_default(capsys):
    """Without --size and --freeze-at the step is the CPU preset's stage "all" (256x192,
    RISKMAP.ALL_FREEZE_AT 3); --versus adds the preset at other settings to the same rounds."""
    bench = load_tool("tools/bench_train_step.py")
    assert bench.preset_input(load_config(str(REPO / bench.CONFIG))) == (256, 192)
    assert bench.preset_input(load_config(str(REPO / "configs/cpu_long/safety_plain.yaml"))) == (
        171, 128)
    # In this process (detectron2 is imported already): tiny images, one round; the script
    # sets torch's threads, which the later tests of the session keep.
    threads = torch.get_num_threads()
    try:
        assert bench.main(["--repeat", "1", "--batch", "1", "--objects", "2", "--no-bf16",
                           "--size", "64x48", "--versus", "48x32:0"]) == 0
    finally:
        torch.set_num_threads(threads)
    out = capsys.readouterr().out
    assert "1 images of 64x48, FREEZE_AT 3 (configs/cpu/safety_plain.yaml)" in out
    for name in ("res5, float32 ", "res4, float32 ", "res4, float32, sparse ROIAlign (preset)",
                 "preset at 48x32, FREEZE_AT 0"):
        assert f"  {name}" in out, name
    assert "bfloat16" not in out
    rows = [line for line in out.splitlines() if "(preset)" in line]
    assert len(rows) == 1 and " 1.00x preset " in rows[0]


def test_bench_render_separates_fixed_and_per_pixel_cost(tmp_path):
    report = tmp_path / "render.json"
    out = run_python("tools/bench_render.py", "--large-crop", 4, "--large-samples", 1,
                     "--large-resolution", "160x90", "--json", report, check=True).stdout
    assert "= fixed " in out and " + per pixel " in out
    (res,) = json.loads(report.read_text())
    assert res["tiny_crop_pixels"] == [16, 9] and res["crop_pixels"] == [40, 22]
    est = res["fixed_seconds_per_render"] + res["per_pixel_microseconds"] * 1e-6 * 160 * 90
    assert res["estimated_seconds_per_image"] == pytest.approx(est, abs=0.1)
    assert res["fixed_seconds_per_render"] <= res["tiny_crop_seconds"]


def test_bench_fusion_times_the_update_and_the_full_recompute_in_one_run():
    out = run_python("tools/bench_fusion.py", "--cells", 200, "--resolution", 0.5, "--frames", 12,
                     "--full-every", 4, "--image", "64x48", check=True).stdout
    assert "(world-fixed)" in out and "depth camera 64x48 px over 90 deg" in out
    for line in ("incremental update (wall): median", "incremental update (CPU):  median",
                 "full recompute (wall):", "full recompute (CPU):",
                 "full recompute / incremental update, medians:", "target >= 10 Hz",
                 "incremental equals full recompute at every check: yes"):
        assert line in out, line
    assert "(3 times)" in out  # frames 4, 8 and 12


def test_bench_fusion_sees_people_in_a_short_run():
    """The tracker and the human layer are timed even in a short run (two people walk towards
    the robot's start)."""
    out = run_python("tools/bench_fusion.py", "--cells", 400, "--resolution", 0.25, "--frames", 30,
                     "--full-every", 10, "--image", "64x48", check=True).stdout
    tracked = int(re.search(r"people tracked in (\d+) frames", out).group(1))
    assert tracked >= 5, out
