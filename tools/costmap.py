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

from riskmap.classes import ClassTableError  # noqa: E402
from riskmap.costmap.fusion import FusionError  # noqa: E402
from riskmap.costmap.geometry import GeometryError, GridSpec  # noqa: E402
from riskmap.costmap.io.bag import DEPTH_ENCODINGS, MAP_FRAME, BagError, Topics  # noqa: E402
from riskmap.costmap.io.map_server import MapFileError  # noqa: E402
from riskmap.costmap.io.nav2 import load_costmap_params, write_nav2_params  # noqa: E402
from riskmap.costmap.io.video import VideoError  # noqa: E402
from riskmap.costmap.layers import check_plugins  # noqa: E402
from riskmap.costmap.params import CostmapParamError, apply_overrides, valid_class_names  # noqa: E402
from riskmap.costmap.pipeline.drive import fuse_drive  # noqa: E402
from riskmap.costmap.pipeline.frame import (  # noqa: E402
    costmap_from_run_frames,
    read_laser,
    robot_from_args,
    save_costmaps,
    write_costmap_outputs,
)
from riskmap.costmap.types import FrameError, Human  # noqa: E402
from riskmap.data.exr import ExrError  # noqa: E402
from riskmap.data.sequence import SequenceError  # noqa: E402
from riskmap.engine.operating_points import OperatingPointsError  # noqa: E402

# Options of single frames that a sequence takes from its sequence.json instead.
FRAME_ONLY = ("stem", "image", "depth", "camera", "robot", "laser", "human", "prev",
              "prev_frame", "dt")

log = logging.getLogger("costmap")


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--run", help="finished training run folder (predictions of its model)")
    src.add_argument("--ground-truth", metavar="RAW", nargs="?", const="",
                     help="raw dataset folder (layout folder or its parent): use the frame's "
                          "annotated instances instead of a model; with --sequence, give it "
                          "without a folder (the sequence's own ground truth)")
    p.add_argument("--sequence", metavar="RAW_SEQUENCE_DIR",
                   help="a rendered sequence (the --out folder of tools/render_dataset.py "
                        "--sequence, or its layout_0000): fuse its frames over time")
    p.add_argument("--rolling", action="store_true",
                   help="--sequence: a robot-centred rolling window of --size (default: a "
                        "world-fixed map over the robot's path, or --origin and --size)")
    p.add_argument("--from-rosbag", metavar="BAG",
                   help="a ROS 2 bag of an RGB-D camera (colour, depth, camera_info, tf or a "
                        "pose topic): fuse its frames over time, detections by --run")
    p.add_argument("--rgb-topic", default=Topics.rgb,
                   help=f"--from-rosbag: colour images, rgb8/bgr8 (default {Topics.rgb})")
    p.add_argument("--depth-topic", default=Topics.depth,
                   help="--from-rosbag: depth registered to the colour camera, 16UC1 mm or "
                        f"32FC1 m (default {Topics.depth})")
    p.add_argument("--camera-info-topic", default=Topics.info,
                   help=f"--from-rosbag: the colour camera's CameraInfo (default {Topics.info})")
    p.add_argument("--pose-topic",
                   help="--from-rosbag: the camera pose from this PoseStamped, "
                        "PoseWithCovarianceStamped or Odometry topic instead of tf")
    p.add_argument("--pose-frame",
                   help="--from-rosbag with --pose-topic: the frame whose pose the topic "
                        "gives (default: Odometry's child frame, else the image's frame)")
    p.add_argument("--world-frame", default=MAP_FRAME,
                   help=f"--from-rosbag: the fixed frame of tf lookups (default {MAP_FRAME})")
    p.add_argument("--sync-tolerance", type=float, default=0.01, metavar="S",
                   help="--from-rosbag: the most seconds between a colour image and its "
                        "depth and camera_info (default 0.01)")
    p.add_argument("--rosbag", metavar="OUT_BAG",
                   help="--sequence/--from-rosbag: write every fused map to this ROS 2 bag "
                        "folder (OccupancyGrid, robot pose, tf, people)")
    p.add_argument("--video", metavar="OUT_MP4",
                   help="--sequence/--from-rosbag: write the classic and semantic maps side "
                        "by side as an MP4 (a GIF where no encoder exists)")
    p.add_argument("--strip", metavar="OUT_PNG",
                   help="--sequence/--from-rosbag: write a PNG strip of --strip-count frames "
                        "evenly spread over the drive (classic above semantic)")
    p.add_argument("--strip-count", type=int, default=4, metavar="N",
                   help="--strip: frames in the strip (default 4)")
    p.add_argument("--export-rosbag", metavar="OUT_BAG",
                   help="--sequence: also write the sequence's frames as a ROS 2 camera "
                        "recording (what --from-rosbag reads)")
    p.add_argument("--depth-encoding", choices=DEPTH_ENCODINGS, default="32FC1",
                   help="--export-rosbag: depth as 32FC1 metres (exact) or 16UC1 mm")
    p.add_argument("--max-frames", type=int,
                   help="--sequence/--from-rosbag: fuse only the first N frames")
    p.add_argument("--max-rays", type=int, default=20000,
                   help="--sequence: depth rays per frame for clearing (default 20000)")
    p.add_argument("--stem", help="frame stem in the raw folder (with --ground-truth)")
    p.add_argument("--image", help="RGB image (with --run)")
    p.add_argument("--depth", help="depth EXR (channel 'depth', metres) or .npy (with --run)")
    p.add_argument("--camera", help="camera JSON: width, height, K, world_from_camera (with --run)")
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
    p.add_argument("--dt", type=float, help="seconds between frames (default 0.1)")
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
    if args.from_rosbag:
        if args.sequence:
            p.error("--from-rosbag and --sequence are two sources of frames; give one")
        if args.export_rosbag:
            p.error("--export-rosbag writes a --sequence as a bag; the input is a bag already")
        if not args.run:
            p.error("--from-rosbag needs --run: a bag holds no annotations")
        if not args.sync_tolerance >= 0:
            p.error("--sync-tolerance must be >= 0 seconds")
    elif args.pose_frame and not args.pose_topic:
        p.error("--pose-frame needs --pose-topic")
    if args.sequence or args.from_rosbag:
        given = [f"--{k.replace('_', '-')}" for k in FRAME_ONLY if getattr(args, k)]
        if given:
            p.error(f"{'--sequence' if args.sequence else '--from-rosbag'} takes frames, "
                    f"poses and times from its input; drop {', '.join(given)}")
        if args.ground_truth:
            p.error("with --sequence, give --ground-truth without a folder: the sequence's own "
                    "ground truth is used")
        if ((args.max_frames is not None and args.max_frames < 1) or args.max_rays < 1
                or args.strip_count < 1):
            p.error("--max-frames, --max-rays and --strip-count must be >= 1")
        if args.rolling and args.origin is not None:
            p.error("--rolling centres the window on the robot; drop --origin")
        return args
    if args.rolling or args.max_frames is not None:
        p.error("--rolling and --max-frames need --sequence")
    if args.rosbag or args.video or args.strip or args.export_rosbag:
        p.error("--rosbag, --video, --strip and --export-rosbag need --sequence (or "
                "--from-rosbag)")
    if args.ground_truth == "":
        p.error("--ground-truth needs a raw folder (or --sequence)")
    if args.ground_truth and not args.stem:
        p.error("--ground-truth needs --stem")
    if args.run and not (args.image and args.depth and args.camera):
        p.error("--run needs --image, --depth and --camera")
    return args


def run(args) -> dict:
    params = load_costmap_params(args.params)
    overrides = list(args.set) + (["track_unknown=false"] if args.no_track_unknown else [])
    if overrides:
        params = apply_overrides(params, overrides)
    check_plugins(params)  # a bad layer list fails before any frame is read
    written = {}
    if args.nav2_params:
        written = write_nav2_params(args.nav2_params, params, resolution=args.resolution,
                                    rolling=tuple(args.size) if args.rolling else None)
        if not (args.run or args.ground_truth is not None):
            return written
    if args.sequence or args.from_rosbag:
        return {**written, **run_sequence(args, params)}
    args.dt = 0.1 if args.dt is None else args.dt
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
        return {**written, **write_costmap_outputs(
            args.ground_truth, args.stem, args.out, name=args.name,
            previous_stems=tuple(args.prev), frame_dt=args.dt, **common)}
    from riskmap.engine.operating_points import run_operating_points
    from riskmap.engine.predictor import RunPredictor

    points = run_operating_points(args.run, args.score_thresh)
    result = costmap_from_run_frames(
        lambda: RunPredictor(args.run, operating_points=points),
        [*args.prev_frame, (args.image, args.depth, args.camera)], frame_dt=args.dt, **common)
    name = args.name or Path(args.image).stem
    return {**written, **save_costmaps(
        result, args.out, name, title=f"{name}: {Path(args.run).name} ({points.describe()})")}


def run_sequence(args, params) -> dict:
    """``--sequence``/``--from-rosbag``: :func:`riskmap.costmap.pipeline.drive.fuse_drive`."""
    make_predictor, source = None, "ground truth"
    if args.run:
        from riskmap.engine.operating_points import run_operating_points
        from riskmap.engine.predictor import RunPredictor

        points = run_operating_points(args.run, args.score_thresh)

        def make_predictor():
            return RunPredictor(args.run, operating_points=points)
        source = f"{Path(args.run).name} ({points.describe()})"
    return fuse_drive(
        params, args.out, sequence=args.sequence, bag=args.from_rosbag,
        topics=Topics(args.rgb_topic, args.depth_topic, args.camera_info_topic),
        bag_options=dict(world_frame=args.world_frame, pose_topic=args.pose_topic,
                         pose_frame=args.pose_frame, sync_tolerance_s=args.sync_tolerance),
        make_predictor=make_predictor, source=source, name=args.name or "fused",
        max_frames=args.max_frames, rolling=args.rolling, size=tuple(args.size),
        resolution=args.resolution, origin=args.origin, max_rays=args.max_rays,
        rosbag=args.rosbag, video=args.video, strip=args.strip, strip_count=args.strip_count,
        export_rosbag=args.export_rosbag, depth_encoding=args.depth_encoding)


def main(argv=None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    args = parse_args(argv)
    try:
        paths = run(args)
    except (FrameError, GeometryError, CostmapParamError, ClassTableError, ExrError,
            MapFileError, SequenceError, FusionError, BagError, VideoError,
            OperatingPointsError, FileNotFoundError) as e:
        return fail(str(e))  # one line: a YAML parser's message spans several
    for key, path in paths.items():
        print(f"{key}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
