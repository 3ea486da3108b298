"""Galleries: render grids with ground truth, safety colours, HTML page, wandb offline logging."""

from __future__ import annotations

import os
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from inprocess import REPO, load_tool, run_tool
from tiny_runs import offline_runs, read_wandb_records

from riskmap.classes import load_class_table
from riskmap.data.ground_truth import load_ground_truth
from riskmap.data.synthetic import write_raw_dataset
from riskmap.utils import colors as colors_mod
from riskmap.utils import visualizer

TOOL = "tools/gallery.py"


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


def test_render_gallery_grid_html_and_wandb(tmp_path, raw_renders, monkeypatch):
    out = tmp_path / "figs" / "renders.png"
    wandb_dir = tmp_path / "wandb_root"
    wandb_dir.mkdir()
    monkeypatch.setenv("WANDB_DIR", str(wandb_dir))
    monkeypatch.setenv("WANDB_MODE", "offline")
    cli = load_tool(TOOL)
    rc = cli.main(["--renders", str(raw_renders), "--out", str(out), "--max-images", "3",
                   "--cell-width", "192", "--wandb"])
    assert rc == 0
    grid = read_rgb(out)
    # 3 rows (renders) x 2 columns (render, ground truth); 96x72 cells scaled to 192x144.
    assert grid.shape[1] == visualizer.PAD + 2 * (192 + visualizer.PAD)
    assert grid.shape[0] == visualizer.HEADER + 3 * (visualizer.CAPTION + 144 + visualizer.PAD) \
        + visualizer.LEGEND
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
    assert media, f"no logged images under {wandb_dir}"
    assert any(read_rgb(m).shape == grid.shape for m in media)


def test_rerun_replaces_the_cells_folder_whole(tmp_path, raw_renders):
    out = tmp_path / "g.png"
    cli = load_tool(TOOL)
    assert cli.main(["--renders", str(raw_renders), "--out", str(out), "--max-images", "3"]) == 0
    assert cli.main(["--renders", str(raw_renders), "--out", str(out), "--max-images", "1"]) == 0
    assert len(list((tmp_path / "g_files").glob("row*.png"))) == 2  # no cells of the first run
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.html", "g.png", "g_files"]


def test_ground_truth_drawn_in_safety_colours(raw_renders):
    """Inside each ground-truth mask the drawn pixel is the blend of the render and the
    instance's safety colour (grey for classes that are background in safety)."""
    table = load_class_table()
    colors = colors_mod.safety_colors(table)
    raw = raw_renders / "layout_0000"
    seen = set()
    for stem in ("000000", "000001"):
        rgb = read_rgb(raw / "images" / f"{stem}.png")
        gt = load_ground_truth(raw, stem, table)
        assert gt["labels"], stem
        # No label text: it would cover small masks (the Instances test below draws labels).
        drawn = visualizer.draw_safety(rgb, gt["masks"], gt["boxes"], None, gt["safety"], table)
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
    colors = colors_mod.safety_colors(table)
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
    drawn = visualizer.draw_instances(background, inst, classes, safety_of, table)
    assert drawn.shape == background.shape
    for k, cls in enumerate(classes):
        # Lower half of the mask: below the label drawn at the box's top corner.
        patch = drawn[140:190, 80 * k + 20:80 * k + 60].reshape(-1, 3).astype(float)
        want = 0.5 * 40 + 0.5 * 255 * np.asarray(colors[safety_of[cls]])
        assert np.abs(np.median(patch, axis=0) - want).max() < 4, (grouping, cls)
    # One colour per safety class, the same in every grouping, and grey for non-safety classes.
    assert colors["human"] == colors_mod.SAFETY_PALETTE[table.grouping("safety").index("human")]
    assert colors[None] == colors_mod.BACKGROUND_COLOR
    assert len(set(colors.values())) == len(colors)


def test_labels_neither_overlap_nor_run_off_the_image():
    """Crowded boxes at the image's top-right corner (as racks in the demo's gallery): every
    label that is drawn lies inside the image, on no other label, at one readable size; the
    first ones (detectron2's highest scores) always get a place."""
    w, h = 256, 192
    boxes = np.array([[200, 0, 256, 60], [205, 2, 256, 58], [190, 10, 250, 80],
                      [230, 30, 256, 100], [10, 150, 60, 192], [0, 0, 40, 30]], float)
    labels = ["europallet 76%", "rack 63%", "rack 46%", "shelves 89%", "carton 30%",
              "door frame 33%"]
    colors = [colors_mod.SAFETY_PALETTE[i % 3] for i in range(len(labels))]
    drawn = visualizer.draw_labels(np.zeros((h, w, 3), np.uint8), boxes, labels, colors)
    assert drawn.shape == (h, w, 3)
    _, texts, spots = visualizer.label_layout((w, h), boxes, labels)
    assert texts == labels
    sizes = {(round(s[2] - s[0]), round(s[3] - s[1])) for s in spots if s is not None}
    assert {hgt for _, hgt in sizes} == {max(hgt for _, hgt in sizes)}  # one text size
    assert all(s is not None for s in spots[:4]), spots  # room for these near the corner
    placed = [s for s in spots if s is not None]
    for i, (x0, y0, x1, y1) in enumerate(placed):
        assert 0 <= x0 and x1 <= w and 0 <= y0 and y1 <= h, (labels[i], placed[i])
        for q in placed[i + 1:]:
            assert x1 <= q[0] or q[2] <= x0 or y1 <= q[1] or q[3] <= y0, (placed[i], q)
    for spot, rgb in zip(spots, colors):  # each tag is drawn where it was placed
        if spot is not None:
            x0, y0 = int(spot[0]), int(spot[1])
            assert tuple(drawn[y0 + 1, x0 + 1]) == tuple(round(255 * c) for c in rgb), spot
    # The label of a box at the right edge ends inside the image (detectron2 let it run off).
    (x0, _, x1, _), = visualizer.label_boxes([[240, 50, 256, 90]], [(80, 14)], (w, h))
    assert x1 <= w and x0 == w - 80


def test_bad_inputs_fail_clearly(tmp_path, raw_renders):
    # In this process: no detectron2 import each (tests/test_docs.py starts every tool once).
    r = run_tool(TOOL, "--renders", tmp_path, "--out", tmp_path / "x.png")
    assert r.returncode == 2 and "scene.json" in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "x.png").exists()
    r = run_tool(TOOL, "--images", tmp_path, "--out", tmp_path / "x.png")
    assert r.returncode != 0 and "--runs" in r.stderr
    r = run_tool(TOOL, "--images", tmp_path, "--runs", tmp_path / "nope", "--out",
                 tmp_path / "x.png")
    assert r.returncode == 2 and "no .png/.jpg/.jpeg" in r.stderr
    (tmp_path / "a.png").write_bytes(cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))[1])
    r = run_tool(TOOL, "--images", tmp_path, "--runs", tmp_path / "nope", "--out",
                 tmp_path / "x.png")
    assert r.returncode == 2 and "not a finished run" in r.stderr
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "x.html").exists()


def test_failure_half_way_leaves_no_partial_gallery(tmp_path, capsys):
    raw = write_raw_dataset(tmp_path / "raw", 2, width=48, height=32, seed=5)
    (raw / "index" / "000001.exr").write_bytes(b"not an exr")
    out = tmp_path / "out" / "g.png"
    rc = load_tool(TOOL).main(["--renders", str(raw), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "000001.exr" in err, err[-2000:]
    assert not out.parent.exists() or not any(out.parent.iterdir()), list(out.parent.iterdir())


# --- model gallery with real (tiny) trained runs -----------------------------------------------

# One run keeps the test short; the individual grouping maps onto every safety class and grey.
MODEL_RUNS = ("individual_plain",)


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    """A CPU run trained for one iteration with train_net.py on synthetic data."""
    from riskmap.data.coco_builder import build_coco

    root = tmp_path_factory.mktemp("tiny_sweep")
    raw = write_raw_dataset(root / "raw", 10, width=64, height=64, seed=0)
    datasets = root / "datasets"
    build_coco(raw, datasets / "cpu_demo", split=(6, 2, 2), seed=0, workers=1, progress=False)
    env = {"DETECTRON2_DATASETS": str(datasets), "WANDB_MODE": "disabled"}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    sweep = root / "runs" / "tiny"
    train_net = load_tool("train_net.py")
    try:
        for name in MODEL_RUNS:
            rc = train_net.cli(["--config-file", str(REPO / "configs" / "cpu" / f"{name}.yaml"),
                                "OUTPUT_DIR", str(sweep / name),
                                "RISKMAP.HEADS_EPOCHS", "0.5", "RISKMAP.ALL_EPOCHS", "0.0",
                                "RISKMAP.WANDB.ENABLED", "False", "DATALOADER.NUM_WORKERS", "0"])
            assert rc == 0 and (sweep / name / "results.json").is_file(), name
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return {"sweep": sweep, "images": raw / "images"}


def test_model_gallery_cells_are_each_runs_predictions(tmp_path, tiny_sweep, monkeypatch):
    """A cell shows the run's detection in its safety colour (from the class table and the
    palette), checked pixel by pixel against the input: the mask blended half and half with
    the colour, the box's side edges in the colour, the image unchanged away from both.
    --wandb logs to the project the run logged to (the CPU preset's riskmap-cpu)."""
    from riskmap.engine.predictor import RunPredictor

    table = load_class_table()
    run = tiny_sweep["sweep"] / MODEL_RUNS[0]
    image = sorted(tiny_sweep["images"].glob("*.png"))[0]
    rgb = read_rgb(image)
    bgr = np.ascontiguousarray(rgb[:, :, ::-1])
    # Only the most confident detection of the barely trained model: alone in the cell, its
    # pixels can be told apart. The threshold lies between the best two scores.
    scores = sorted(RunPredictor(run, score_thresh=0.0)(bgr).scores.tolist(), reverse=True)
    assert len(scores) >= 2 and scores[0] > scores[1], scores[:3]
    thresh = (scores[0] + scores[1]) / 2
    pred = RunPredictor(run, score_thresh=thresh)
    inst = pred(bgr)
    monkeypatch.setenv("WANDB_DIR", str(tmp_path / "wandb"))
    monkeypatch.setenv("WANDB_MODE", "offline")
    assert len(inst) == 1
    cls = pred.classes[int(inst.pred_classes[0])]
    safety = table.to_safety("individual")[cls]
    colour = 255 * np.asarray(colors_mod.BACKGROUND_COLOR if safety is None else
                              colors_mod.SAFETY_PALETTE[table.grouping("safety").index(safety)])

    out = tmp_path / "gallery.png"
    rc = load_tool(TOOL).main(["--images", str(tiny_sweep["images"]), "--runs", str(run),
                                "--out", str(out), "--max-images", "1", "--score-thresh",
                                repr(thresh), "--cell-width", "128", "--input-column",
                                "--wandb"])
    assert rc == 0
    (logged,) = offline_runs(tmp_path / "wandb")["gallery"]
    projects = {r.run.project for r in read_wandb_records(logged["file"])
                if r.WhichOneof("record_type") == "run"}
    assert projects == {"riskmap-cpu"}, projects
    grid = read_rgb(out)
    assert grid.shape[1] == visualizer.PAD + 2 * (128 + visualizer.PAD)  # input + the run
    assert grid.shape[0] == visualizer.HEADER + 1 * (visualizer.CAPTION + 128 + visualizer.PAD) \
        + visualizer.LEGEND
    page = out.with_suffix(".html")
    assert all(p.is_file() for p in html_links(page))
    text = page.read_text()
    assert MODEL_RUNS[0] in text and image.name in text
    (cell,) = (out.parent / "gallery_files").glob("row000_1_*.png")
    cell = read_rgb(cell).astype(float)
    s = 128 // rgb.shape[1]
    assert cell.shape == (rgb.shape[0] * s, 128, 3)
    base = np.repeat(np.repeat(rgb, s, axis=0), s, axis=1).astype(float)  # the input, scaled

    h, w = cell.shape[:2]
    x0, y0, x1, y1 = (inst.pred_boxes.tensor[0].numpy() * s).tolist()
    yy, xx = np.mgrid[:h, :w]
    mask = np.repeat(np.repeat(inst.pred_masks[0].numpy(), s, axis=0), s, axis=1)

    def near_box(margin):
        outer = (xx > x0 - margin) & (xx < x1 + margin) & (yy > y0 - margin) & (yy < y1 + margin)
        inner = (xx > x0 + margin) & (xx < x1 - margin) & (yy > y0 + margin) & (yy < y1 - margin)
        return outer & ~inner

    # The label's tag where visualizer.label_layout puts it (with a pixel of anti-aliasing).
    (lx0, ly0, lx1, ly1), = visualizer.label_layout(
        (w, h), [[x0, y0, x1, y1]], [f"{cls} {float(inst.scores[0]) * 100:.0f}%"])[2]
    label = (xx > lx0 - 2) & (xx < lx1 + 2) & (yy > ly0 - 2) & (yy < ly1 + 2)
    grown = cv2.dilate(mask.astype(np.uint8), np.ones((9, 9))) > 0
    away = ~grown & ~near_box(6) & ~label
    assert away.sum() > 0.2 * h * w
    assert np.abs(cell[away] - base[away]).max() <= 2

    checked = []
    inside = (cv2.erode(mask.astype(np.uint8), np.ones((7, 7))) > 0) & ~near_box(6) & ~label
    if inside.sum() >= 20:
        want = 0.5 * base[inside] + 0.5 * colour
        assert np.median(np.abs(cell[inside] - want).max(axis=1)) < 4
        checked.append(f"mask {inside.sum()} px")

    # The top and left edges (away from the label and the other corners): pulled at least
    # half way from the input to the colour.
    top = np.arange(int(x0 + 3), int(x1 - 3))
    left = np.arange(int(y0 + 3), int(y1 - 3))
    edges = {"top": (np.full(len(top), round(y0)), top),
             "left": (left, np.full(len(left), round(x0)))}
    for side, (ys_, xs_) in edges.items():
        keep = (ys_ >= 0) & (ys_ < h) & (xs_ >= 0) & (xs_ < w)
        keep[keep] &= ~label[ys_[keep], xs_[keep]]
        ys_, xs_ = ys_[keep], xs_[keep]
        if len(ys_) < 4:
            continue
        got, under = cell[ys_, xs_], base[ys_, xs_]
        closer = (np.linalg.norm(got - colour, axis=1)
                  <= 0.6 * np.linalg.norm(under - colour, axis=1) + 8)
        assert closer.mean() > 0.9, (side, got[:3], under[:3], colour)
        checked.append(f"{side} edge {len(ys_)} px")
    assert checked, ("nothing but the background was checked", (x0, y0, x1, y1), mask.sum())
