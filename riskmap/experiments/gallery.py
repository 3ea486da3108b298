"""Inference and ground-truth galleries: image grids drawn with detectron2's Visualizer.

Every instance is coloured by its safety class (one fixed colour per safety class, the same for
every grouping, so columns of models trained on different groupings compare at a glance);
classes that are background in the safety grouping are drawn in a neutral grey. Two kinds:

- model gallery (the paper's Fig. 1): rows are images of a folder, columns are finished runs,
  each cell that run's predictions (``riskmap.engine.predictor.RunPredictor``);
- render gallery (the paper's Fig. 5): rows are dataset renders of the raw format, columns are
  the render and its ground truth from the index EXR and ``scene.json``.

Each gallery is a PNG grid, an HTML page beside it (``<out>.html``) linking the full-size
cells kept in ``<out stem>_files/``, and optionally a wandb run logging the grid.
Coordinates are pixels; masks are (H, W) bool arrays.
"""

from __future__ import annotations

import html
import json
import os
import shutil
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from riskmap.classes import BACKGROUND, INDIVIDUAL, SAFETY, ClassTable, load_class_table
from riskmap.utils.atomic import atomic_path, write_text

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
# One colour per safety class, in the class table's safety id order (static, dynamic, human):
# blue, amber, red. Further safety classes (if the table grows) take matplotlib's tab10.
SAFETY_PALETTE = ((0.12, 0.42, 0.85), (1.00, 0.62, 0.00), (0.86, 0.08, 0.14))
BACKGROUND_COLOR = (0.60, 0.60, 0.60)  # background in the safety grouping
MASK_ALPHA = 0.5

PAD = 8  # pixels between cells and around the grid
HEADER = 40  # column-title strip at the top
CAPTION = 24  # row-title strip above each row
LEGEND = 28  # colour-key strip at the bottom
TEXT_COLOR = (30, 30, 30)
GRID_BACKGROUND = (255, 255, 255)


class GalleryError(ValueError):
    """Bad gallery input: no images, a run that cannot predict, a broken raw folder."""


def safety_colors(table: ClassTable | None = None) -> dict[str | None, tuple[float, float, float]]:
    """Safety class -> RGB colour (0-1); ``None`` (background in safety) -> grey."""
    table = table or load_class_table()
    out: dict[str | None, tuple[float, float, float]] = {None: BACKGROUND_COLOR}
    for i, name in enumerate(table.grouping(SAFETY).classes):
        if i < len(SAFETY_PALETTE):
            out[name] = SAFETY_PALETTE[i]
        else:
            import matplotlib

            out[name] = tuple(matplotlib.colormaps["tab10"](i % 10)[:3])
    return out


def mask_box(mask: np.ndarray) -> list[int]:
    """Bounding box x0, y0, x1, y1 (pixels, x1/y1 exclusive) of a non-empty (H, W) mask."""
    ys, xs = np.nonzero(mask)
    return [int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1]


def draw_safety(image_rgb: np.ndarray, masks: Sequence[np.ndarray] | None, boxes, labels,
                safety: Sequence[str | None], table: ClassTable | None = None,
                scale: float = 1.0) -> np.ndarray:
    """Draw instances on an RGB uint8 image, each coloured by its safety class.

    ``masks``: (H, W) bool arrays or None; ``boxes``: (N, 4) x0, y0, x1, y1 in pixels of the
    input (None: the masks' bounding boxes); ``labels``: N strings or None (no text);
    ``safety``: N safety class names (None: background in the safety grouping).
    Returns the drawn RGB uint8 image, ``scale`` times the input size (a scale above 1 draws
    small images with finer lines and text).
    """
    from detectron2.utils.visualizer import ColorMode, Visualizer

    colors = safety_colors(table)
    unknown = sorted({s for s in safety if s not in colors}, key=str)
    if unknown:
        raise GalleryError(f"unknown safety classes {unknown}; valid: "
                           + ", ".join(str(k) for k in colors if k))
    vis = Visualizer(np.ascontiguousarray(image_rgb), metadata=None, scale=scale,
                     instance_mode=ColorMode.IMAGE)
    if len(safety) == 0:
        return vis.output.get_image()
    assigned = [colors[s] for s in safety]
    if boxes is None and masks is not None:
        boxes = [mask_box(m) for m in masks]
    if masks is not None:
        # Masks one by one, largest first: overlay_instances fills a mask's holes (it draws
        # every contour as a filled polygon), which would paint a door frame over its door.
        for i in np.argsort([-np.count_nonzero(m) for m in masks], kind="stable"):
            vis.draw_binary_mask(np.asarray(masks[i], dtype=np.uint8), color=assigned[i],
                                 edge_color=assigned[i], alpha=MASK_ALPHA, area_threshold=0)
    out = vis.overlay_instances(
        boxes=None if boxes is None else np.asarray(boxes, dtype=np.float32).reshape(-1, 4),
        labels=None if labels is None else list(labels),
        assigned_colors=assigned,
        alpha=MASK_ALPHA,
    )
    return out.get_image()


def draw_instances(image_rgb: np.ndarray, instances, classes: Sequence[str],
                   safety_of: dict[str, str | None], table: ClassTable | None = None,
                   scale: float = 1.0) -> np.ndarray:
    """Draw detectron2 ``Instances`` (pred_classes, scores, pred_boxes, pred_masks optional).

    ``classes``: the run's thing classes (0-based ids); ``safety_of``: class -> safety class.
    Labels read "<class> <score>%". ``scale`` as in :func:`draw_safety`.
    """
    n = len(instances)
    fields = instances.get_fields()
    cls = fields["pred_classes"].tolist() if n else []
    names = [classes[c] for c in cls]
    scores = fields["scores"].tolist() if "scores" in fields else [None] * n
    labels = [name if s is None else f"{name} {s * 100:.0f}%" for name, s in zip(names, scores)]
    boxes = fields["pred_boxes"].tensor.numpy() if "pred_boxes" in fields else None
    masks = None
    if "pred_masks" in fields:
        masks = [m for m in fields["pred_masks"].numpy().astype(bool)]
    return draw_safety(image_rgb, masks, boxes, labels, [safety_of.get(c) for c in names], table,
                       scale)


def draw_scale(image: np.ndarray, cell_width: int) -> float:
    """Drawing scale that gives a small image at least the grid's cell width (never below 1)."""
    return max(1.0, cell_width / image.shape[1])


def list_images(folder: str | os.PathLike, max_images: int | None = None) -> list[Path]:
    """JPEG/PNG files of ``folder`` (not recursive), sorted by name, at most ``max_images``."""
    folder = Path(folder)
    if not folder.is_dir():
        raise GalleryError(f"image folder {folder} not found")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise GalleryError(f"{folder}: no .png/.jpg/.jpeg images")
    return files[:max_images] if max_images else files


def read_rgb(path: Path) -> np.ndarray:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise GalleryError(f"{path}: cannot read the image (corrupt or not an image)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


# --- ground truth of the raw dataset format ------------------------------------------------


def find_raw_dirs(raw: str | os.PathLike) -> list[Path]:
    """A raw folder (with scene.json) or the renderer's output holding ``layout_*/`` folders."""
    raw = Path(raw)
    if (raw / "scene.json").is_file():
        return [raw]
    dirs = sorted(p.parent for p in raw.glob("*/scene.json"))
    if not dirs:
        raise GalleryError(f"{raw}: no scene.json in it or in its subfolders; pass a raw folder "
                           "(images/, index/, scene.json) or the renderer's output folder")
    return dirs


def render_stems(raw: str | os.PathLike, max_images: int | None = None) -> list[tuple[Path, str]]:
    """(raw folder, stem) of renders that have both ``images/<stem>.png`` and an index EXR."""
    out = []
    for d in find_raw_dirs(raw):
        for png in sorted((d / "images").glob("*.png")):
            if (d / "index" / f"{png.stem}.exr").is_file():
                out.append((d, png.stem))
    if not out:
        raise GalleryError(f"{raw}: no render with both images/<stem>.png and index/<stem>.exr")
    return out[:max_images] if max_images else out


def load_ground_truth(raw_dir: str | os.PathLike, stem: str,
                      table: ClassTable | None = None) -> dict:
    """Ground truth of one render: ``masks``, ``boxes`` (x0, y0, x1, y1 px), ``labels``
    (individual classes) and ``safety`` (safety class or None), largest instance first.

    Pass indices present in the index EXR but missing from ``scene.json``, and objects of
    category ``background``, are not objects and are skipped.
    """
    from riskmap.data.exr import read_index

    table = table or load_class_table()
    raw_dir = Path(raw_dir)
    scene_path = raw_dir / "scene.json"
    try:
        instances = json.loads(scene_path.read_text())["instances"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise GalleryError(
            f"{scene_path}: unreadable or without an 'instances' object ({e})"
        ) from None
    index = read_index(raw_dir / "index" / f"{stem}.exr")
    to_safety = table.to_safety(INDIVIDUAL)
    out = {"masks": [], "boxes": [], "labels": [], "safety": []}
    for idx in np.unique(index):
        entry = instances.get(str(int(idx)))
        if idx == 0 or entry is None:
            continue
        category = entry.get("category") if isinstance(entry, dict) else None
        if category == BACKGROUND:
            continue
        try:
            table.check_individual(category, where=f"{scene_path} (instance {int(idx)})")
        except ValueError as e:
            raise GalleryError(str(e)) from None
        mask = index == idx
        out["masks"].append(mask)
        out["boxes"].append(mask_box(mask))
        out["labels"].append(category)
        out["safety"].append(to_safety[category])
    order = np.argsort([-m.sum() for m in out["masks"]], kind="stable")
    return {k: [v[i] for i in order] for k, v in out.items()}


# --- grid, HTML page and wandb ---------------------------------------------------------------


@dataclass
class Gallery:
    """A written gallery: the grid PNG, the HTML page and the full-size cell files."""

    png: Path
    html: Path
    size: tuple[int, int]  # grid (width, height) in pixels
    col_titles: list[str]
    row_titles: list[str]
    cells: list[list[Path]]  # [row][col] full-size cell images
    inputs: list[Path] = field(default_factory=list)  # per row: the input image (copied)
    cell_boxes: list[list[tuple[int, int, int, int]]] = field(default_factory=list)  # x0,y0,x1,y1
    wandb_dir: Path | None = None


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow without FreeType: fixed bitmap font
        return ImageFont.load_default()


def _fit_text(draw, text: str, width: int, font) -> str:
    while text and draw.textlength(text, font=font) > width:
        text = text[:-2] + "\u2026" if len(text) > 2 else ""
    return text


def compose_grid(rows: list[list[np.ndarray]], col_titles: Sequence[str],
                 row_titles: Sequence[str], cell_width: int = 400,
                 legend: dict[str, tuple[float, float, float]] | None = None,
                 ) -> tuple[np.ndarray, list[list[tuple[int, int, int, int]]]]:
    """Lay RGB cells out as a grid with column titles on top and a title strip above each row.

    Every cell is resized to ``cell_width`` pixels (aspect kept); a row is as tall as its
    tallest cell. Grid width = PAD + n_cols * (cell_width + PAD), height = HEADER + the sum
    over rows of (CAPTION + row height + PAD), + LEGEND with a ``legend`` (name -> RGB 0-1).
    Returns the RGB grid and each cell's box (x0, y0, x1, y1) in grid pixels.
    """
    from PIL import Image, ImageDraw

    n_cols = len(col_titles)
    if any(len(r) != n_cols for r in rows):
        raise GalleryError("every gallery row needs one cell per column")
    scaled = [[thumbnail(c, cell_width) for c in r] for r in rows]
    heights = [max(c.shape[0] for c in r) for r in scaled]
    width = PAD + n_cols * (cell_width + PAD)
    height = HEADER + sum(CAPTION + h + PAD for h in heights) + (LEGEND if legend else 0)
    grid = np.full((height, width, 3), GRID_BACKGROUND, np.uint8)
    boxes: list[list[tuple[int, int, int, int]]] = []
    y = HEADER
    for r, h in zip(scaled, heights):
        y += CAPTION
        boxes.append([])
        for j, cell in enumerate(r):
            x = PAD + j * (cell_width + PAD)
            grid[y:y + cell.shape[0], x:x + cell_width] = cell
            boxes[-1].append((x, y, x + cell_width, y + cell.shape[0]))
        y += h + PAD
    canvas = Image.fromarray(grid)
    draw = ImageDraw.Draw(canvas)
    title_font, row_font = _font(20), _font(14)
    for j, title in enumerate(col_titles):
        x = PAD + j * (cell_width + PAD)
        draw.text((x + cell_width / 2, HEADER / 2), _fit_text(draw, title, cell_width, title_font),
                  fill=TEXT_COLOR, font=title_font, anchor="mm")
    for title, row in zip(row_titles, boxes):
        x0, y0 = row[0][0], row[0][1]
        draw.text((x0, y0 - CAPTION / 2), _fit_text(draw, title, width - 2 * PAD, row_font),
                  fill=TEXT_COLOR, font=row_font, anchor="lm")
    if legend:
        x, yc, box = PAD, height - LEGEND / 2, 14
        for name, rgb in legend.items():
            fill = tuple(round(255 * c) for c in rgb)
            draw.rectangle((x, yc - box / 2, x + box, yc + box / 2), fill=fill)
            x += box + 4
            draw.text((x, yc), name, fill=TEXT_COLOR, font=row_font, anchor="lm")
            x += draw.textlength(name, font=row_font) + 14
    return np.asarray(canvas), boxes


def _write_png(path: Path, rgb: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise GalleryError(f"{path}: cannot write the image")


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in text)


def _legend_html(table: ClassTable | None) -> str:
    items = []
    for name, (r, g, b) in safety_colors(table).items():
        swatch = f"rgb({r * 255:.0f},{g * 255:.0f},{b * 255:.0f})"
        label = html.escape(name or "background (not a safety class)")
        items.append(f'<span class="key"><span style="background:{swatch}"></span>{label}</span>')
    return " ".join(items)


def thumbnail(image: np.ndarray, cell_width: int) -> np.ndarray:
    """``image`` resized to ``cell_width`` pixels wide, aspect kept (the grid's cell)."""
    h, w = image.shape[:2]
    if w == cell_width:
        return image
    return cv2.resize(image, (cell_width, max(1, round(h * cell_width / w))),
                      interpolation=cv2.INTER_AREA)


def write_gallery(rows: Iterable[tuple[str, list[np.ndarray], Path | None]],
                  col_titles: Sequence[str], out_png: str | os.PathLike, cell_width: int = 400,
                  title: str = "gallery", table: ClassTable | None = None) -> Gallery:
    """Write the grid PNG, its full-size cells and an HTML page ``<out_png>.html`` beside it.

    ``rows`` yields (row title, full-size RGB cells one per column, source image file or
    None); a source file is copied next to the cells and linked. Rows are consumed one at a
    time (only thumbnails are kept), so a generator keeps memory flat for large photos.
    """
    out_png = Path(out_png)
    if out_png.suffix.lower() != ".png":
        raise GalleryError(f"{out_png}: the gallery output must be a .png file")
    files_dir = out_png.with_name(f"{out_png.stem}_files")
    # Cells go to a temp folder that replaces files_dir only once every row is drawn, so a
    # failure half-way leaves the previous gallery whole.
    staging = out_png.with_name(f".{files_dir.name}.tmp{os.getpid()}")
    shutil.rmtree(staging, ignore_errors=True)
    cells: list[list[Path]] = []
    copied: list[Path] = []
    thumbs: list[list[np.ndarray]] = []
    row_titles: list[str] = []
    try:
        for i, (row_title, row, src) in enumerate(rows):
            if len(row) != len(col_titles):
                raise GalleryError("every gallery row needs one cell per column")
            staging.mkdir(parents=True, exist_ok=True)
            row_titles.append(row_title)
            cells.append([])
            for j, img in enumerate(row):
                name = f"row{i:03d}_{j}_{_slug(col_titles[j])}.png"
                _write_png(staging / name, img)
                cells[-1].append(files_dir / name)
            thumbs.append([thumbnail(img, cell_width) for img in row])
            if src is not None:
                name = f"row{i:03d}_input{Path(src).suffix.lower()}"
                shutil.copyfile(src, staging / name)
                copied.append(files_dir / name)
        if not cells:
            raise GalleryError(f"{out_png}: no images to draw")
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    shutil.rmtree(files_dir, ignore_errors=True)
    os.replace(staging, files_dir)
    legend = {name or "background": c for name, c in safety_colors(table).items()}
    legend = {k: legend[k] for k in [*list(legend)[1:], "background"]}  # background last
    grid, boxes = compose_grid(thumbs, col_titles, row_titles, cell_width, legend)
    html_path = out_png.with_suffix(".html")
    rel = lambda p: Path(os.path.relpath(p, html_path.parent)).as_posix()
    head = "".join(f"<th>{html.escape(t)}</th>" for t in col_titles)
    body = []
    for i, row_title in enumerate(row_titles):
        name = html.escape(row_title)
        if len(copied) == len(cells):
            name = f'<a href="{html.escape(rel(copied[i]))}">{name}</a>'
        tds = "".join(
            f'<td><a href="{html.escape(rel(p))}"><img src="{html.escape(rel(p))}" '
            f'alt="{html.escape(col_titles[j])}: {html.escape(row_title)}"></a></td>'
            for j, p in enumerate(cells[i]))
        body.append(f'<tr><th class="row">{name}</th>{tds}</tr>')
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>
body {{ font-family: sans-serif; margin: 1em; }}
table {{ border-collapse: collapse; }}
td, th {{ padding: 4px; vertical-align: top; }}
th.row {{ text-align: left; font-weight: normal; max-width: 12em; word-break: break-all; }}
img {{ width: {cell_width}px; }}
.key {{ margin-right: 1.2em; }}
.key span {{ display: inline-block; width: 1em; height: 1em; margin-right: .3em;
  vertical-align: middle; }}
</style></head><body>
<h1>{html.escape(title)}</h1>
<p>Colour = safety class: {_legend_html(table)}. Click a cell for the full-size image;
the whole grid: <a href="{html.escape(rel(out_png))}">{html.escape(out_png.name)}</a>.</p>
<table><tr><th></th>{head}</tr>
{chr(10).join(body)}
</table></body></html>
"""
    write_text(html_path, page)
    _write_png(out_png, grid)
    return Gallery(out_png, html_path, (grid.shape[1], grid.shape[0]), list(col_titles),
                   list(row_titles), cells, copied, boxes)


def wandb_mode(mode: str | None = None) -> str:
    """``mode``, else ``$WANDB_MODE``, else online with an API key, else offline."""
    from riskmap.engine.wandb_writer import has_api_key

    mode = mode or os.environ.get("WANDB_MODE", "")
    if mode in ("online", "offline", "disabled"):
        return mode
    return "online" if has_api_key() else "offline"


def log_to_wandb(gallery: Gallery, project: str = "riskmap", entity: str | None = None,
                 group: str | None = None, mode: str | None = None,
                 name: str | None = None) -> Path:
    """Log the grid (key ``gallery``) and a table of the cells to a wandb run; its folder.

    wandb's files go to ``$WANDB_DIR`` if set, else beside the gallery PNG.
    """
    import wandb

    wandb_dir = Path(os.environ.get("WANDB_DIR") or gallery.png.parent)
    wandb_dir.mkdir(parents=True, exist_ok=True)
    run = wandb.init(project=project, entity=entity, group=group, name=name, dir=str(wandb_dir),
                     job_type="gallery", mode=wandb_mode(mode), reinit="create_new",
                     config={"columns": gallery.col_titles, "rows": gallery.row_titles})
    try:
        cells = wandb.Table(columns=["image", *gallery.col_titles])
        for title, row in zip(gallery.row_titles, gallery.cells):
            cells.add_data(title, *[wandb.Image(str(p)) for p in row])
        run.log({"gallery": wandb.Image(str(gallery.png), caption=gallery.png.name),
                 "gallery_cells": cells})
        run_dir = Path(run.dir).parent
    finally:
        run.finish()
    gallery.wandb_dir = run_dir
    return run_dir


# --- the two galleries ------------------------------------------------------------------------


def make_gallery(images: str | os.PathLike | Sequence[str | os.PathLike],
                 run_dirs: Sequence[str | os.PathLike], out_png: str | os.PathLike,
                 score_thresh: float = 0.5, max_images: int | None = None,
                 cell_width: int = 400, input_column: bool = False,
                 table: ClassTable | None = None) -> Gallery:
    """Model gallery: rows are images (a folder or a list of files), columns are finished runs.

    Each cell holds the run's predictions above ``score_thresh``, coloured by safety class.
    ``input_column`` adds the plain image as the first column.
    """
    from tqdm import tqdm

    if isinstance(images, (str, os.PathLike)) and Path(images).is_dir():
        files = list_images(images, max_images)
    else:
        files = [Path(p) for p in ([images] if isinstance(images, (str, os.PathLike))
                                   else images)][:max_images or None]
        missing = [str(p) for p in files if not p.is_file()]
        if missing or not files:
            raise GalleryError(f"images not found: {', '.join(missing) or 'none given'}")
    if not run_dirs:
        raise GalleryError("no runs given: pass --runs runs/<sweep>/<run> ...")
    for d in map(Path, run_dirs):
        if not (d / "results.json").is_file():
            raise GalleryError(f"{d}: not a finished run (no results.json); wait for it or "
                               "leave it out of --runs")
    from riskmap.engine.predictor import RunPredictor

    predictors = []
    for d in map(Path, run_dirs):
        predictors.append((d.name, RunPredictor(d, score_thresh=score_thresh)))
    col_titles = (["image"] if input_column else []) + [
        f"{name} ({p.grouping})" if p.grouping not in name else name for name, p in predictors]
    def rows() -> Iterator[tuple[str, list[np.ndarray], Path]]:
        for path in tqdm(files, desc="gallery", unit="image"):
            rgb = read_rgb(path)
            bgr = np.ascontiguousarray(rgb[:, :, ::-1])
            scale = draw_scale(rgb, cell_width)
            row = [rgb] if input_column else []
            for _, pred in predictors:
                row.append(draw_instances(rgb, pred(bgr), pred.classes, pred.safety_of, table,
                                          scale))
            yield path.name, row, path

    return write_gallery(rows(), col_titles, out_png, cell_width=cell_width,
                         title="Predictions by safety class", table=table)


def make_render_gallery(raw: str | os.PathLike, out_png: str | os.PathLike,
                        max_images: int | None = 8, cell_width: int = 400,
                        table: ClassTable | None = None) -> Gallery:
    """Render gallery: rows are renders of a raw dataset, columns the render and its ground truth.

    ``raw``: a raw folder (images/, index/, scene.json) or the renderer's output with
    ``layout_*/`` folders; the first ``max_images`` renders in name order.
    """
    from tqdm import tqdm

    table = table or load_class_table()
    stems = render_stems(raw, max_images)

    def rows() -> Iterator[tuple[str, list[np.ndarray], None]]:
        for raw_dir, stem in tqdm(stems, desc="renders", unit="image"):
            rgb = read_rgb(raw_dir / "images" / f"{stem}.png")
            gt = load_ground_truth(raw_dir, stem, table)
            if gt["masks"] and gt["masks"][0].shape != rgb.shape[:2]:
                raise GalleryError(
                    f"{raw_dir}: index/{stem}.exr is {gt['masks'][0].shape[::-1]} px, "
                    f"images/{stem}.png is {rgb.shape[1::-1]}; re-render it")
            drawn = draw_safety(rgb, gt["masks"], gt["boxes"], gt["labels"], gt["safety"],
                                table, draw_scale(rgb, cell_width))
            # The render column is the input itself: no copy of the input.
            yield f"{raw_dir.name}/{stem}", [rgb, drawn], None

    return write_gallery(rows(), ["render", "ground truth"], out_png, cell_width=cell_width,
                         title="Renders and ground truth by safety class", table=table)
