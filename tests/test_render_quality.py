"""tools/render_quality.py at tiny size (96x54, crop of the central quarter, 1 and 4 samples
against 16): real Cycles renders with and without OpenImageDenoise."""

import json
import shutil

import numpy as np
import pytest
from inprocess import run_python

from riskmap.data import exr
from riskmap.experiments import render_quality as rq
from riskmap.render.dataset import image_paths, stem_of

# Blender renders: a process each, as the tool is run.
QUALITY = "tools/render_quality.py"
TINY = ["--resolution", "96x54", "--crop", "0.25,0.75,0.25,0.75", "--samples", "1,4",
        "--reference", "16", "--threads", "1"]


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    out = tmp_path_factory.mktemp("quality") / "out"
    res = run_python(QUALITY, "--out", out, *TINY)
    assert res.returncode == 0, res.stderr[-3000:]
    return out, res


def test_quality_table_figure_and_resume(measured):
    out, res = measured
    summary = json.loads((out / "summary.json").read_text())
    rows = {(r["samples"], r["denoise"]): r for r in summary["rows"]}
    assert sorted(rows) == [(1, False), (1, True), (4, False), (4, True)]
    assert summary["index_identical"] is True
    assert "index EXRs identical over all settings: True" in res.stdout
    assert summary["area_factor"] == 4.0  # the central quarter of the frame
    # More samples, closer to the reference; denoising helps a 1-sample image.
    assert rows[(4, False)]["psnr_db"] > rows[(1, False)]["psnr_db"]
    assert rows[(1, True)]["psnr_db"] > rows[(1, False)]["psnr_db"]
    for r in rows.values():
        fixed = summary["fixed_s"]["oidn" if r["denoise"] else "raw"]
        assert 0 < r["ssim"] <= 1 and r["image_s"] >= fixed
        assert r["images_per_cpu_hour"] == 3600 / r["image_cpu_s"]
    chosen = summary["chosen"]
    assert chosen["denoise"] is True
    assert chosen["psnr_db"] >= rows[(4, True)]["psnr_db"] - rq.TOLERANCE_DB
    assert "| samples | OIDN | PSNR (dB) |" in (out / "table.md").read_text()
    assert (out / "crops.png").stat().st_size > 1000
    assert f"chosen: {chosen['samples']} samples + OIDN" in res.stdout

    again = run_python(QUALITY, "--out", out, *TINY)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "crop" not in again.stdout.split("| samples")[0], "a finished setting was rendered again"
    assert json.loads((out / "summary.json").read_text())["rows"] == summary["rows"]


def test_a_sample_dependent_index_is_reported(measured, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(measured[0], out)
    assert rq.summarize(out)["index_identical"] is True
    index = image_paths(out / "s0004_oidn", stem_of(0, 1))["index"]
    changed = exr.read_index(index).astype(np.float32)
    changed[0, 0] += 1
    exr.write_exr(index, {"index": changed})
    assert rq.summarize(out)["index_identical"] is False


def test_bad_options_exit_2(tmp_path):
    bad = run_python(QUALITY, "--out", tmp_path / "q", *TINY, "--samples", "16")
    assert bad.returncode == 2 and "below --reference (16)" in bad.stderr
    bad = run_python(QUALITY, "--out", tmp_path / "q", *TINY, "--crop", "0.5,0.4,0,1")
    assert bad.returncode == 2 and "--crop needs" in bad.stderr and "Traceback" not in bad.stderr


def test_auto_crop_finds_the_busiest_window():
    index = np.zeros((72, 128), np.int64)
    index[40:70, 90:126] = np.arange(36)[None, :] // 3  # many objects, bottom right
    index[5:10, 5:10] = 99  # one small object, top left
    x0, x1, y0, y1 = rq.edge_crop(index, size=0.25)
    assert (x1 - x0, y1 - y0) == (0.25, 0.25)
    assert x0 >= 0.6 and y1 <= 0.5  # the right half, the lower half (y counts from the bottom)
