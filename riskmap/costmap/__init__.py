"""Risk-aware semantic costmap: safety-class margins in the costmap_2d / Nav2 convention.

Costs: 254 lethal, 253 inscribed, 252·exp(−k·(d − r_inscribed)) up to each class's inflation
radius, 0 free, 255 unknown; grids are ``[row, col]`` with row 0 the lowest y and the origin the
world (x, y) in metres of cell (0, 0)'s lower-left corner.

The real-time core, at the package's top (no plotting, no ROS, no torch; importing this
package loads only it): ``errors`` (the one :class:`~riskmap.costmap.errors.CostmapError`
base), ``costs`` (the cost values, unknown space, the OccupancyGrid translation), ``params``
(every parameter and default, and the one front door :func:`load_params`), ``registry`` (which
class a ``plugins`` name picks), ``types`` (detections, poses, people, the input
:class:`~riskmap.costmap.types.RgbdFrame` and the result
:class:`~riskmap.costmap.types.CostmapFrame`), ``geometry`` (camera, the one projection
kernel, :class:`GridSpec` with world↔cell and cell windows), ``labels`` (the one frame
preprocessing :func:`observe`), ``inflation`` (kernels), ``raytrace``, ``tracker`` (people),
``master`` (the combine rule, single-frame maps), ``fusion`` (frames fused over time,
incrementally); ``layers/`` (the interface, their build, one file per layer).

Over it: ``io/`` (map_server files, the Nav2 parameter file, figure, video, ROS 2 ``bag/``)
and ``pipeline/`` (``frame``: one RGB-D frame end to end; ``drive``: the one drive path, frames
fused into sinks; ``sequence``: a rendered drive as input; ``scoring``: Table 3's counts;
``benchmark``: the benchmarks' hall).
"""

from riskmap.costmap.fusion import FusedCostmap, FusionError, FusionUpdate
from riskmap.costmap.geometry import Camera, GridSpec, load_camera
from riskmap.costmap.labels import Observation, observe
from riskmap.costmap.layers.obstacle import ObstacleGrid
from riskmap.costmap.master import classic_costmap, semantic_costmap
from riskmap.costmap.params import CostmapParams, Inflation, SocialParams, load_params
from riskmap.costmap.tracker import HumanTracker
from riskmap.costmap.types import Detection, Human, RobotPose

__all__ = [
    "Camera",
    "CostmapParams",
    "Detection",
    "FusedCostmap",
    "FusionError",
    "FusionUpdate",
    "GridSpec",
    "Human",
    "HumanTracker",
    "Inflation",
    "Observation",
    "ObstacleGrid",
    "RobotPose",
    "SocialParams",
    "classic_costmap",
    "load_camera",
    "load_params",
    "observe",
    "semantic_costmap",
]
