"""How many Cycles samples the renders need: PSNR and SSIM against a many-sample reference,
with and without OpenImageDenoise, and the seconds each setting costs per full image.

One image of the built-in scene (layout 0, image 0 of the seed) is rendered at every setting
through the dataset's own code (:func:`riskmap.render.dataset.render_image`), restricted to a
crop of the frame (Blender's render border; by default the quarter-width, quarter-height
window with the most object boundaries, :func:`edge_crop`) to keep the many-sample reference
affordable. Scene sync and BVH happen once per layout (persistent data), as in a dataset.

Timing, so that fixed costs are not multiplied by the crop factor: ``fixed`` is the time of a
1-sample render of the crop (session, film, passes, file writing, the denoiser's set-up when
denoising). A full frame at S samples is estimated as ``fixed + (t_crop(S) - fixed) * A``,
with ``A`` = full-frame pixels / crop pixels. CPU seconds (all threads) likewise.

Quality is measured on the 8-bit sRGB PNGs the dataset stores; the index EXRs of all settings
are compared, since the annotations must not depend on the samples.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

from riskmap.data import exr
from riskmap.render.dataset import image_paths, prepare_layout, render_image, stem_of
from riskmap.render.settings import RenderError, RenderSettings
from riskmap.utils.atomic import atomic_path, write_json, write_text
from riskmap.utils.image import read_rgb

SAMPLES = (16, 32, 64, 128, 256, 600)
REFERENCE_SAMPLES = 2048
# "auto" (the window of CROP_SIZE with the most object edges), or (min_x, max_x, min_y, max_y)
# of the frame as fractions from the bottom left (Blender's render border)
CROP = "auto"
CROP_SIZE = 0.25  # of the frame's width and height: 1/16 of its pixels
TOLERANCE_DB = 0.5
QUALITY_FILE = "render_quality.json"  # the study's measurements (one JSON) in its --out folder


def _name(samples: int, denoise: bool) -> str:
    return f"s{samples:04d}_{'oidn' if denoise else 'raw'}"


def _render(settings: RenderSettings, lay, out: Path, samples: int, denoise: bool) -> dict:
    """One render of the crop at ``samples``; its files in ``out/<name>/``; wall/CPU s."""
    cycles = lay.scene.cycles
    cycles.samples, cycles.use_denoising = samples, denoise
    raw = out / _name(samples, denoise)
    t0, c0 = time.perf_counter(), time.process_time()
    render_image(settings, lay, 0, raw, out / ".tmp", index_check=False)
    return {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}


def edge_crop(index: np.ndarray, size: float = CROP_SIZE) -> tuple[float, ...]:
    """The window of ``size`` x the frame with the most object boundaries (pixels whose index
    differs from a neighbour's: where noise and denoising show most), as a Blender border
    (min_x, max_x, min_y, max_y; fractions, y from the bottom). ``index`` is (H, W), row 0 on
    top. Candidate windows start every 1/32 of the frame."""
    h, w = index.shape
    edges = np.zeros((h, w), np.int64)
    edges[:, 1:] |= index[:, 1:] != index[:, :-1]
    edges[1:, :] |= index[1:, :] != index[:-1, :]
    integral = np.pad(edges.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    ch, cw = max(1, round(h * size)), max(1, round(w * size))
    best, where = -1, (0, 0)
    for r in sorted({round(f * (h - ch) / 32) for f in range(33)}):
        for c in sorted({round(f * (w - cw) / 32) for f in range(33)}):
            n = (integral[r + ch, c + cw] - integral[r, c + cw] - integral[r + ch, c]
                 + integral[r, c])
            if n > best:
                best, where = n, (r, c)
    r, c = where
    return (c / w, (c + cw) / w, 1 - (r + ch) / h, 1 - r / h)


def measure(out: str | Path, width: int = 1280, height: int = 720, crop=CROP,
            samples=SAMPLES, reference: int = REFERENCE_SAMPLES, seed: int = 0,
            threads: int = 0, log=print) -> dict:
    """Renders every setting into ``out`` and returns (and writes to ``out/render_quality.json``)
    the measurements; settings already in that file are kept (a rerun resumes)."""
    if not samples or min(samples) < 1 or reference <= max(samples):
        raise RenderError(f"--samples must be >= 1 and below --reference ({reference}); "
                          f"got {list(samples)}")
    if crop != "auto":
        x0, x1, y0, y1 = crop
        if not (0 <= x0 < x1 <= 1 and 0 <= y0 < y1 <= 1):
            raise RenderError(f"--crop needs 0 <= MINX < MAXX <= 1 and 0 <= MINY < MAXY <= 1, "
                              f"got {crop}")
    out = Path(out)
    # checked (the size, the threads) before the folder is made
    settings = RenderSettings(out=out, num_images=1, width=width, height=height, samples=1,
                              seed=seed, images_per_layout=1, threads=threads, progress=False)
    out.mkdir(parents=True, exist_ok=True)
    path = out / QUALITY_FILE
    key = {"width": width, "height": height, "crop": crop if crop == "auto" else list(crop),
           "seed": seed, "threads": threads}
    done = json.loads(path.read_text()) if path.is_file() else {}
    if done.get("key") != key:
        done = {"key": key, "renders": {}}
    renders = done["renders"]

    t0 = time.perf_counter()
    lay = prepare_layout(settings, 0)
    layout_s = time.perf_counter() - t0
    # A full frame at 1 sample: the scene sync and BVH (once per layout), and the index for
    # choosing the crop.
    first = _render(settings, lay, out / ".warmup", 1, False)
    if crop == "auto":
        crop = edge_crop(exr.read_index(
            image_paths(out / ".warmup" / _name(1, False), stem_of(0, 1))["index"]))
    done["crop"] = list(crop)
    r = lay.scene.render
    r.use_border, r.use_crop_to_border = True, True
    r.border_min_x, r.border_max_x, r.border_min_y, r.border_max_y = crop
    plan = [("fixed_raw", 1, False), ("fixed_oidn", 1, True), ("reference", reference, False)]
    plan += [(_name(s, dn), s, dn) for s in samples for dn in (False, True)]
    pose = json.loads(image_paths(out / ".warmup" / _name(1, False),
                                  stem_of(0, 1))["cameras"].read_text())["world_from_camera"]
    for name, s, dn in plan:
        files = image_paths(out / _name(s, dn), stem_of(0, 1))
        if name in renders and files["images"].is_file():
            continue
        renders[name] = {"samples": s, "denoise": dn, **_render(settings, lay, out, s, dn)}
        if json.loads(files["cameras"].read_text())["world_from_camera"] != pose:
            raise RenderError(f"{files['cameras']}: the pose differs from the full frame's")
        log(f"{name}: {s} samples{' + OIDN' if dn else ''}, crop {renders[name]['wall_s']:.1f} s")
        write_json(path, done, indent=1)
    done.update(layout_s=layout_s, first_render_s=first["wall_s"])
    write_json(path, done, indent=1)
    return done


def summarize(out: str | Path, tolerance_db: float = TOLERANCE_DB) -> dict:
    """The table of the measurements in ``out``: PSNR/SSIM against the reference, full-image
    seconds, images per CPU-hour, whether the index EXRs are identical, and the chosen default
    (the cheapest denoised setting within ``tolerance_db`` of the most-sample denoised one)."""
    out = Path(out)
    done = json.loads((out / QUALITY_FILE).read_text())
    key, renders = done["key"], done["renders"]
    stem = stem_of(0, 1)

    def files(r: dict) -> dict:
        return image_paths(out / _name(r["samples"], r["denoise"]), stem)

    ref = renders["reference"]
    ref_rgb = read_rgb(files(ref)["images"])
    area = key["width"] * key["height"] / (ref_rgb.shape[0] * ref_rgb.shape[1])
    ref_index = exr.read_index(files(ref)["index"])
    rows, same_index = [], True
    for name, r in renders.items():
        if name.startswith("fixed"):
            continue
        same_index &= bool(np.array_equal(exr.read_index(files(r)["index"]), ref_index))
        if name == "reference":
            continue
        rgb = read_rgb(files(r)["images"])
        fixed = renders["fixed_oidn" if r["denoise"] else "fixed_raw"]
        wall = fixed["wall_s"] + max(r["wall_s"] - fixed["wall_s"], 0.0) * area
        cpu = fixed["cpu_s"] + max(r["cpu_s"] - fixed["cpu_s"], 0.0) * area
        rows.append({
            "samples": r["samples"], "denoise": r["denoise"],
            "psnr_db": float(peak_signal_noise_ratio(ref_rgb, rgb, data_range=255)),
            "ssim": float(structural_similarity(ref_rgb, rgb, channel_axis=2, data_range=255)),
            "crop_s": r["wall_s"], "image_s": wall, "image_cpu_s": cpu,
            "images_per_cpu_hour": 3600.0 / cpu,
        })
    rows.sort(key=lambda row: (row["denoise"], row["samples"]))
    denoised = [row for row in rows if row["denoise"]]
    best = max(denoised, key=lambda row: row["samples"])
    chosen = min((row for row in denoised if row["psnr_db"] >= best["psnr_db"] - tolerance_db),
                 key=lambda row: row["image_s"])
    return {**key, "crop": done["crop"], "reference_samples": ref["samples"], "area_factor": area,
            "fixed_s": {"raw": renders["fixed_raw"]["wall_s"],
                        "oidn": renders["fixed_oidn"]["wall_s"]},
            "layout_s": done.get("layout_s"), "first_render_s": done.get("first_render_s"),
            "index_identical": same_index, "tolerance_db": tolerance_db,
            "rows": rows, "chosen": chosen}


def _seconds(value: float) -> str:
    return f"{value:.1f}" if value < 100 else f"{value:.0f}"


def markdown_table(summary: dict) -> str:
    """The summary as a Markdown table, one row per setting, the chosen one in bold."""
    lines = ["| samples | OIDN | PSNR (dB) | SSIM | s / image | CPU s / image | "
             "images / CPU-hour |", "|---:|:---:|---:|---:|---:|---:|---:|"]
    for row in summary["rows"]:
        cells = [str(row["samples"]), "yes" if row["denoise"] else "no",
                 f"{row['psnr_db']:.2f}", f"{row['ssim']:.4f}", _seconds(row["image_s"]),
                 _seconds(row["image_cpu_s"]), f"{row['images_per_cpu_hour']:.2f}"]
        if row is summary["chosen"] or row == summary["chosen"]:
            cells = [f"**{c}**" for c in cells]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def crop_figure(out: str | Path, summary: dict, path: str | Path, zoom: float = 0.5) -> Path:
    """A row of the central ``zoom`` part of the crop: the reference, the fewest samples raw
    and denoised, then denoised: the setting below the chosen one, the chosen one and the
    most samples."""
    out = Path(out)
    stem = stem_of(0, 1)
    rows = summary["rows"]
    low = min(r["samples"] for r in rows)
    high = max(r["samples"] for r in rows)
    chosen = summary["chosen"]
    panels = [(f"reference, {summary['reference_samples']} samples",
               _name(summary["reference_samples"], False), None)]
    matplotlib.use("Agg")
    below = [r["samples"] for r in rows if r["denoise"] and r["samples"] < chosen["samples"]]
    shown = [(low, False), (low, True)]
    shown += [(s, True) for s in dict.fromkeys((max(below) if below else low,
                                                chosen["samples"], high)) if s != low]
    for s, dn in shown:
        row = next(r for r in rows if r["samples"] == s and r["denoise"] == dn)
        label = f"{s} samples{' + OIDN' if dn else ''}"
        panels.append((label, _name(s, dn), row))
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 2.6))
    for ax, (label, name, row) in zip(axes, panels):
        rgb = read_rgb(image_paths(out / name, stem)["images"])
        h, w = rgb.shape[:2]
        dh, dw = int(h * (1 - zoom) / 2), int(w * (1 - zoom) / 2)
        ax.imshow(rgb[dh:h - dh, dw:w - dw], interpolation="nearest")
        if row is not None:
            label += f"\n{row['psnr_db']:.1f} dB, {row['image_s']:.0f} s/image"
        ax.set_title(label, fontsize=8)
        ax.axis("off")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
    return Path(path)


def write_report(out: str | Path, summary: dict) -> list[Path]:
    """``summary.json``, ``table.md`` and ``crops.png`` in ``out``."""
    out = Path(out)
    return [write_json(out / "summary.json", summary, indent=1),
            write_text(out / "table.md", markdown_table(summary)),
            crop_figure(out, summary, out / "crops.png")]

