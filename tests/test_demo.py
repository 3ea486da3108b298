"""The demo's settings and CLI: a user's run writes nothing into the tracked docs/ folder."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import SimpleNamespace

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
