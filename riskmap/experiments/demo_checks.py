"""The demo's settings checked before its first phase: a bad option fails in a second, with
the message of the tool that would meet it minutes later (render, COCO build, sweep).

Nothing is written: the checks build the render settings, the split and the sweep's plan
(with every run's merged config) without running any of them.
"""

from __future__ import annotations

from riskmap.data.coco_builder import (
    DatasetBuildError,
    check_options,
    parse_split,
    split_counts,
)
from riskmap.experiments.sweep.plan import check_configs, plan_sweep
from riskmap.render.settings import MAX_IMAGES, RenderError, RenderSettings
from riskmap.utils.cli import check_folder, check_output_files


def check_demo_settings(s) -> None:
    """Raise RenderError, DatasetBuildError, SweepError or OSError for a bad ``DemoSettings``.

    Render options as ``tools/render_dataset.py`` checks them (images >= 1, at least 8x8
    pixels, samples >= 1, people 0 <= MIN <= MAX), ``--split`` against ``--images`` as
    ``tools/build_coco.py`` would, ``--min-area`` (pixels) >= 0, the sweep's config overrides,
    ``--out`` a folder or not there yet, ``--readme-png``/``--readme-strip`` not folders.
    """
    check_folder(s.out)
    check_output_files(*[p for p in (s.readme_png, s.readme_strip) if p is not None])
    # The demo's own option names first; RenderSettings checks the rest as the renderer does.
    for option, value, least in (("--images", s.images, 1), ("--width", s.width, 8),
                                 ("--height", s.height, 8), ("--samples", s.samples, 1)):
        if value < least:
            raise RenderError(f"{option} must be >= {least}, got {value}")
    render = dict(out=s.out / "raw", num_images=s.images, width=s.width, height=s.height,
                  samples=s.samples, denoise=s.denoise, denoise_prefilter=s.denoise_prefilter,
                  seed=s.seed, images_per_layout=s.images_per_layout, people=tuple(s.people),
                  progress=False)
    RenderSettings(**render)
    frames = s.sequence_frames * max(1, len(s.scenarios))
    if frames > MAX_IMAGES:
        raise RenderError(f"--sequence-frames {s.sequence_frames}: {frames} frames over "
                          f"{max(1, len(s.scenarios))} drives, more than {MAX_IMAGES:.0e}")
    if s.sequence_frames:
        RenderSettings(**{**render, "out": s.out / "scenarios",
                          "num_images": s.sequence_frames * max(1, len(s.scenarios)),
                          "sequence": True, "fps": s.sequence_fps,
                          "scenarios": tuple(s.scenarios)})
    split = parse_split(s.split)
    if not split.fractions and sum(split.values) > s.images:
        raise DatasetBuildError(f"--split {split} asks for {sum(split.values)} images but "
                                f"--images is {s.images}; lower the counts or raise --images")
    split_counts(split, s.images)
    check_options(s.min_area, None)
    if s.gallery_images < 1:
        raise RenderError(f"--gallery-images must be >= 1, got {s.gallery_images}")
    if s.cpus_per_run is not None and s.cpus_per_run < 1:
        raise RenderError(f"--cpus-per-run must be >= 1 torch threads, got {s.cpus_per_run}")
    opts = [*(["TEST.EVAL_PERIOD", str(s.eval_period)] if s.eval_period else []),
            *s.sweep_opts]
    check_configs(plan_sweep(s.out.name, s.out.parent, s.preset, opts=opts, gpus_per_run=0,
                             cpus_per_run=s.cpus_per_run))
