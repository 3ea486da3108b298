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

from riskmap.utils.cli import fail, run_guarded, watch_output  # noqa: E402
from riskmap.utils.warnings_filter import filter_third_party_warnings  # noqa: E402

filter_third_party_warnings()

from riskmap.costmap.errors import CostmapError  # noqa: E402
from riskmap.costmap.pipeline.command import (  # noqa: E402
    add_arguments,
    check_arguments,
    output_folders,
    write_outputs,
)
from riskmap.costmap.pipeline.frame import DetectorError  # noqa: E402
from riskmap.engine.operating_points import OperatingPointsError, run_operating_points  # noqa: E402

log = logging.getLogger("costmap")
#: the --run predictors this call made (main reports their detections with an empty mask)
PREDICTORS: list = []


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    add_arguments(p)
    args = p.parse_args(argv)
    check_arguments(p, args)
    return args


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
            predictor = RunPredictor(run_dir, operating_points=points)
        except (FileNotFoundError, RunFolderError) as e:  # not a training run, no finished
            # stage, or a refused one (a python tag in config.yaml, config and weights disagree)
            raise DetectorError(str(e)) from None
        PREDICTORS.append(predictor)  # main prints its empty-mask count
        return predictor
    return make_predictor, f"{Path(run_dir).name} ({points.describe()})"


def main(argv=None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    args = parse_args(argv)
    for folder in output_folders(args):
        watch_output(folder)  # a failed or interrupted run leaves no empty folders
    PREDICTORS.clear()
    try:
        make_predictor, source = (run_predictor(args.run, args.score_thresh) if args.run
                                  else (None, "ground truth"))
        paths = write_outputs(args, make_predictor, source)
    except CostmapError as e:
        return fail(str(e))  # one line: a YAML parser's message spans several
    empty = sum(getattr(p, "empty_masks", 0) for p in PREDICTORS)
    if empty:
        frames = sum(getattr(p, "images", 0) for p in PREDICTORS)
        print(f"warning: {empty} detections kept on {frames} frames have an empty mask (no "
              "pixel): they mark no margin", file=sys.stderr)
    for key, path in paths.items():
        print(f"{key}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(run_guarded(main))
