"""Risk-aware semantic costmap: safety-class margins in the costmap_2d / Nav2 convention.

Costs: 254 lethal, 253 inscribed, 252·exp(−k·(d − r_inscribed)) up to each class's inflation
radius, 0 free, 255 unknown; grids are ``[row, col]`` with row 0 the lowest y and the origin the
world (x, y) in metres of cell (0, 0)'s lower-left corner. Modules: ``params`` (per-class
margins), ``geometry`` (camera, back-projection, grid), ``inflation`` (fast and reference
inflation), ``layers`` (class layers, semantic and classic costmaps), ``social`` (proxemic
cost, tracker), ``io`` (map_server, .npy), ``figure`` (comparison figure), ``frame`` (one
RGB-D frame end to end), ``raytrace`` (cells a depth ray crosses), ``fusion`` (frames fused over
time with ray-trace clearing, per-class persistence and incremental updates, world-fixed or
rolling; ``fuse_sequence`` frame by frame), ``sequence`` (a rendered sequence as fusion input,
the tracker's velocity error against its ground truth), ``bag`` (ROS 2 bags: OccupancyGrid
out, RGB-D + camera_info + tf in), ``video`` (classic | semantic video and frame strip),
``benchmark`` (what the costmap benchmarks share).
"""

from riskmap.costmap.frame import (
    Detection,
    FrameChoice,
    FrameCostmap,
    RobotPose,
    costmap_from_frame,
    detections_from_ground_truth,
    detections_from_run,
    pick_contrast_frame,
    save_costmaps,
    write_costmap_outputs,
)
from riskmap.costmap.fusion import (
    FrameObservation,
    FusedCostmap,
    FusedFrame,
    FusionError,
    FusionFrame,
    FusionUpdate,
    frame_observation,
    fuse_sequence,
)
from riskmap.costmap.geometry import Camera, GridSpec, load_camera
from riskmap.costmap.layers import ObstacleGrid, classic_costmap, semantic_costmap
from riskmap.costmap.params import CostmapParams, Inflation, SocialParams, load_params
from riskmap.costmap.social import Human, HumanTracker

__all__ = [
    "Camera",
    "CostmapParams",
    "Detection",
    "FrameChoice",
    "FrameCostmap",
    "FrameObservation",
    "FusedCostmap",
    "FusedFrame",
    "FusionError",
    "FusionFrame",
    "FusionUpdate",
    "GridSpec",
    "Human",
    "HumanTracker",
    "Inflation",
    "ObstacleGrid",
    "RobotPose",
    "SocialParams",
    "classic_costmap",
    "costmap_from_frame",
    "detections_from_ground_truth",
    "detections_from_run",
    "frame_observation",
    "fuse_sequence",
    "load_camera",
    "load_params",
    "pick_contrast_frame",
    "save_costmaps",
    "semantic_costmap",
    "write_costmap_outputs",
]
