#!/usr/bin/env python
"""Measure the renderer: seconds per image and resident memory over many layouts.

Example (all three measurements, as in the README):
    python tools/bench_render.py --small 5 --large --memory

--small N   N images of the built-in scene at 320x180, 16 samples
--large     one image at 1280x720, 600 samples, denoised
--large-crop N  the same image's centred 1/N x 1/N crop, time scaled by N*N (slow machines)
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

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from riskmap.warnings_filter import filter_third_party_warnings  # noqa: E402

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


def large_crop(out, crop: int, seed: int):
    """Time the centred 1/crop x 1/crop part of the large image and scale by crop**2.

    For machines too slow (or too busy) for the whole 1280x720/600-sample image: the pose
    comes from a 1-sample pipeline render, then the crop is rendered at the real settings.
    """
    import bpy

    s = RenderSettings(out=out, num_images=1, width=1280, height=720, samples=1, seed=seed)
    render_settings(s)
    scene = bpy.context.scene
    r, c = scene.render, scene.cycles
    r.use_persistent_data = False  # a persistent session would keep the 1-sample settings
    c.samples, c.use_denoising = 600, True
    half = 0.5 / crop
    r.use_border, r.use_crop_to_border = True, True
    r.border_min_x, r.border_max_x = 0.5 - half, 0.5 + half
    r.border_min_y, r.border_max_y = 0.5 - half, 0.5 + half
    t0, c0 = time.perf_counter(), time.process_time()
    bpy.ops.render.render(write_still=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    k = crop * crop
    print(f"large (extrapolated from the centred 1/{k} of the image): {wall * k:.0f} s/image "
          f"wall ({cpu * k:.0f} s CPU) at 1280x720, 600 samples, denoised; the crop took "
          f"{wall:.1f} s wall, {cpu:.1f} s CPU", flush=True)
    return {"name": "large_crop", "crop_fraction": 1 / k, "crop_seconds": round(wall, 2),
            "crop_cpu_seconds": round(cpu, 2), "extrapolated_seconds_per_image": round(wall * k),
            "extrapolated_cpu_seconds_per_image": round(cpu * k)}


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
                   help="estimate the large image from its centred 1/N x 1/N crop")
    p.add_argument("--memory", action="store_true", help="RSS after 5 and 50 images")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=None, help="also write the results here")
    a = p.parse_args(argv)
    if not (a.small or a.large or a.large_crop or a.memory):
        p.error("choose at least one of --small N, --large, --large-crop N, --memory")
    results = []
    with tempfile.TemporaryDirectory(prefix="bench_render_") as tmp:
        tmp = Path(tmp)
        if a.memory:
            results.append(memory(tmp / "memory", a.seed))
        if a.small:
            results.append(timing("small", tmp / "small", a.small, 320, 180, 16, False, a.seed, 3))
        if a.large:
            results.append(timing("large", tmp / "large", 1, 1280, 720, 600, True, a.seed, 1))
        if a.large_crop:
            results.append(large_crop(tmp / "large_crop", a.large_crop, a.seed))
    if a.json:
        a.json.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
