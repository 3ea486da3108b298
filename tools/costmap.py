#!/usr/bin/env python
r"""One RGB-D frame -> semantic (per safety class) and classic costmaps, costmap_2d convention.

Writes <name>_{semantic,classic}.{pgm,yaml} (map_server, mode raw), <name>_*_costs.npy (uint8
costs 0..255), <name>_*_occupancy.npy (int8, -1 unknown, 0..100) and <name>_comparison.png.

Examples:
    python tools/costmap.py --run runs/<sweep>/safety_aug --image X.png --depth X.exr \
        --camera X.json --out costmap/
    python tools/costmap.py --ground-truth datasets/industrial/raw/layout_0000 --stem 000123 \
        --out costmap/ --set human.inflation_radius=2.5
"""

import argparse
import logging
import sys
from pathlib import Path

from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.classes import ClassTableError  # noqa: E402
from riskmap.costmap.frame import (  # noqa: E402
    FrameError,
    costmap_from_frame,
    detections_from_run,
    read_depth_file,
    read_image,
    read_laser,
    robot_from_args,
    save_costmaps,
    write_costmap_outputs,
)
from riskmap.costmap.geometry import GeometryError, GridSpec, load_camera  # noqa: E402
from riskmap.costmap.io import MapFileError  # noqa: E402
from riskmap.costmap.params import (  # noqa: E402
    CostmapParamError,
    apply_overrides,
    load_params,
    valid_class_names,
)
from riskmap.costmap.social import Human, HumanTracker  # noqa: E402
from riskmap.data.exr import ExrError  # noqa: E402

log = logging.getLogger("costmap")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--run", help="finished training run folder (predictions of its model)")
    src.add_argument("--ground-truth", metavar="RAW",
                     help="raw dataset folder (layout folder or its parent): use the frame's "
                          "annotated instances instead of a model")
    p.add_argument("--stem", help="frame stem in the raw folder (with --ground-truth)")
    p.add_argument("--image", help="RGB image (with --run)")
    p.add_argument("--depth", help="depth EXR (channel 'depth', metres) or .npy (with --run)")
    p.add_argument("--camera", help="camera JSON: width, height, K, world_from_camera (with --run)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--name", help="output file prefix (default: the stem or image name)")
    p.add_argument("--params", help="YAML of costmap parameters (see docs/costmap.md)")
    p.add_argument("--set", action="append", default=[], metavar="CLASS.KEY=VALUE",
                   help="override a parameter, e.g. human.inflation_radius=2.5, "
                        "classic.inflation_radius=1.0, social.velocity_factor=2, "
                        f"inscribed_radius=0.3; classes: {', '.join(valid_class_names())}")
    p.add_argument("--size", nargs=2, type=float, default=(10.0, 10.0), metavar=("X", "Y"),
                   help="map size in metres (default 10 10)")
    p.add_argument("--resolution", type=float, default=0.05, help="cell size, m (default 0.05)")
    p.add_argument("--origin", nargs=2, type=float, metavar=("X", "Y"),
                   help="world position (m) of the map's lower-left corner (default: map "
                        "centred on the robot)")
    p.add_argument("--robot", nargs=3, type=float, metavar=("X", "Y", "YAW_DEG"),
                   help="robot pose in the world (default: the camera's floor position/heading)")
    p.add_argument("--laser", help="class-less obstacle points (N x 2 world m, .npy or .csv); "
                                   "they get the 'default' margin")
    p.add_argument("--human", nargs=4, type=float, action="append", default=[],
                   metavar=("X", "Y", "VX", "VY"),
                   help="known velocity (m/s) of the person nearest to X Y (repeatable)")
    p.add_argument("--prev", nargs="+", default=[], metavar="STEM",
                   help="earlier frames, oldest first, for the people tracker (--ground-truth)")
    p.add_argument("--prev-frame", nargs=3, action="append", default=[],
                   metavar=("IMAGE", "DEPTH", "CAMERA"),
                   help="an earlier frame for the people tracker (--run; repeatable, oldest first)")
    p.add_argument("--dt", type=float, default=0.1, help="seconds between frames (default 0.1)")
    p.add_argument("--score-thresh", type=float, default=0.5,
                   help="detection score threshold (--run, default 0.5)")
    p.add_argument("--no-track-unknown", action="store_true",
                   help="treat cells no depth ray saw as free instead of unknown (255)")
    args = p.parse_args(argv)
    if args.ground_truth and not args.stem:
        p.error("--ground-truth needs --stem")
    if args.run and not (args.image and args.depth and args.camera):
        p.error("--run needs --image, --depth and --camera")
    return args


def run(args) -> dict:
    params = load_params(args.params)
    overrides = list(args.set) + (["track_unknown=false"] if args.no_track_unknown else [])
    if overrides:
        params = apply_overrides(params, overrides)
    robot = robot_from_args(args.robot)
    grid = None
    if args.origin is not None:
        w = int(round(args.size[0] / args.resolution))
        h = int(round(args.size[1] / args.resolution))
        grid = GridSpec(w, h, args.resolution, args.origin[0], args.origin[1])
    laser = read_laser(args.laser) if args.laser else None
    motions = [Human(x, y, vx, vy) for x, y, vx, vy in args.human]
    common = dict(params=params, grid=grid, robot=robot, size=tuple(args.size),
                  resolution=args.resolution, laser_xy=laser, human_motions=motions or None)
    if args.ground_truth:
        return write_costmap_outputs(args.ground_truth, args.stem, args.out, name=args.name,
                                     previous_stems=tuple(args.prev), frame_dt=args.dt,
                                     **common)
    from riskmap.engine.predictor import RunPredictor

    predictor = RunPredictor(args.run, score_thresh=args.score_thresh)
    tracker = HumanTracker() if args.prev_frame else None
    frames = [*args.prev_frame, (args.image, args.depth, args.camera)]
    result = None
    for i, (img, dep, cam) in enumerate(frames):
        log.info("frame %d/%d: %s", i + 1, len(frames), img)
        camera = load_camera(cam)
        depth = read_depth_file(dep)
        dets = detections_from_run(predictor, read_image(img))
        result = costmap_from_frame(dets, depth, camera, tracker=tracker, time_s=i * args.dt,
                                    **common)
    name = args.name or Path(args.image).stem
    return save_costmaps(result, args.out, name,
                         title=f"{name}: {Path(args.run).name} (score >= {args.score_thresh})")


def main(argv=None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    args = parse_args(argv)
    try:
        paths = run(args)
    except (FrameError, GeometryError, CostmapParamError, ClassTableError, ExrError,
            MapFileError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for key, path in paths.items():
        print(f"{key}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
