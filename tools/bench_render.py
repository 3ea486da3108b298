#!/usr/bin/env python
"""Measure the renderer: seconds per image and resident memory over many layouts.

Example (all three measurements, as in docs/benchmarks.md):
    python tools/bench_render.py --small 5 --large --memory

--small N   N images of the built-in scene at 320x180, 16 samples
--large     one image at 1280x720, 600 samples, denoised
--large-crop N  estimate the large image from renders of parts of it (slow machines): a tiny
            centred crop gives the fixed cost of one render (scene sync, BVH, denoiser
            set-up), the centred 1/N x 1/N crop the per-pixel cost on top; the estimate is
            fixed + per-pixel x pixels of the image
--large-samples S  samples of --large and --large-crop (default 600; fewer for a quick check)
--large-resolution WxH  their resolution (default 1280x720; smaller for a quick check)
--memory    RSS after 5 and after 50 images in one process (a new layout every 5 images)

Each timing prints the pipeline's seconds per image (view checks, render, EXR/PNG/JSON
writing; layout set-up excluded) and, as the baseline measured in the same run, a bare
`bpy.ops.render.render()` of the same scene and camera; the ratio is the pipeline overhead.
Wall seconds depend on other load on the machine; CPU seconds (all threads) are printed too.
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from riskmap.utils.cli import run_guarded  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

import numpy as np  # noqa: E402

from riskmap.render import RenderSettings, render_settings  # noqa: E402


def bare_render_seconds(repeats: int) -> tuple[float, float]:
    """(wall, CPU) seconds of plain renders of the scene left loaded by the last layout."""
    import bpy

    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        bpy.ops.render.render(write_still=False)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return float(np.mean(walls)), float(np.mean(cpus))


def timing(name, out, n, width, height, samples, denoise, seed, baseline_repeats):
    s = RenderSettings(out=out, num_images=n, width=width, height=height, samples=samples,
                       denoise=denoise, seed=seed, images_per_layout=max(n, 1))
    t0 = time.perf_counter()
    summary = render_settings(s)
    total = time.perf_counter() - t0
    bare_wall, bare_cpu = bare_render_seconds(baseline_repeats)
    per = summary.seconds_per_image
    cpu = float(np.mean(summary.cpu_seconds))
    res = {"name": name, "resolution": f"{width}x{height}", "samples": samples,
           "denoise": denoise, "images": n, "seconds_per_image": round(per, 2),
           "cpu_seconds_per_image": round(cpu, 2),
           "total_seconds_with_layout_setup": round(total, 1),
           "baseline_bare_render_seconds": round(bare_wall, 2),
           "baseline_bare_render_cpu_seconds": round(bare_cpu, 2),
           "ratio_pipeline_to_bare_render": round(per / bare_wall, 3),
           "cpu_ratio_pipeline_to_bare_render": round(cpu / bare_cpu, 3)}
    print(f"{name}: {per:.2f} s/image wall ({cpu:.2f} s CPU) at {width}x{height}, {samples} "
          f"samples{', denoised' if denoise else ''}; bare render (baseline) {bare_wall:.2f} s "
          f"({bare_cpu:.2f} s CPU) -> ratio {per / bare_wall:.2f} wall, {cpu / bare_cpu:.2f} CPU",
          flush=True)
    return res


TINY_CROP = (16, 9)  # pixels of the crop that measures the fixed cost of one render


def _border_render(width: int, height: int, crop_w: int, crop_h: int) -> tuple[float, float]:
    """(wall, CPU) seconds of one render of the centred crop_w x crop_h pixels."""
    import bpy

    r = bpy.context.scene.render
    r.use_border, r.use_crop_to_border = True, True
    r.border_min_x, r.border_max_x = 0.5 - crop_w / width / 2, 0.5 + crop_w / width / 2
    r.border_min_y, r.border_max_y = 0.5 - crop_h / height / 2, 0.5 + crop_h / height / 2
    t0, c0 = time.perf_counter(), time.process_time()
    bpy.ops.render.render(write_still=False)
    return time.perf_counter() - t0, time.process_time() - c0


def large_crop(out, crop: int, seed: int, samples: int = 600, width: int = 1280,
               height: int = 720):
    """Estimate the large image as fixed cost + per-pixel cost x pixels, from two crops.

    For machines too slow (or too busy) for the whole width x height image: the pose comes from a
    1-sample pipeline render, then, at the real settings, a tiny centred crop (the fixed cost
    of one render: scene sync, BVH, denoiser set-up; after one untimed warm-up render) and
    the centred 1/crop x 1/crop part. Per-pixel cost = the difference over the difference in
    pixels; it assumes the centre's pixels cost what the frame's average pixel costs.
    """
    import bpy

    s = RenderSettings(out=out, num_images=1, width=width, height=height, samples=1, seed=seed)
    render_settings(s)
    scene = bpy.context.scene
    r, c = scene.render, scene.cycles
    r.use_persistent_data = False  # a persistent session would keep the 1-sample settings
    c.samples, c.use_denoising = samples, True
    tw, th = TINY_CROP
    cw, ch = round(width / crop), round(height / crop)
    _border_render(width, height, tw, th)  # warm-up: first-render costs of the process
    tiny_wall, tiny_cpu = _border_render(width, height, tw, th)
    crop_wall, crop_cpu = _border_render(width, height, cw, ch)
    extra_px = cw * ch - tw * th
    px_wall = max(crop_wall - tiny_wall, 0.0) / extra_px
    px_cpu = max(crop_cpu - tiny_cpu, 0.0) / extra_px
    fixed_wall, fixed_cpu = tiny_wall - px_wall * tw * th, tiny_cpu - px_cpu * tw * th
    est_wall = fixed_wall + px_wall * width * height
    est_cpu = fixed_cpu + px_cpu * width * height
    print(f"large (estimated from two centred crops): {est_wall:.1f} s/image wall "
          f"({est_cpu:.1f} s CPU) at {width}x{height}, {samples} samples, denoised = fixed "
          f"{fixed_wall:.2f} s ({fixed_cpu:.2f} s CPU) + per pixel {px_wall * 1e6:.2f} us "
          f"({px_cpu * 1e6:.2f} us CPU) x {width * height} pixels; the {tw}x{th} crop took "
          f"{tiny_wall:.2f} s ({tiny_cpu:.2f} s CPU), the {cw}x{ch} crop {crop_wall:.2f} s "
          f"({crop_cpu:.2f} s CPU)", flush=True)
    return {"name": "large_crop", "samples": samples, "tiny_crop_pixels": [tw, th],
            "tiny_crop_seconds": round(tiny_wall, 3), "tiny_crop_cpu_seconds": round(tiny_cpu, 3),
            "crop_pixels": [cw, ch], "crop_seconds": round(crop_wall, 3),
            "crop_cpu_seconds": round(crop_cpu, 3),
            "fixed_seconds_per_render": round(fixed_wall, 3),
            "fixed_cpu_seconds_per_render": round(fixed_cpu, 3),
            "per_pixel_microseconds": round(px_wall * 1e6, 3),
            "per_pixel_cpu_microseconds": round(px_cpu * 1e6, 3),
            "estimated_seconds_per_image": round(est_wall, 1),
            "estimated_cpu_seconds_per_image": round(est_cpu, 1)}


def memory(out, seed):
    s = RenderSettings(out=out, num_images=50, width=160, height=90, samples=4, seed=seed,
                       images_per_layout=5)
    summary = render_settings(s)
    r5, r50 = summary.rss_mib[4], summary.rss_mib[49]
    print(f"memory: RSS after 5 images {r5:.0f} MiB, after 50 images {r50:.0f} MiB "
          f"(10 layouts); ratio {r50 / r5:.3f}", flush=True)
    per_layout = ", ".join(f"{v:.0f}" for v in summary.rss_mib[4::5])
    print(f"memory: RSS at the end of each layout (MiB): {per_layout}", flush=True)
    return {"name": "memory", "rss_mib_after_5": round(r5, 1), "rss_mib_after_50": round(r50, 1),
            "ratio_50_to_5": round(r50 / r5, 3), "layouts": len(summary.layouts),
            "rss_mib_per_image": [round(v, 1) for v in summary.rss_mib]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--small", type=int, default=0, metavar="N",
                   help="images at 320x180/16 samples")
    p.add_argument("--large", action="store_true", help="one 1280x720/600-sample denoised image")
    p.add_argument("--large-crop", type=int, default=0, metavar="N",
                   help="estimate the large image from a tiny crop (fixed cost) and its "
                        "centred 1/N x 1/N crop (per-pixel cost)")
    p.add_argument("--large-samples", type=int, default=600, metavar="S",
                   help="samples of --large and --large-crop (default 600)")
    p.add_argument("--large-resolution", default="1280x720", metavar="WxH",
                   help="resolution of --large and --large-crop (default 1280x720)")
    p.add_argument("--memory", action="store_true", help="RSS after 5 and 50 images")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=None, help="also write the results here")
    a = p.parse_args(argv)
    if not (a.small or a.large or a.large_crop or a.memory):
        p.error("choose at least one of --small N, --large, --large-crop N, --memory")
    try:
        lw, lh = (int(v) for v in a.large_resolution.lower().split("x"))
        if lw < 16 or lh < 16:
            raise ValueError
    except ValueError:
        p.error(f"--large-resolution {a.large_resolution!r}: expected WxH of at least 16x16, "
                "e.g. 1280x720")
    tw, th = TINY_CROP
    if a.large_crop and not (a.large_crop >= 1 and lw // a.large_crop > 2 * tw
                             and lh // a.large_crop > 2 * th):
        p.error(f"--large-crop {a.large_crop}: the 1/N crop of {lw}x{lh} must be larger than "
                f"{2 * tw}x{2 * th} pixels (twice the tiny crop); use a smaller N")
    if a.large_samples < 1:
        p.error("--large-samples must be >= 1")
    results = []
    with tempfile.TemporaryDirectory(prefix="bench_render_") as tmp:
        tmp = Path(tmp)
        if a.memory:
            results.append(memory(tmp / "memory", a.seed))
        if a.small:
            results.append(timing("small", tmp / "small", a.small, 320, 180, 16, False, a.seed, 3))
        if a.large:
            results.append(timing("large", tmp / "large", 1, lw, lh, a.large_samples, True,
                                  a.seed, 1))
        if a.large_crop:
            results.append(large_crop(tmp / "large_crop", a.large_crop, a.seed, a.large_samples,
                                      lw, lh))
    if a.json:
        a.json.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
