"""The demo's settings and CLI: a user's run writes nothing into the tracked docs/ folder."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import SimpleNamespace

import imageio.v2 as imageio
import numpy as np
from PIL import Image

from riskmap.experiments import demo

ROOT = Path(__file__).resolve().parent.parent


def _demo_cli():
    spec = importlib.util.spec_from_file_location("demo_cli", ROOT / "tools" / "demo.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_readme_png_is_opt_in(monkeypatch):
    assert demo.DemoSettings().readme_png is None
    cli = _demo_cli()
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


def test_sequence_phase_writes_the_costmap_video_and_strip(tmp_path, monkeypatch):
    """A tiny real drive (Blender, 3 frames at 64x48) becomes an MP4 of 3 frames and a strip;
    the README copy of the strip is written only on request."""
    monkeypatch.chdir(tmp_path)
    s = demo.DemoSettings(out=tmp_path / "demo", width=64, height=48, sequence_frames=3)
    out = demo.sequence_phase(s)
    reader = imageio.get_reader(out["video"], format="FFMPEG")
    try:
        assert reader.count_frames() == 3
    finally:
        reader.close()
    with Image.open(out["strip"]) as im:
        assert im.size[0] > im.size[1] > 0
    assert not (tmp_path / "docs").exists()
    s.readme_strip = Path("docs/demo_costmap_strip.png")
    demo.sequence_phase(s)  # the renders are kept: only the video is drawn again
    with Image.open(tmp_path / "docs" / "demo_costmap_strip.png") as im:
        assert im.mode == "P"


def test_cli_refuses_negative_sequence_frames(capsys):
    cli = _demo_cli()
    try:
        cli.main(["--sequence-frames", "-1"])
    except SystemExit as e:
        assert e.code == 2
    else:
        raise AssertionError("--sequence-frames -1 was accepted")
    assert "--sequence-frames" in capsys.readouterr().err
