"""Table 3: the costmap against its ground truth on hand-built frames, its statistics and the
CLI's bad input."""

from pathlib import Path

import numpy as np
import pytest
from inprocess import run_tool
from scenes import LEVEL_H, LEVEL_W, forward_camera, write_frame
from scenes import H as FH
from scenes import W as FW

from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.params import CostmapParams, apply_overrides
from riskmap.costmap.pipeline.frame import costmap_from_frame
from riskmap.costmap.pipeline.scoring import BIN_NAMES, TruthMap
from riskmap.costmap.types import Detection
from riskmap.experiments.costmap_table import (
    CLASSIC,
    CostmapTableError,
    frame_counts,
    table3_frame,
    to_latex,
    to_markdown,
)

W, H = LEVEL_W, LEVEL_H  # forward_camera's image
EVAL = "tools/eval_costmap.py"
CLASSES = ("static", "dynamic", "human")


def scene(rng=None):
    """A wall at 8 m and three objects before it (static, dynamic, human) with their masks."""
    depth = np.full((H, W), 8.0, np.float32)
    dets = []
    boxes = [((5, 20, 25, 40), 3.0, "static"), ((35, 20, 55, 40), 4.5, "dynamic"),
             ((65, 15, 75, 40), 2.0, "human")]
    if rng is not None:  # jitter the depths
        boxes = [(b, z + rng.uniform(-0.5, 0.5), c) for b, z, c in boxes]
    for (u0, v0, u1, v1), z, cls in boxes:
        mask = np.zeros((H, W), bool)
        mask[v0:v1, u0:u1] = True
        depth[mask] = z
        dets.append(Detection(mask, cls, 1.0, cls, (u0, v0, u1, v1)))
    return forward_camera(), depth, dets


def score(dets_model, params=None, rng=None):
    params = params or CostmapParams()
    cam, depth, truth = scene(rng)
    grid = GridSpec.centred(0.0, 0.0, 20.0, 20.0, 0.05)
    gt = costmap_from_frame(truth, depth, cam, params=params.for_ground_truth(), grid=grid)
    tm = TruthMap(gt.semantic, gt.obstacles, params, (0.0, 0.0), CLASSES)
    model = costmap_from_frame(dets_model(truth), depth, cam, params=params, grid=grid)
    return tm, tm.score(model.semantic, model.obstacles), tm.score(gt.classic)


def test_perfect_detections_cover_every_margin_and_cost_nothing_extra():
    for method in ("mask", "box_depth", "dilated"):
        params = CostmapParams().for_ground_truth() if method == "mask" else CostmapParams()
        _, counts, _ = score(lambda t: t, params)
        hits, cells = counts.coverage[:, 0, 0], counts.coverage[:, 0, 1]
        assert (cells > 0).all()
        if method == "mask":
            assert np.array_equal(hits, cells) and counts.over[0, 0] == 0
            conf = counts.confusion[0]
            assert np.array_equal(conf, np.diag(np.diag(conf))) and conf.trace() > 0
        else:  # more pixels labelled: never a shorter margin
            assert np.array_equal(hits, cells), method


def test_no_detections_give_the_default_margin_and_short_human_margins():
    # without the human keep-out radius: its 253 ring would raise the truth's cost inside the
    # dynamic margins next to people, which the default margin cannot reach either
    tm, counts, classic = score(lambda t: [],
                                apply_overrides(CostmapParams(), ["human.keepout_radius=0"]))
    # every obstacle cell scored default
    default = tm.obstacles.names.index("default")
    conf = counts.confusion[0]
    assert conf[:, default].sum() == conf.sum() > 0
    # the default margin (1.0 m) covers the static (0.5 m) and dynamic (1.0 m, same k) ones,
    # not the human's 2.0 m; the same as the classic map (same radius and k)
    cov = counts.coverage[:, 0]
    assert cov[0, 0] == cov[0, 1] and cov[1, 0] == cov[1, 1] and cov[2, 0] < cov[2, 1]
    assert np.array_equal(counts.coverage, classic.coverage)
    assert np.array_equal(counts.over, classic.over)


def test_a_missed_person_shows_in_coverage_and_confusion_by_distance():
    tm, counts, _ = score(lambda t: [d for d in t if d.safety != "human"])
    human = CLASSES.index("human")
    assert counts.coverage[human, 0, 0] < counts.coverage[human, 0, 1]
    # the person stands 2 m from the camera: its short margin lies mostly in the 0-3 m bin
    near = BIN_NAMES.index("0-3 m")
    assert counts.coverage[human, near, 0] < counts.coverage[human, near, 1]
    i, d = tm.obstacles.names.index("human"), tm.obstacles.names.index("default")
    assert counts.confusion[0, i, d] > 0 and counts.confusion[0, i, i] == 0


def test_fixed_seed_reproduces_the_intervals_and_differences_are_paired():
    rng = np.random.default_rng(0)
    counts = {CLASSIC: [], "safety_plain": [], "individual_plain": []}
    for _ in range(6):
        state = rng.integers(1 << 30)
        _, perfect, classic = score(lambda t: t, rng=np.random.default_rng(state))
        _, missed, _ = score(lambda t: t[:2], rng=np.random.default_rng(state))
        counts[CLASSIC].append(classic)
        counts["safety_plain"].append(perfect)
        counts["individual_plain"].append(missed)
    a = table3_frame(counts, "test frames", resamples=300, seed=5)
    b = table3_frame(counts, "test frames", resamples=300, seed=5)
    c = table3_frame(counts, "test frames", resamples=300, seed=6)
    assert a.equals(b) and not a[["lo", "hi"]].equals(c[["lo", "hi"]])
    diff = a[(a["metric"] == "coverage_diff") & (a["map"] == "safety_plain - individual_plain")
             & (a["class"] == "human") & (a["distance"] == "all")].iloc[0]
    assert diff["value"] > 0 and 0 < diff["lo"] <= diff["value"] <= diff["hi"]
    md, tex = to_markdown(a), to_latex(a)
    assert "safety_plain - individual_plain" in md and "\\toprule" in tex


@pytest.mark.parametrize("setup, message", [
    (lambda d: None, "sweep folder .* not found"),
    (lambda d: d.mkdir(), "no finished run"),
])
def test_cli_bad_sweep_exits_2_naming_the_folder(tmp_path, setup, message):
    import re

    sweep = tmp_path / "sweep"
    setup(sweep)
    r = run_tool(EVAL, str(sweep))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert re.search(message, r.stderr) and str(sweep) in r.stderr


def test_cli_run_without_predictions_or_masks_exits_2_naming_the_file(tmp_path):
    import torch

    sweep = tmp_path / "sweep"
    run = sweep / "safety_plain"
    run.mkdir(parents=True)
    (run / "results.json").write_text("{}")
    (run / "config.yaml").write_text("RISKMAP: {DATASET: d, GROUPING: safety}\n"
                                     "DATASETS: {TEST: [d_safety_test]}\n")
    data = tmp_path / "datasets" / "d"
    (data / "annotations").mkdir(parents=True)
    (data / "annotations" / "safety_test.json").write_text(
        '{"images": [{"id": 1, "file_name": "raw/layout_0000/images/000000.png", '
        '"width": 96, "height": 72}], "annotations": [], "categories": []}')
    r = run_tool(EVAL, str(sweep), "--datasets", str(tmp_path / "datasets"))
    assert r.returncode == 2 and "instances_predictions.pth not found" in r.stderr
    # Table 4 reads the same predictions: the same error, nothing written
    r = run_tool("tools/eval_navigation.py", sweep, "--datasets", tmp_path / "datasets")
    assert r.returncode == 2 and "instances_predictions.pth not found" in r.stderr
    assert r.stderr.count("error:") == 1 and not (sweep / "table4.tex").exists()
    (run / "inference").mkdir()
    torch.save([{"image_id": 1, "instances": [{"image_id": 1, "category_id": 0, "score": 0.9,
                                               "bbox": [0, 0, 5, 5]}]}],
               run / "inference" / "instances_predictions.pth")
    r = run_tool(EVAL, str(sweep), "--datasets", str(tmp_path / "datasets"))
    assert r.returncode == 2 and "predictions without masks" in r.stderr
    assert str(run / "inference" / "instances_predictions.pth") in r.stderr
    # with masks, the frame's missing depth is named
    from pycocotools import mask as mask_util

    m = np.zeros((72, 96), np.uint8, order="F")
    m[:5, :5] = 1
    rle = mask_util.encode(m)
    rle["counts"] = rle["counts"].decode()
    torch.save([{"image_id": 1, "instances": [{"image_id": 1, "category_id": 0, "score": 0.9,
                                               "bbox": [0, 0, 5, 5], "segmentation": rle}]}],
               run / "inference" / "instances_predictions.pth")
    r = run_tool(EVAL, str(sweep), "--datasets", str(tmp_path / "datasets"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "000000" in r.stderr and "not found" in r.stderr
    assert not (sweep / "table3.tex").exists()


def test_a_grid_or_mask_mismatch_names_the_frame(tmp_path):
    # Imported here: pytest would take a module-level TestFrame for a class of tests.
    from riskmap.experiments.costmap_table import TestFrame

    raw = tmp_path / "raw" / "layout_0000"
    write_frame(raw, "000000")
    frame = TestFrame(raw / "images" / "000000.png", raw, "000000")
    wrong = Detection(np.zeros((FH // 2, FW // 2), bool), "static")  # another resolution
    with pytest.raises(CostmapTableError, match=r"layout_0000/images/000000.png: .*mask is"):
        frame_counts([frame], {"safety_plain": [[wrong]]}, CostmapParams())
    ok = frame_counts([frame], {"safety_plain": [[]]}, CostmapParams())
    assert len(ok["safety_plain"]) == len(ok[CLASSIC]) == 1
    tm, _, _ = score(lambda t: t)
    with pytest.raises(ValueError, match="one grid"):
        tm.score(np.zeros((5, 5), np.uint8))


def test_table3_logs_into_an_offline_wandb_run(tmp_path, monkeypatch):
    import json

    import wandb

    from riskmap.experiments.costmap_table import log_table3

    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    _, perfect, classic = score(lambda t: t)
    df = table3_frame({CLASSIC: [classic], "safety_plain": [perfect]}, "test frames",
                      resamples=50, seed=0)
    run = wandb.init(project="riskmap-test", dir=str(tmp_path), mode="offline",
                     reinit="create_new", name="summary")
    try:
        log_table3(run, df)
        files = Path(run.dir)
    finally:
        run.finish()
    tables = list(files.glob("media/table/table3_*.table.json"))
    assert len(tables) == 1
    logged = json.loads(tables[0].read_text())
    assert logged["columns"] == list(df.columns) and len(logged["data"]) == len(df)


def test_cli_refuses_nonsense_options_before_any_work(tmp_path):
    for args, words in ((["--score-thresh", "-1"], "--score-thresh"),
                        (["--resolution", "0"], "--resolution"),
                        (["--max-frames", "0"], "--max-frames")):
        r = run_tool(EVAL, str(tmp_path), *args)
        assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr


def test_unknown_drive_runs_are_named(tmp_path, monkeypatch):
    from riskmap.experiments import costmap_table as ct

    monkeypatch.setattr(ct, "sweep_runs", lambda sweep: {"safety_plain": tmp_path})
    with pytest.raises(ct.CostmapTableError, match="--drive-runs safty_plain: not a finished "
                                                   "run .* valid: safety_plain"):
        ct.evaluate_sweep(tmp_path, drive=tmp_path, drive_runs=["safty_plain"], resamples=0)


def test_cli_prints_the_main_rows_and_the_whole_table_with_verbose(tiny_sweep, tmp_path):
    sweep, datasets = tiny_sweep
    out = tmp_path / "t3" / "table3.tex"
    r = run_tool(EVAL, sweep, "--datasets", datasets, "--out", out, "--bootstrap", "20")
    assert r.returncode == 0, r.stderr
    md = (out.parent / "table3.md").read_text()
    assert "By distance" in md and len(md.splitlines()) > 20  # the file keeps it all
    lines = r.stdout.splitlines()
    assert lines[0].startswith("Table 3, test frames") and len(lines) <= 12, r.stdout
    assert any(line.startswith("| safety_plain | ") for line in lines)
    assert "By distance" not in r.stdout and str(out.parent / "table3.md") in lines[-1]
    r = run_tool(EVAL, sweep, "--datasets", datasets, "--out", out, "--bootstrap", "20",
                 "--verbose")
    assert r.returncode == 0 and r.stdout.strip() == md.strip()
