#!/usr/bin/env python
r"""One RGB-D frame, or a rendered sequence fused over time (--sequence) -> semantic (per safety
class) and classic costmaps, costmap_2d convention.

Writes <name>_{semantic,classic}.{pgm,yaml} (map_server, mode raw), <name>_*_costs.npy (uint8
costs 0..255), <name>_*_occupancy.npy (int8, -1 unknown, 0..100) and <name>_comparison.png;
with --sequence those of the map after the last frame, and <name>_fusion.json (per frame:
time, pose, grid origin, what the update changed, its time; the tracker's velocity error
against the ground truth, also printed). A ROS 2 camera recording (--from-rosbag, with --run)
is fused like a sequence. With --sequence or --from-rosbag: --rosbag OUT writes every fused map
as a ROS 2 bag (OccupancyGrid, robot pose, tf), --video OUT.mp4 the classic and semantic maps
side by side, --strip OUT.png a few frames of the drive, --export-rosbag OUT the sequence as a
camera recording. --nav2-params OUT.yaml writes the parameters as a Nav2 costmap_2d parameter
file (alone, or beside a run); --params also reads such a file.

Examples:
    python tools/costmap.py --run runs/<sweep>/safety_aug --image X.png --depth X.exr \
        --camera X.json --out costmap/
    python tools/costmap.py --ground-truth datasets/industrial/raw/layout_0000 --stem 000123 \
        --out costmap/ --set human.inflation_radius=2.5
    python tools/costmap.py --sequence datasets/sequence/raw --ground-truth --out fused/
    python tools/costmap.py --sequence datasets/sequence/raw --run runs/<sweep>/safety_aug \
        --rolling --size 10 10 --out fused/
    python tools/costmap.py --sequence datasets/sequence/raw --ground-truth --out fused/ \
        --rosbag fused/costmaps --video fused/costmaps.mp4 --export-rosbag fused/camera
    python tools/costmap.py --from-rosbag fused/camera --run runs/<sweep>/safety_aug \
        --out fused_bag/ --rosbag fused_bag/costmaps
    python tools/costmap.py --nav2-params nav2/costmap.yaml --set human.inflation_radius=2.5
"""

import argparse
import logging
import sys
from pathlib import Path

from riskmap.utils.cli import fail, run_guarded  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.costmap.errors import CostmapError  # noqa: E402
from riskmap.costmap.geometry import GridSpec  # noqa: E402
from riskmap.costmap.io.bag import Topics  # noqa: E402
from riskmap.costmap.io.map_server import read_map_server  # noqa: E402
from riskmap.costmap.io.nav2 import write_nav2_params  # noqa: E402
from riskmap.costmap.params import (  # noqa: E402
    MAP_SIZE_M,
    RESOLUTION_M,
    load_params,
    valid_class_names,
)
from riskmap.costmap.pipeline.drive import (  # noqa: E402
    add_drive_arguments,
    check_drive_arguments,
    fuse_drive,
)
from riskmap.costmap.pipeline.frame import (  # noqa: E402
    DetectorError,
    add_frame_arguments,
    check_frame_arguments,
    write_frame_outputs,
)
from riskmap.engine.operating_points import OperatingPointsError, run_operating_points  # noqa: E402

log = logging.getLogger("costmap")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--run", help="finished training run folder (predictions of its model)")
    src.add_argument("--ground-truth", metavar="RAW", nargs="?", const="",
                     help="raw dataset folder (layout folder or its parent): use the frame's "
                          "annotated instances instead of a model; with --sequence, give it "
                          "without a folder (the sequence's own ground truth)")
    add_drive_arguments(p)
    add_frame_arguments(p)
    p.add_argument("--out", help="output folder (needed unless only --nav2-params)")
    p.add_argument("--nav2-params", metavar="OUT_YAML",
                   help="write the parameters (--params, --set) as a Nav2 costmap_2d parameter "
                        "file: one PluginContainerLayer per safety class (obstacle layer + "
                        "inflation), the classic map, a KeepoutFilter and its mask with keepout "
                        "(docs/costmap.md); alone, nothing else is done")
    p.add_argument("--name", help="output file prefix (default: the stem or image name)")
    p.add_argument("--params", help="YAML of costmap parameters (see docs/costmap.md)")
    p.add_argument("--set", action="append", default=[], metavar="CLASS.KEY=VALUE",
                   help="override a parameter, e.g. human.inflation_radius=2.5, "
                        "classic.inflation_radius=1.0, social.velocity_factor=2, "
                        f"inscribed_radius=0.3; classes: {', '.join(valid_class_names())}")
    p.add_argument("--size", nargs=2, type=float, metavar=("X", "Y"),
                   help="map size in metres (default: a single frame's map is the camera's "
                        "view out to obstacle_max_range plus the widest margin; a rolling "
                        "window or an --origin map is {:g} {:g})".format(*MAP_SIZE_M))
    p.add_argument("--resolution", type=float, default=RESOLUTION_M,
                   help=f"cell size, m (default {RESOLUTION_M:g})")
    p.add_argument("--origin", nargs=2, type=float, metavar=("X", "Y"),
                   help="world position (m) of the map's lower-left corner (default: map "
                        "centred on the robot)")
    p.add_argument("--score-thresh", type=float, default=None,
                   help="one detection score threshold for every class (--run; default: the "
                        "run's operating points, tools/choose_operating_points.py, else 0.5)")
    p.add_argument("--no-track-unknown", action="store_true",
                   help="treat cells no depth ray saw as free instead of unknown (255)")
    args = p.parse_args(argv)
    if args.nav2_params and not (args.run or args.ground_truth is not None):
        return args  # only the parameter file
    if not (args.run or args.ground_truth is not None):
        p.error("one of --run, --ground-truth is required (or --nav2-params alone)")
    if not args.out:
        p.error("--out is required")
    check_drive_arguments(p, args)
    if not (args.sequence or args.from_rosbag):
        check_frame_arguments(p, args)
    return args


def run(args) -> dict:
    overrides = list(args.set) + (["track_unknown=false"] if args.no_track_unknown else [])
    # one parse, one build, every check (the layer lists too) before any frame is read
    params = load_params(args.params, overrides)
    written = {}
    if args.nav2_params:
        window = tuple(args.size or MAP_SIZE_M)
        # now (a bad name fails before any run) with --size/--origin's map; beside a run of
        # a static map once more at its end, with the run's map (nav2_beside_run)
        written = write_nav2_params(args.nav2_params, params, resolution=args.resolution,
                                    rolling=window if args.rolling else None,
                                    grid=GridSpec.from_origin(*(args.origin or (0.0, 0.0)),
                                                              *window, args.resolution))
        if not (args.run or args.ground_truth is not None):
            return written
    make_predictor, source = (run_predictor(args.run, args.score_thresh) if args.run
                              else (None, "ground truth"))
    if args.sequence or args.from_rosbag:
        return {**written, **nav2_beside_run(args, params, fuse_drive(
            params, args.out, sequence=args.sequence, bag=args.from_rosbag,
            topics=Topics(args.rgb_topic, args.depth_topic, args.camera_info_topic),
            bag_options=dict(world_frame=args.world_frame, pose_topic=args.pose_topic,
                             pose_frame=args.pose_frame, sync_tolerance_s=args.sync_tolerance),
            make_predictor=make_predictor, source=source, name=args.name or "fused",
            max_frames=args.max_frames, rolling=args.rolling, size=tuple(args.size or MAP_SIZE_M),
            resolution=args.resolution, origin=args.origin, max_rays=args.max_rays,
            rosbag=args.rosbag, video=args.video, strip=args.strip,
            strip_count=args.strip_count, export_rosbag=args.export_rosbag,
            depth_encoding=args.depth_encoding))}
    return {**written, **nav2_beside_run(args, params, write_frame_outputs(
        args.out, params, raw_dir=args.ground_truth or None, stem=args.stem,
        frames=[*args.prev_frame, (args.image, args.depth, args.camera)] if args.run else (),
        make_predictor=make_predictor, source=source, name=args.name, origin=args.origin,
        size=args.size and tuple(args.size), resolution=args.resolution, robot=args.robot,
        laser=args.laser,
        human_velocities=args.human, previous_stems=args.prev, frame_dt=args.dt))}


def nav2_beside_run(args, params, outputs: dict) -> dict:
    """``--nav2-params`` beside a run of a static map (no --rolling): the file written again
    with the map the run made (its size and origin, from its map_server file); then the
    run's outputs."""
    if not args.nav2_params or args.rolling:
        return outputs
    grid = read_map_server(outputs["semantic_yaml"])[1]
    return {**write_nav2_params(args.nav2_params, params, resolution=args.resolution,
                                grid=grid), **outputs}


def run_predictor(run_dir: str, score_thresh: float | None):
    """``--run``: (make_predictor, source). The operating points are read now, the model when
    the library calls ``make_predictor()`` (once it has read and checked its input); a run
    that cannot be used is a DetectorError."""
    try:
        points = run_operating_points(run_dir, score_thresh)
    except OperatingPointsError as e:
        raise DetectorError(str(e)) from None

    def make_predictor():
        # torch and detectron2 take seconds to load: only a --run that got this far needs them
        from riskmap.engine.predictor import RunFolderError, RunPredictor

        try:
            return RunPredictor(run_dir, operating_points=points)
        except (FileNotFoundError, RunFolderError) as e:  # not a training run, no finished
            # stage, or a refused one (a python tag in config.yaml, config and weights disagree)
            raise DetectorError(str(e)) from None
    return make_predictor, f"{Path(run_dir).name} ({points.describe()})"


def main(argv=None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    args = parse_args(argv)
    try:
        paths = run(args)
    except CostmapError as e:
        return fail(str(e))  # one line: a YAML parser's message spans several
    for key, path in paths.items():
        print(f"{key}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
