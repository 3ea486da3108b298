"""The library behind ``tools/costmap.py``: its options, their checks before any work, and
what one call writes (a single frame, a drive or a Nav2 parameter file), every output staged
and renamed into place together at the end. The tool itself only parses and adds the
trained-run detector (which needs the model stack this package does not import)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path

from riskmap.costmap.geometry import GridSpec
from riskmap.costmap.io.bag import BagError, Topics
from riskmap.costmap.io.bag.writer import check_bag_output
from riskmap.costmap.io.map_server import read_map_server
from riskmap.costmap.io.nav2 import write_nav2_params
from riskmap.costmap.params import MAP_SIZE_M, RESOLUTION_M, load_params, valid_class_names
from riskmap.costmap.pipeline.drive import add_drive_arguments, check_drive_arguments, fuse_drive
from riskmap.costmap.pipeline.frame import (
    add_frame_arguments,
    check_frame_arguments,
    write_frame_outputs,
)
from riskmap.data.schemas import MAX_EXTENT_M
from riskmap.utils.atomic import check_not_input, commit_together, safe_name
from riskmap.utils.cli import EXIT_ERROR, first_number_problem

# The fastest a person may be given (--human VX VY): faster than a sprinter (12.4 m/s).
MAX_PERSON_SPEED_MPS = 15.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Every option of ``tools/costmap.py``."""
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


def check_arguments(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``p.error`` for options that cannot work together, before any work."""
    check_numbers(p, args)
    check_output_names(p, args)
    if args.nav2_params and not (args.run or args.ground_truth is not None):
        return  # only the parameter file
    if not (args.run or args.ground_truth is not None):
        p.error("one of --run, --ground-truth is required (or --nav2-params alone)")
    if not args.out:
        p.error("--out is required")
    check_drive_arguments(p, args)
    if not (args.sequence or args.from_rosbag):
        check_frame_arguments(p, args)


def check_numbers(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Exit 2 with one ``error:`` line for a number option out of its range (NaN and
    infinities included): sizes, the resolution and times > 0, positions within MAX_EXTENT_M
    of the world origin, a person's speed at most MAX_PERSON_SPEED_MPS, a score in 0..1."""
    humans = [h for row in args.human for h in (row[:2], row[2:])]
    checks = [("--resolution", args.resolution, dict(above=0.0)),
              ("--size", args.size, dict(above=0.0)),
              ("--origin", args.origin, dict(low=-MAX_EXTENT_M, high=MAX_EXTENT_M)),
              ("--robot X Y", args.robot and args.robot[:2], dict(low=-MAX_EXTENT_M,
                                                                   high=MAX_EXTENT_M)),
              ("--robot YAW_DEG", args.robot and args.robot[2:], {}),
              ("--dt", args.dt, dict(above=0.0)),
              ("--score-thresh", args.score_thresh, dict(low=0.0, high=1.0))]
    checks += [("--human X Y", xy, dict(low=-MAX_EXTENT_M, high=MAX_EXTENT_M))
               for xy in humans[0::2]]
    checks += [("--human VX VY (m/s)", v, {}) for v in humans[1::2]]
    bad = first_number_problem(checks)
    for vx, vy in humans[1::2]:
        if bad is None and math.hypot(vx, vy) > MAX_PERSON_SPEED_MPS:
            bad = (f"--human VX VY {vx:g} {vy:g}: a speed of {math.hypot(vx, vy):g} m/s; a "
                   f"person walks or runs at most {MAX_PERSON_SPEED_MPS:g} m/s")
    if bad:
        p.exit(EXIT_ERROR, f"error: {bad}\n")  # one line, as the map's own checks print


def check_output_names(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``p.error`` before any work for a ``--name`` (or ``--stem``, the default name) that
    is not a plain file name (its outputs would leave --out), a ``--video``, ``--strip`` or
    ``--nav2-params`` onto an input (a file given, or one inside the --sequence, raw or bag
    folder), and a ``--rosbag`` or ``--export-rosbag`` onto a file, a folder of other files or
    the --out folder."""
    try:
        for option, value in (("--name", args.name), ("--stem", args.stem)):
            if value is not None:
                safe_name(value, option)
    except ValueError as e:
        p.error(str(e))
    files = [args.params, args.image, args.depth, args.camera, args.laser,
             *(f for frame in args.prev_frame for f in frame)]
    folders = [args.sequence, args.ground_truth, args.from_rosbag]
    try:
        for option, value in (("--video", args.video), ("--strip", args.strip),
                              ("--nav2-params", args.nav2_params)):
            if value:
                check_not_input(value, option, files, folders)
    except ValueError as e:
        p.error(str(e))
    bags = [(o, v) for o, v in (("--rosbag", args.rosbag),
                                ("--export-rosbag", args.export_rosbag)) if v]
    if len(bags) == 2 and Path(bags[0][1]).resolve() == Path(bags[1][1]).resolve():
        p.error("--rosbag and --export-rosbag name the same folder; give two bag folders")
    for option, value in bags:
        if args.out and Path(value).resolve() == Path(args.out).resolve():
            p.error(f"{option} {value} is the --out folder: the bag would replace the other "
                    f"outputs; give a bag folder inside it, e.g. {Path(args.out) / 'costmaps'}")
        try:
            check_bag_output(value, option)
        except BagError as e:
            p.error(str(e))


def output_folders(args: argparse.Namespace) -> set[Path]:
    """The folders a call writes into (``watch_output`` removes the empty ones a failed or
    interrupted call created)."""
    files = (args.rosbag, args.video, args.strip, args.export_rosbag, args.nav2_params)
    return {Path(f) for f in {args.out} if f} | {Path(f).parent for f in files if f}


def write_outputs(args: argparse.Namespace, make_predictor: Callable | None = None,
                  source: str = "ground truth") -> dict:
    """Everything a call of the tool writes, ``{output: path}``: detections from
    ``make_predictor()`` (a trained run's, named ``source``) or the ground truth."""
    overrides = list(args.set) + (["track_unknown=false"] if args.no_track_unknown else [])
    # one parse, one build, every check (the layer lists too) before any frame is read
    params = load_params(args.params, overrides)
    # every output staged and renamed into place together at the end (a kill or Ctrl-C before
    # leaves the old outputs, or none); nav2_beside_run reads the committed map back
    with commit_together():
        written, outputs = run_outputs(args, params, make_predictor, source)
    if outputs is None:
        return written
    return {**written, **nav2_beside_run(args, params, outputs)}


def run_outputs(args, params, make_predictor, source) -> tuple[dict, dict | None]:
    """(the --nav2-params file's paths, the run's outputs or None without a run)."""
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
            return written, None
    if args.sequence or args.from_rosbag:
        return written, fuse_drive(
            params, args.out, sequence=args.sequence, bag=args.from_rosbag,
            topics=Topics(args.rgb_topic, args.depth_topic, args.camera_info_topic),
            bag_options=dict(world_frame=args.world_frame, pose_topic=args.pose_topic,
                             pose_frame=args.pose_frame, sync_tolerance_s=args.sync_tolerance),
            make_predictor=make_predictor, source=source, name=args.name or "fused",
            max_frames=args.max_frames, rolling=args.rolling, size=tuple(args.size or MAP_SIZE_M),
            resolution=args.resolution, origin=args.origin, max_rays=args.max_rays,
            rosbag=args.rosbag, video=args.video, strip=args.strip,
            strip_count=args.strip_count, export_rosbag=args.export_rosbag,
            depth_encoding=args.depth_encoding)
    return written, write_frame_outputs(
        args.out, params, raw_dir=args.ground_truth or None, stem=args.stem,
        frames=[*args.prev_frame, (args.image, args.depth, args.camera)] if args.run else (),
        make_predictor=make_predictor, source=source, name=args.name, origin=args.origin,
        size=args.size and tuple(args.size), resolution=args.resolution, robot=args.robot,
        laser=args.laser,
        human_velocities=args.human, previous_stems=args.prev, frame_dt=args.dt)


def nav2_beside_run(args, params, outputs: dict) -> dict:
    """``--nav2-params`` beside a run of a static map (no --rolling): the file written again
    with the map the run made (its size and origin, from its map_server file); then the
    run's outputs."""
    if not args.nav2_params or args.rolling:
        return outputs
    grid = read_map_server(outputs["semantic_yaml"])[1]
    return {**write_nav2_params(args.nav2_params, params, resolution=args.resolution,
                                grid=grid), **outputs}
