"""The transfer check on real photos of people (scikit-image's, nothing downloaded), on the
session's tiny trained run."""

import json

from inprocess import run_tool

from riskmap.experiments.real_photos import PHOTOS, photo_bgr

TOOL = "tools/eval_real_photos.py"


def test_real_photos_are_real_colour_images_of_the_package():
    for name in PHOTOS:
        img = photo_bgr(name)
        assert img.dtype.name == "uint8" and img.ndim == 3 and img.shape[2] == 3
        assert img.shape[0] >= 256 and img.std() > 20  # a photo, not a blank


def test_each_run_reports_each_photo(tiny_sweep, tmp_path):
    sweep, _ = tiny_sweep
    out = tmp_path / "photos.json"
    r = run_tool(TOOL, sweep / "safety_plain", "--json", out)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == len(PHOTOS) and all(line.startswith("safety_plain on ") for line in lines)
    records = json.loads(out.read_text())
    assert [rec["photo"] for rec in records] == list(PHOTOS)
    for rec in records:
        assert 0.0 <= rec["best_human_score"] <= 1.0
        # a person kept at the operating points is also among the low-threshold candidates
        assert rec["person_found"] == any(c == "human" for c, _ in rec["kept"])
        if rec["person_found"]:
            assert rec["best_human_score"] >= max(s for c, s in rec["kept"] if c == "human")


def test_a_folder_that_is_not_a_run_is_one_error_line(tmp_path):
    r = run_tool(TOOL, tmp_path)
    assert r.returncode == 2 and r.stderr.count("error:") == 1 and "Traceback" not in r.stderr
