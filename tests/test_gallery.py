"""Galleries: render grids with ground truth, safety colours, HTML page, wandb offline logging."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from riskmap import gallery
from riskmap.classes import load_class_table
from riskmap.synthetic import write_raw_dataset

REPO = Path(__file__).resolve().parent.parent
TOOL = REPO / "tools" / "gallery.py"


def run_tool(*args, env=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TOOL), *map(str, args)], capture_output=True,
                          text=True, cwd=REPO, timeout=300, env={**os.environ, **(env or {})})


def read_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None, path
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def html_links(page: Path) -> list[Path]:
    refs = re.findall(r'(?:src|href)="([^"]+)"', page.read_text())
    assert refs
    return [page.parent / r for r in refs]


@pytest.fixture(scope="module")
def raw_renders(tmp_path_factory) -> Path:
    """The renderer's output layout: two raw folders (layouts) of synthetic renders."""
    out = tmp_path_factory.mktemp("renders")
    write_raw_dataset(out / "layout_0000", 2, width=96, height=72, seed=3)
    write_raw_dataset(out / "layout_0001", 2, width=96, height=72, seed=4, first_stem=2)
    return out


def test_render_gallery_grid_html_and_wandb(tmp_path, raw_renders):
    out = tmp_path / "figs" / "renders.png"
    wandb_dir = tmp_path / "wandb_root"
    wandb_dir.mkdir()
    proc = run_tool("--renders", raw_renders, "--out", out, "--max-images", 3,
                    "--cell-width", 192, "--wandb",
                    env={"WANDB_DIR": str(wandb_dir), "WANDB_MODE": "offline"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    grid = read_rgb(out)
    # 3 rows (renders) x 2 columns (render, ground truth); 96x72 cells scaled to 192x144.
    assert grid.shape[1] == gallery.PAD + 2 * (192 + gallery.PAD)
    assert grid.shape[0] == gallery.HEADER + 3 * (gallery.CAPTION + 144 + gallery.PAD) \
        + gallery.LEGEND
    page = out.with_suffix(".html")
    links = html_links(page)
    assert all(p.is_file() for p in links), [p for p in links if not p.is_file()]
    cells = sorted((out.parent / "renders_files").glob("row*.png"))
    assert len(cells) == 3 * 2 and set(cells) <= {p.resolve() for p in links} | set(links)
    # The render column holds the render itself, at full (here: upscaled to cell) size.
    first = read_rgb(raw_renders / "layout_0000" / "images" / "000000.png")
    assert np.array_equal(read_rgb(cells[0]), first)
    # The third row comes from the second layout.
    assert "layout_0001/000002" in page.read_text()
    # The ground-truth cell differs from the render: instances were drawn on it.
    gt = read_rgb(cells[1])
    assert gt.shape == (144, 192, 3)
    assert np.abs(cv2.resize(first, (192, 144)).astype(int) - gt).mean() > 5
    media = list(wandb_dir.glob("wandb/offline-run-*/files/media/images/*.png"))
    assert media, f"no logged images under {wandb_dir}: {proc.stdout}"
    assert any(read_rgb(m).shape == grid.shape for m in media)


def test_ground_truth_drawn_in_safety_colours(raw_renders):
    """Inside each ground-truth mask the drawn pixel is the blend of the render and the
    instance's safety colour (grey for classes that are background in safety)."""
    table = load_class_table()
    colors = gallery.safety_colors(table)
    raw = raw_renders / "layout_0000"
    seen = set()
    for stem in ("000000", "000001"):
        rgb = read_rgb(raw / "images" / f"{stem}.png")
        gt = gallery.load_ground_truth(raw, stem, table)
        assert gt["labels"], stem
        # No label text: it would cover small masks (the Instances test below draws labels).
        drawn = gallery.draw_safety(rgb, gt["masks"], gt["boxes"], None, gt["safety"], table)
        assert drawn.shape == rgb.shape
        # Masks are drawn largest first, so later (smaller) ones overlap: test visible pixels
        # owned by a single instance, away from outlines and boxes.
        owner = np.full(rgb.shape[:2], -1)
        for i, m in enumerate(gt["masks"]):
            owner[m & (owner == -1)] = i
        for i, (mask, s) in enumerate(zip(gt["masks"], gt["safety"])):
            only = cv2.erode((mask & (owner == i)).astype(np.uint8), np.ones((7, 7)))
            others = np.zeros_like(only, dtype=bool)
            for j, (m, (x0, y0, x1, y1)) in enumerate(zip(gt["masks"], gt["boxes"])):
                if j != i:
                    others |= cv2.dilate(m.astype(np.uint8), np.ones((5, 5))) > 0
                # Box outlines are drawn opaque, also the instance's own.
                outline = np.zeros_like(others)
                outline[max(y0 - 4, 0):y1 + 4, max(x0 - 4, 0):x1 + 4] = True
                outline[y0 + 4:y1 - 4, x0 + 4:x1 - 4] = False
                others |= outline
            ys, xs = np.nonzero(only.astype(bool) & ~others)
            if len(ys) < 20:
                continue
            want = 0.5 * rgb[ys, xs] + 0.5 * 255 * np.asarray(colors[s])
            err = np.abs(drawn[ys, xs].astype(float) - want).max(axis=1)
            assert np.median(err) < 4, (stem, gt["labels"][i], s)
            seen.add(s)
    assert len(seen) >= 2


@pytest.mark.parametrize("grouping", ["individual", "type", "safety"])
def test_instances_coloured_by_safety_class_in_every_grouping(grouping):
    """Known Instances through the model drawing path: each class gets its safety colour."""
    from detectron2.structures import Boxes, Instances

    table = load_class_table()
    classes = list(table.grouping(grouping).classes)
    safety_of = table.to_safety(grouping)
    colors = gallery.safety_colors(table)
    h, w = 240, 80 * len(classes)
    masks, boxes = [], []
    for k in range(len(classes)):
        m = np.zeros((h, w), bool)
        m[60:200, 80 * k + 10:80 * k + 70] = True
        masks.append(m)
        boxes.append([80 * k + 10, 60, 80 * k + 70, 200])
    inst = Instances((h, w))
    inst.pred_boxes = Boxes(torch.tensor(boxes, dtype=torch.float32))
    inst.pred_classes = torch.arange(len(classes))
    inst.scores = torch.full((len(classes),), 0.9)
    inst.pred_masks = torch.from_numpy(np.stack(masks))
    background = np.full((h, w, 3), 40, np.uint8)
    drawn = gallery.draw_instances(background, inst, classes, safety_of, table)
    assert drawn.shape == background.shape
    for k, cls in enumerate(classes):
        # Lower half of the mask: below the label drawn at the box's top corner.
        patch = drawn[140:190, 80 * k + 20:80 * k + 60].reshape(-1, 3).astype(float)
        want = 0.5 * 40 + 0.5 * 255 * np.asarray(colors[safety_of[cls]])
        assert np.abs(np.median(patch, axis=0) - want).max() < 4, (grouping, cls)
    # One colour per safety class, the same in every grouping, and grey for non-safety classes.
    assert colors["human"] == gallery.SAFETY_PALETTE[table.grouping("safety").index("human")]
    assert colors[None] == gallery.BACKGROUND_COLOR
    assert len(set(colors.values())) == len(colors)


def test_bad_inputs_fail_clearly(tmp_path, raw_renders):
    proc = run_tool("--renders", tmp_path, "--out", tmp_path / "x.png")
    assert proc.returncode == 2 and "scene.json" in proc.stderr
    assert not (tmp_path / "x.png").exists()
    proc = run_tool("--images", tmp_path, "--out", tmp_path / "x.png")
    assert proc.returncode != 0 and "--runs" in proc.stderr
    proc = run_tool("--images", tmp_path, "--runs", tmp_path / "nope", "--out", tmp_path / "x.png")
    assert proc.returncode == 2 and "no .png/.jpg/.jpeg" in proc.stderr
    (tmp_path / "a.png").write_bytes(cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))[1])
    proc = run_tool("--images", tmp_path, "--runs", tmp_path / "nope", "--out", tmp_path / "x.png")
    assert proc.returncode == 2 and "not a finished run" in proc.stderr
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "x.html").exists()
