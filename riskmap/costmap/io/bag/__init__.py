"""ROS 2 bags (``rosbags``, pure Python): fused costmaps out, RGB-D camera recordings in, and
the renderer's raw sequence folders exported to such recordings.

Conventions (REP 103 / REP 105): the world frame ``map`` is x forward, y left, z up in
metres, the same axes as the renderer's world (z up, floor z = 0), so world coordinates are
copied unchanged; ``map`` -> ``odom`` is the identity (the renderer's poses do not drift)
and ``odom`` -> ``base_link`` is the robot's floor pose (x, y, yaw). The camera's optical
frame (``camera_color_optical_frame``: z forward, x right, y down) has exactly the axes of the
renderer's camera files (OpenCV convention), so ``world_from_camera`` is ``map`` ->
optical frame as it is; its body frame ``camera_link`` (x forward, y left, z up) holds it
by :data:`LINK_FROM_OPTICAL` (x_opt = -y_link, y_opt = -z_link, z_opt = x_link; rpy
(-pi/2, 0, -pi/2), quaternion (-0.5, 0.5, -0.5, 0.5)).

Costmaps go out as ``nav_msgs/msg/OccupancyGrid`` in ``map`` on :data:`SEMANTIC_TOPIC` and
:data:`CLASSIC_TOPIC` (Nav2's ``<name>/costmap``, latched): ``data`` row-major from the
grid's origin (row 0 = lowest y, as ``grid[row, col]``), ``info.origin`` the world pose of
cell (0, 0)'s lower-left corner, costs translated as Nav2's costmap_2d publisher does
(:func:`~riskmap.costmap.costs.translate_to_occupancy`: 0 -> 0, 1..252 -> 1 + 97 (c - 1)
// 251, 253 -> 99, 254 -> 100, 255 unknown -> -1). A fused drive's obstacle points go out as
``sensor_msgs/msg/PointCloud2`` (x, y, z float32 in ``map``) on ``/riskmap/<class>/points``
and ``/riskmap/all/points``, what the Nav2 parameter file's obstacle layers subscribe to.
Times: header stamps in nanoseconds; a sequence's t = 0 is :data:`DEFAULT_START_NS` unless
told otherwise.

Modules: ``conventions`` (frame and topic names, :class:`BagError`), ``transforms``
(rotation maths, :class:`TfBuffer`; numpy only), ``messages`` (typestore, message builders),
``writer`` (OccupancyGrid, :class:`CostmapBagWriter`) and ``reader`` (costmap, pose and
RGB-D bags in, :class:`Topics`; :func:`export_sequence_bag`).
"""

from riskmap.costmap.io.bag.conventions import (
    BASE_FRAME,
    CAMERA_LINK_FRAME,
    CLASSIC_TOPIC,
    DEFAULT_START_NS,
    MAP_FRAME,
    ODOM_FRAME,
    OPTICAL_FRAME,
    PEOPLE_TOPIC,
    ROBOT_POSE_TOPIC,
    SEMANTIC_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    BagError,
)
from riskmap.costmap.io.bag.messages import TYPESTORE
from riskmap.costmap.io.bag.reader import (
    DEPTH_ENCODINGS,
    GridMessage,
    RgbdFrame,
    Topics,
    camera_info_msg,
    export_sequence_bag,
    read_costmap_bag,
    read_pose_bag,
    read_rgbd_bag,
)
from riskmap.costmap.io.bag.transforms import (
    LINK_FROM_OPTICAL,
    TfBuffer,
    matrix_from_quaternion,
    pose_matrix,
    quaternion_from_matrix,
)
from riskmap.costmap.io.bag.writer import (
    LATCHED_QOS,
    CostmapBagWriter,
    StreamWriter,
    occupancy_grid_msg,
    pointcloud2_msg,
    write_costmap_bag,
)

__all__ = [
    "BASE_FRAME",
    "CAMERA_LINK_FRAME",
    "CLASSIC_TOPIC",
    "DEFAULT_START_NS",
    "DEPTH_ENCODINGS",
    "LATCHED_QOS",
    "LINK_FROM_OPTICAL",
    "MAP_FRAME",
    "ODOM_FRAME",
    "OPTICAL_FRAME",
    "PEOPLE_TOPIC",
    "ROBOT_POSE_TOPIC",
    "SEMANTIC_TOPIC",
    "TF_STATIC_TOPIC",
    "TF_TOPIC",
    "TYPESTORE",
    "BagError",
    "CostmapBagWriter",
    "GridMessage",
    "RgbdFrame",
    "StreamWriter",
    "TfBuffer",
    "Topics",
    "camera_info_msg",
    "export_sequence_bag",
    "matrix_from_quaternion",
    "occupancy_grid_msg",
    "pointcloud2_msg",
    "pose_matrix",
    "quaternion_from_matrix",
    "read_costmap_bag",
    "read_pose_bag",
    "read_rgbd_bag",
    "write_costmap_bag",
]
