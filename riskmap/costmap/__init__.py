"""Risk-aware semantic costmap: safety-class margins in the costmap_2d / Nav2 convention.

Costs: 254 lethal, 253 inscribed, 252·exp(−k·(d − r_inscribed)) up to each class's inflation
radius, 0 free, 255 unknown; grids are ``[row, col]`` with row 0 the lowest y and the origin the
world (x, y) in metres of cell (0, 0)'s lower-left corner.

The real-time core (no plotting, no ROS, no torch; importing this package loads only it):
``types`` (detections, poses, people, checks), ``params`` (per-class margins, the ``plugins``
list), ``geometry`` (camera, back-projection, grid), ``labels`` (which depth points a detection
labels), ``inflation`` (fast and reference inflation), ``layer`` (the layer interface and the one
combine rule), the layers ``obstacle_layer``, ``inflation_layer``, ``social`` (proxemic cost,
tracker), ``keepout_layer``, ``unknown_layer``, ``layers`` (single-frame semantic and classic
costmaps), ``raytrace``, ``fusion`` (frames fused over time, incrementally).

Around it: ``frame`` (one RGB-D frame end to end), ``pipeline`` (a sequence fused into sinks),
``sequence`` (a rendered sequence as fusion input), ``scoring`` (Table 3's counts), ``io``
(map_server, .npy), ``figure`` and ``video`` (drawing), ``bag`` (ROS 2 bags), ``benchmark``.
"""

from riskmap.costmap.fusion import (
    FrameObservation,
    FusedCostmap,
    FusionError,
    FusionUpdate,
    frame_observation,
)
from riskmap.costmap.geometry import Camera, GridSpec, load_camera
from riskmap.costmap.layers.obstacle import ObstacleGrid
from riskmap.costmap.master import classic_costmap, semantic_costmap
from riskmap.costmap.params import CostmapParams, Inflation, SocialParams, load_params
from riskmap.costmap.tracker import HumanTracker
from riskmap.costmap.types import Detection, Human, RobotPose

__all__ = [
    "Camera",
    "CostmapParams",
    "Detection",
    "FrameObservation",
    "FusedCostmap",
    "FusionError",
    "FusionUpdate",
    "GridSpec",
    "Human",
    "HumanTracker",
    "Inflation",
    "ObstacleGrid",
    "RobotPose",
    "SocialParams",
    "classic_costmap",
    "frame_observation",
    "load_camera",
    "load_params",
    "semantic_costmap",
]
