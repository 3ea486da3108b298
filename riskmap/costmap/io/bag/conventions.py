"""Frame and topic names, t = 0 of an exported sequence and :class:`BagError`: what the
writer, the reader and the transforms share (plain Python, no rosbags)."""

from riskmap.costmap.errors import CostmapError

# REP 105 frames.
MAP_FRAME = "map"
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
CAMERA_LINK_FRAME = "camera_link"
OPTICAL_FRAME = "camera_color_optical_frame"

SEMANTIC_TOPIC = "/semantic_costmap/costmap"  # Nav2 names a costmap's grid <name>/costmap
CLASSIC_TOPIC = "/classic_costmap/costmap"
ROBOT_POSE_TOPIC = "/robot_pose"
PEOPLE_TOPIC = "/tracked_people"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"

# 2026-01-01T00:00:00Z: t = 0 of an exported sequence. tf treats stamp 0 as "latest", so
# a real epoch keeps RViz's lookups exact.
DEFAULT_START_NS = 1_767_225_600 * 10**9


class BagError(CostmapError):
    """A bag (or a sequence folder to export) is missing, incomplete or inconsistent."""
