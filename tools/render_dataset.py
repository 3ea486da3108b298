#!/usr/bin/env python
r"""Render an annotated industrial dataset with Blender (Cycles) into the raw format.

Example:
    python tools/render_dataset.py --out datasets/industrial/raw --num-images 10000 \
        --resolution 1280x720 --samples 600 --denoise --seed 0

    # one submitit job array of 40 shards on SLURM (local processes where there is none)
    python tools/render_dataset.py --out datasets/industrial/raw --num-images 10000 \
        --cluster auto --shards 40 --partition cpu --cpus-per-shard 16 --timeout-min 240
    python tools/render_dataset.py --out datasets/industrial/raw --status

    # 100 consecutive frames of one robot drive, 10 frames per second, people walking
    python tools/render_dataset.py --out datasets/sequence/raw --sequence --num-images 100 \
        --fps 10 --resolution 640x480 --samples 16 --denoise --seed 7

    # scenario drives: 30 frames each at 5 fps, a person crossing, one head-on (2 layouts)
    python tools/render_dataset.py --out datasets/scenarios/raw --sequence \
        --scenario crossing,head_on --num-images 30 --fps 5 --resolution 256x192 --samples 2

Writes <out>/layout_NNNN/{scene.json,images,index,depth,cameras} (--sequence: also
sequence.json, and the people's walks in scene.json; --scenario: one layout per scenario
drive, each of --num-images frames); rerunning the same command
skips complete images. --cluster runs shard i/N of --shards N as task i of a job array (logs in
<out>/submitit/); requeued tasks resume, and <out>/manifest.json lists the finished dataset.
Without --cluster, this process renders --shard I/N (default: all images).
"""

import argparse
import sys
from pathlib import Path

from riskmap.utils.cli import fail, run_guarded, watch_output  # noqa: E402
from riskmap.utils.help_format import parser  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.experiments.cluster import (  # noqa: E402
    CLUSTERS,
    ClusterError,
    add_resource_arguments,
    resolve_cluster,
    resource_problem,
    resources_from_args,
)
from riskmap.experiments.render_array import (  # noqa: E402
    format_render_status,
    render_array_status,
    submit_render_array,
)
from riskmap.render import RenderError, RenderSettings, render_settings  # noqa: E402
from riskmap.render.settings import (  # noqa: E402
    DENOISE_PREFILTERS,
    SCENARIOS,
    parse_interval,
    parse_people,
    parse_resolution,
    parse_scenarios,
    parse_shard,
)


def build_parser() -> argparse.ArgumentParser:
    d = RenderSettings.__dataclass_fields__
    p = parser(__doc__)
    p.add_argument("--out", required=True, help="output folder (one raw folder per layout)")
    p.add_argument("--num-images", type=int, default=d["num_images"].default,
                   help="images of the whole dataset, over all shards")
    p.add_argument("--resolution", default="1280x720", help="WIDTHxHEIGHT in pixels")
    p.add_argument("--samples", type=int, default=d["samples"].default,
                   help="Cycles samples per pixel")
    p.add_argument("--denoise", action="store_true", help="denoise the colour image (OIDN)")
    p.add_argument("--denoise-prefilter", choices=DENOISE_PREFILTERS,
                   default=d["denoise_prefilter"].default,
                   help="OIDN prefilter of the albedo and normal passes with --denoise (FAST: "
                        "a cheaper fixed cost per render)")
    p.add_argument("--seed", type=int, default=0, help="seed of layouts and camera poses")
    p.add_argument("--images-per-layout", type=int, default=None,
                   help="a new factory layout (and raw folder) every N images (default "
                        f"{d['images_per_layout'].default}; with --sequence: --num-images)")
    lo, hi = d["people"].default
    p.add_argument("--people", default=f"{lo},{hi}",
                   help=f"MIN,MAX people per layout of the built-in scene (default {lo},{hi})")
    p.add_argument("--distractors", action="store_true",
                   help="fill the built-in hall with procedural objects of no class (category "
                        "'distractor'; for the distractor base weights)")
    p.add_argument("--scene", type=Path, default=None,
                   help="a user .blend scene instead of the built-in factory")
    p.add_argument("--camera-mesh", default=None,
                   help="the --scene object whose weight-painted vertices are camera positions "
                        "(default: the only mesh with the vertex group)")
    p.add_argument("--camera-group", default=d["camera_group"].default,
                   help="name of the vertex group of camera positions")
    p.add_argument("--camera-threshold", type=float, default=d["camera_threshold"].default,
                   help="minimum vertex weight of a camera position")
    p.add_argument("--hdri", type=Path, default=None, help=".hdr/.exr world lighting")
    p.add_argument("--hdri-strength", type=float, default=d["hdri_strength"].default)
    p.add_argument("--min-objects", type=int, default=d["min_objects"].default,
                   help="fewest annotated objects visible in an image")
    p.add_argument("--min-coverage", type=float, default=d["min_coverage"].default,
                   help="smallest fraction of the image covered by annotated objects (0..1)")
    for name in ("yaw", "pitch", "roll"):
        lo, hi = d[name].default
        p.add_argument(f"--{name}", default=f"{lo:g},{hi:g}",
                       help=f"MIN,MAX camera {name} in degrees (default {lo:g},{hi:g}; "
                            f"write --{name}=-10,10 when MIN is negative)")
    p.add_argument("--focal-mm", type=float, default=d["focal_mm"].default,
                   help="lens focal length in mm (36 mm wide sensor)")
    p.add_argument("--max-attempts", type=int, default=d["max_attempts"].default,
                   help="camera poses tried per image before giving up")
    g = p.add_argument_group("sequences (--sequence)")
    g.add_argument("--sequence", action="store_true",
                   help="render --num-images consecutive frames of one robot drive through "
                        "layout 0 of the built-in factory, its people walking; the view "
                        "rules and angle intervals do not apply")
    g.add_argument("--fps", type=float, default=None,
                   help=f"frames per second of --sequence (default {d['fps'].default:g})")
    g.add_argument("--speed", type=float, default=None,
                   help=f"robot speed of --sequence in m/s (default {d['robot_speed'].default:g})")
    g.add_argument("--scenario", default=None, metavar="NAME[,NAME...]",
                   help="one drive per named scenario, drive i in layout_i, each of "
                        f"--num-images frames: {', '.join(SCENARIOS)}")
    p.add_argument("--shard", default="0/1",
                   help="I/N: render images k with k mod N == I; 'auto' reads the SLURM array")
    p.add_argument("--device", choices=("CPU", "GPU"), default="CPU", help="Cycles device")
    p.add_argument("--threads", type=int, default=0, help="render threads (0: all cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    g = p.add_argument_group("render arrays (submitit)")
    g.add_argument("--cluster", choices=CLUSTERS, default=None,
                   help="submit --shards jobs: auto = slurm where sbatch reaches a controller, "
                        "else local processes; debug = one by one in this process")
    g.add_argument("--shards", type=int, default=1, help="array tasks; task i renders shard i/N")
    add_resource_arguments(g, "shard", "default 1 with --device GPU, else 0",
                           "Blender's render threads")
    g.add_argument("--status", action="store_true",
                   help="print the render array's shards in --out and exit")
    return p


def status(out: Path) -> int:
    rows, manifest = render_array_status(out)
    print(format_render_status(rows))
    done = sum(r["state"] == "finished" for r in rows)
    print(f"{done}/{len(rows)} shards finished" + (f"; manifest: {manifest}" if manifest else ""))
    return 0


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    watch_output(a.out)
    try:
        if a.status:
            return status(Path(a.out))
        if a.cluster is None and a.shards != 1:
            raise RenderError("--shards needs --cluster (auto, slurm, local or debug); "
                              "or render one shard here with --shard I/N")
        if a.cluster is not None and (resource_problem(a, "shard") or a.shards < 1):
            raise RenderError(resource_problem(a, "shard") or f"--shards {a.shards}: must be "
                              ">= 1")
        if a.cluster is not None and a.shard != "0/1":
            raise RenderError("--shard I/N renders one shard in this process; with --cluster "
                              "give --shards N instead")
        w, h = parse_resolution(a.resolution)
        d = RenderSettings.__dataclass_fields__
        if not a.sequence and (a.fps is not None or a.speed is not None):
            raise RenderError("--fps and --speed set the frames of a --sequence render; add "
                              "--sequence or drop them")
        if a.scenario is not None and not a.sequence:
            raise RenderError("--scenario sets the drives of a --sequence render; add "
                              "--sequence or drop it")
        scenarios = parse_scenarios(a.scenario) if a.scenario is not None else ()
        if a.sequence and a.images_per_layout is not None and a.images_per_layout < a.num_images:
            raise RenderError(f"--sequence renders all --num-images {a.num_images} frames into "
                              "one layout; drop --images-per-layout or make it >= --num-images")
        settings = RenderSettings(
            # scenario drives: --num-images frames each; the settings count all frames
            out=Path(a.out), num_images=a.num_images * max(len(scenarios), 1), width=w,
            height=h, samples=a.samples,
            denoise=a.denoise, denoise_prefilter=a.denoise_prefilter, seed=a.seed,
            images_per_layout=(d["images_per_layout"].default if a.images_per_layout is None
                               else a.images_per_layout),
            people=parse_people(a.people), distractors=a.distractors, scene=a.scene,
            camera_mesh=a.camera_mesh, camera_group=a.camera_group,
            camera_threshold=a.camera_threshold, hdri=a.hdri, hdri_strength=a.hdri_strength,
            min_objects=a.min_objects, min_coverage=a.min_coverage,
            yaw=parse_interval(a.yaw, "yaw"), pitch=parse_interval(a.pitch, "pitch"),
            roll=parse_interval(a.roll, "roll"), focal_mm=a.focal_mm,
            max_attempts=a.max_attempts, shard=parse_shard(a.shard), device=a.device,
            threads=a.threads, progress=not a.no_progress, sequence=a.sequence,
            fps=d["fps"].default if a.fps is None else a.fps,
            robot_speed=d["robot_speed"].default if a.speed is None else a.speed,
            scenarios=scenarios,
        )
        if a.cluster is not None:
            return submit(settings, a)
        summary = render_settings(settings)
    except (RenderError, ClusterError) as e:
        return fail(str(e))  # one line: Blender's own messages span several
    for number, (scenario, share) in sorted(summary.drives.items()):
        print(f"drive layout_{number:04d}" + (f" ({scenario})" if scenario else "")
              + f": a person in view within 6 m in {share:.0%} of its frames")
    print(f"rendered {len(summary.rendered)} images ({len(summary.skipped)} already complete) "
          f"in {len(summary.layouts)} layouts; {summary.seconds_per_image:.2f} s/image")
    return 0


def submit(settings: RenderSettings, a) -> int:
    cluster = resolve_cluster(a.cluster)
    gpus = a.gpus_per_shard if a.gpus_per_shard is not None else int(a.device == "GPU")
    res = resources_from_args(a, "shard", gpus)
    print(f"render array of {a.shards} shards, {settings.num_images} images, cluster {cluster}, "
          f"folder {settings.out}")
    try:
        submit_render_array(settings, a.shards, cluster, res)
    except KeyboardInterrupt:
        print("interrupted: the running shards were stopped; the same command resumes them",
              file=sys.stderr)
        return 130
    if cluster in ("local", "debug"):
        rows, manifest = render_array_status(settings.out)
        print(format_render_status(rows))
        if manifest is None:
            print("error: shards not finished: "
                  + ", ".join(r["shard"] for r in rows if r["state"] != "finished"),
                  file=sys.stderr)
            return 1
        print(f"every shard finished; manifest: {manifest}")
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main, resumable=True))
