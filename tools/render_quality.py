#!/usr/bin/env python
"""How many Cycles samples the renders need: PSNR/SSIM against a many-sample reference, with
and without OpenImageDenoise, and the estimated seconds per full image of each setting.

Example (the figures of docs/rendering.md; about 15 minutes on 2 cores):
    python tools/render_quality.py --out runs/render_quality

Renders one image of the built-in scene (seed 0, layout 0) into <out>/ at every setting,
restricted to a centred crop; rerunning resumes. Writes <out>/summary.json, table.md and
crops.png. See riskmap.experiments.render_quality for how the timing avoids multiplying the
fixed per-render costs by the crop factor.
"""

import argparse
import sys
from pathlib import Path

from riskmap.utils.cli import number_problem, run_guarded, watch_output  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.experiments import render_quality as rq  # noqa: E402
from riskmap.render import RenderError  # noqa: E402
from riskmap.render.settings import parse_resolution  # noqa: E402


def _ints(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}") from None


def _fractions(text: str):
    if text == "auto":
        return text
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4:
        raise argparse.ArgumentTypeError(f"expected auto or MINX,MAXX,MINY,MAXY, got {text!r}")
    return values


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", required=True, type=Path, help="folder of the renders and results")
    p.add_argument("--resolution", default="1280x720", help="full frame WIDTHxHEIGHT in pixels")
    p.add_argument("--crop", type=_fractions, default=rq.CROP,
                   help="MINX,MAXX,MINY,MAXY of the frame rendered, fractions from the bottom "
                        "left, or auto (default): the quarter-width, quarter-height window "
                        "with the most object edges")
    p.add_argument("--samples", type=_ints, default=list(rq.SAMPLES),
                   help="settings measured, e.g. 16,32,64,128,256,600")
    p.add_argument("--reference", type=int, default=rq.REFERENCE_SAMPLES,
                   help="samples of the reference render (no denoising)")
    p.add_argument("--tolerance-db", type=float, default=rq.TOLERANCE_DB,
                   help="the default is the cheapest denoised setting within this many dB of "
                        "the most-sample denoised one")
    p.add_argument("--seed", type=int, default=0, help="seed of the built-in scene")
    p.add_argument("--threads", type=int, default=0, help="render threads (0: all cores)")
    a = p.parse_args(argv)
    bad = number_problem("--tolerance-db", a.tolerance_db, low=0.0)
    if bad:
        p.error(bad)
    watch_output(a.out)  # a failed or interrupted first run leaves no empty folder
    try:
        w, h = parse_resolution(a.resolution)
        rq.measure(a.out, w, h, a.crop, a.samples, a.reference, a.seed, a.threads)
        summary = rq.summarize(a.out, a.tolerance_db)
        written = rq.write_report(a.out, summary)
    except RenderError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(rq.markdown_table(summary), end="")
    c = summary["chosen"]
    print(f"index EXRs identical over all settings: {summary['index_identical']}")
    print(f"chosen: {c['samples']} samples + OIDN ({c['psnr_db']:.2f} dB, "
          f"{c['image_s']:.0f} s and {c['images_per_cpu_hour']:.2f} images per CPU-hour)")
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main, resumable=True))
