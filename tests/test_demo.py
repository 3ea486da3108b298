"""The demo's settings and CLI: a user's run writes nothing into the tracked docs/ folder."""

from __future__ import annotations

import shutil
from pathlib import Path
from types import SimpleNamespace

import imageio.v2 as imageio
import numpy as np
from inprocess import load_tool
from PIL import Image

from riskmap.experiments import demo


def test_readme_png_is_opt_in(monkeypatch):
    assert demo.DemoSettings().readme_png is None
    cli = load_tool("tools/demo.py")
    seen = []
    # The full demo takes minutes; only the settings the CLI hands over are checked here.
    monkeypatch.setattr(cli, "run_demo", lambda s: seen.append(s) or {"unfinished_runs": []})
    assert cli.main([]) == 0
    assert seen[-1].readme_png is None
    assert cli.main(["--readme-png", "docs/demo_gallery.png"]) == 0
    assert seen[-1].readme_png == Path("docs/demo_gallery.png")


def test_gallery_phase_copies_for_the_readme_only_on_request(tmp_path, monkeypatch):
    """gallery_phase with default settings leaves docs/ alone; --readme-png writes the copy."""
    import riskmap.experiments.gallery

    def fake_gallery(images, runs, out, **kw):  # stands in for the model inference
        out.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(np.full((20, 30, 3), 120, np.uint8)).save(out)

    monkeypatch.setattr(riskmap.experiments.gallery, "make_gallery", fake_gallery)
    monkeypatch.setattr(demo, "held_out_images", lambda *a, **k: [])
    monkeypatch.chdir(tmp_path)  # docs/ relative to the working folder, as in a clone
    plan = SimpleNamespace(runs=[SimpleNamespace(name="safety_aug", finished=True,
                                                 output_dir=str(tmp_path / "run"))])
    s = demo.DemoSettings(out=tmp_path / "demo")
    out = demo.gallery_phase(s, tmp_path / "ds", plan)
    assert out is not None and out.is_file()
    assert not (tmp_path / "docs").exists()
    s = demo.DemoSettings(out=tmp_path / "demo", readme_png=Path("docs/demo_gallery.png"))
    demo.gallery_phase(s, tmp_path / "ds", plan)
    with Image.open(tmp_path / "docs" / "demo_gallery.png") as im:
        assert im.mode == "P" and im.size == (30, 20)


def test_scenario_drives_give_tables_3_and_4_and_the_drive_videos(tiny_sweep,
                                                                  scenario_drives, tmp_path,
                                                                  monkeypatch):
    """Two tiny real scenario drives (Blender, 3 frames each at 64x48) and a really trained
    run: one pass writes Table 3 with its drive section, Table 4 with its drive problems and
    the drive's videos (3 frames) and strips; the README copy is written only on request."""
    sweep, datasets = tiny_sweep
    drives = scenario_drives
    assert len(list(drives.glob("layout_*/sequence.json"))) == 2
    monkeypatch.chdir(tmp_path)
    s = demo.DemoSettings(out=sweep, width=64, height=48, sequence_frames=3, samples=1,
                          scenarios=("standing", "head_on"))
    params = demo.load_params(demo.costmap_params_file(s))
    assert params.obstacle_max_range == 8.0 and params.raytrace_max_range == 10.0
    out = demo.evaluation_phase(s, datasets, params, drives)
    assert set(out["frames"]["table3"]["source"]) == {"test frames", "fused drive"}
    t4 = out["frames"]["table4"]
    assert {"test frames", "scenario drives"} <= set(t4["source"])
    assert "Table 4, scenario drives" in out["table4_md"].read_text()
    reader = imageio.get_reader(out["costmap_drive_safety_plain_video"], format="FFMPEG")
    try:
        assert reader.count_frames() == 3
    finally:
        reader.close()
    assert "costmap_drive_truth_video" not in out  # the truth's strip only
    for tag in ("truth", "safety_plain"):
        with Image.open(out[f"costmap_drive_{tag}_strip"]) as im:
            assert im.size[0] > im.size[1] > 0
    assert not (tmp_path / "docs").exists()
    s.readme_strip = Path("docs/demo_costmap_strip.png")
    demo.evaluation_phase(s, datasets, params, drives)
    with Image.open(tmp_path / "docs" / "demo_costmap_strip.png") as im:
        assert im.mode == "P"


def test_costmap_phase_copies_its_figures_for_the_readme_only_on_request(tiny_sweep, tmp_path,
                                                                          monkeypatch):
    """The costmap figures of a held-out render (truth, and the trained run's detections) go
    to docs/ as palette copies only with --readme-strip, beside the strip."""
    sweep, datasets = tiny_sweep
    monkeypatch.chdir(tmp_path)
    s = demo.DemoSettings(out=sweep)
    params = demo.load_params(demo.costmap_params_file(s))
    raw = tmp_path / "renders"  # the demo's renders lie in layout folders
    shutil.copytree(datasets.parent / "raw", raw / "layout_0000")
    out = demo.costmap_phase(s, datasets / "cpu_demo", raw, params)
    assert out["figure"].is_file() and out["safety_plain_figure"].is_file()
    assert not (tmp_path / "docs").exists()
    s.readme_strip = Path("docs/demo_costmap_strip.png")
    out = demo.costmap_phase(s, datasets / "cpu_demo", raw, params)
    for name, source in (("demo_costmap.png", out["safety_plain_figure"]),
                         ("demo_costmap_truth.png", out["figure"])):
        with Image.open(tmp_path / "docs" / name) as im, Image.open(source) as full:
            assert im.mode == "P" and im.size == full.size, name


def test_cli_refuses_negative_sequence_frames(capsys):
    cli = load_tool("tools/demo.py")
    try:
        cli.main(["--sequence-frames", "-1"])
    except SystemExit as e:
        assert e.code == 2
    else:
        raise AssertionError("--sequence-frames -1 was accepted")
    assert "--sequence-frames" in capsys.readouterr().err
