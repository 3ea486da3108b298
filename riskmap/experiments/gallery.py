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
import os
import shutil
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from riskmap.classes import ClassTable, load_class_table
from riskmap.data.ground_truth import load_ground_truth, render_stems
from riskmap.engine.predictor import RunPredictor
from riskmap.engine.run_files import RESULTS_FILE
from riskmap.engine.wandb_writer import DEFAULT_PROJECT, sweep_wandb_settings, wandb_mode
from riskmap.utils.atomic import replace_dir, write_text
from riskmap.utils.colors import safety_colors
from riskmap.utils.image import check_image_file, read_rgb
from riskmap.utils.visualizer import (
    compose_grid,
    draw_instances,
    draw_safety,
    draw_scale,
    thumbnail,
    write_png,
)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


# The widest grid cell (px): a 4K frame. A grid of such cells is already tens of megapixels
# per row; wider ones only exhaust memory.
MAX_CELL_WIDTH = 3840


class GalleryError(ValueError):
    """Bad gallery input: no images, a run that cannot predict, a broken raw folder."""


def list_image_files(folder: str | os.PathLike, max_images: int | None = None) -> list[Path]:
    """JPEG/PNG files of ``folder`` (not recursive), sorted by name, at most ``max_images``."""
    folder = Path(folder)
    if not folder.is_dir():
        raise GalleryError(f"image folder {folder} not found")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise GalleryError(f"{folder}: no .png/.jpg/.jpeg images")
    return files[:max_images] if max_images else files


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


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in text)


def _legend_html(table: ClassTable | None) -> str:
    items = []
    for name, (r, g, b) in safety_colors(table).items():
        swatch = f"rgb({r * 255:.0f},{g * 255:.0f},{b * 255:.0f})"
        label = html.escape(name or "background (not a safety class)")
        items.append(f'<span class="key"><span style="background:{swatch}"></span>{label}</span>')
    return " ".join(items)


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
                write_png(staging / name, img)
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
    replace_dir(staging, files_dir)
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
    write_png(out_png, grid)
    return Gallery(out_png, html_path, (grid.shape[1], grid.shape[0]), list(col_titles),
                   list(row_titles), cells, copied, boxes)


def log_to_wandb(gallery: Gallery, project: str | None = None, entity: str | None = None,
                 group: str | None = None, mode: str | None = None,
                 name: str | None = None, runs: Sequence[str | os.PathLike] = ()) -> Path:
    """Log the grid (key ``gallery``) and a table of the cells to a wandb run; its folder.

    ``project``, ``entity`` and ``mode`` default to the RISKMAP.WANDB settings the first of
    ``runs`` (run folders) logged with (``riskmap-cpu`` for the CPU presets), else project
    ``riskmap``. wandb's files go to ``$WANDB_DIR`` if set, else beside the gallery PNG.
    """
    import wandb

    if runs:
        w = sweep_wandb_settings(runs[0])
        project, entity = project or w["PROJECT"], entity or w["ENTITY"] or None
        mode = mode or w["MODE"] or None
    project = project or DEFAULT_PROJECT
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
    if isinstance(images, (str, os.PathLike)) and Path(images).is_dir():
        files = list_image_files(images, max_images)
    else:
        files = [Path(p) for p in ([images] if isinstance(images, (str, os.PathLike))
                                   else images)][:max_images or None]
        missing = [str(p) for p in files if not p.is_file()]
        if missing or not files:
            raise GalleryError(f"images not found: {', '.join(missing) or 'none given'}")
    out = Path(out_png).resolve()
    if any(f.resolve() == out for f in files):
        raise GalleryError(f"--out {out_png} is one of the --images: the gallery would replace "
                           "its input; write it elsewhere")
    for f in files:
        check_image_file(f)  # a cut file fails now, not after the models have loaded
    if not run_dirs:
        raise GalleryError("no runs given: pass --runs runs/<sweep>/<run> ...")
    for d in map(Path, run_dirs):
        if not (d / RESULTS_FILE).is_file():
            raise GalleryError(f"{d}: not a finished run (no results.json); wait for it or "
                               "leave it out of --runs")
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
