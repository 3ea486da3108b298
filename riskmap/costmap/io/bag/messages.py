"""The ROS 2 message types (rosbags' typestore) and the message builders that the writer and
the export share: stamps, headers, poses and transforms from 4x4 matrices."""

from __future__ import annotations

import numpy as np
from rosbags.typesys import Stores, get_typestore

from riskmap.costmap.io.bag.transforms import quaternion_from_matrix

# Message definitions of ROS 2 Jazzy; the types used here are the same in every ROS 2 distro.
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_T = TYPESTORE.types


def _time_msg(stamp_ns: int):
    return _T["builtin_interfaces/msg/Time"](sec=int(stamp_ns // 10**9),
                                             nanosec=int(stamp_ns % 10**9))


def _header(stamp_ns: int, frame_id: str):
    return _T["std_msgs/msg/Header"](stamp=_time_msg(stamp_ns), frame_id=frame_id)


def _pose_msg(T: np.ndarray):
    qx, qy, qz, qw = quaternion_from_matrix(T[:3, :3])
    return _T["geometry_msgs/msg/Pose"](
        position=_T["geometry_msgs/msg/Point"](x=float(T[0, 3]), y=float(T[1, 3]),
                                               z=float(T[2, 3])),
        orientation=_T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))


def _transform_msg(stamp_ns: int, parent: str, child: str, T: np.ndarray):
    qx, qy, qz, qw = quaternion_from_matrix(T[:3, :3])
    tf = _T["geometry_msgs/msg/Transform"](
        translation=_T["geometry_msgs/msg/Vector3"](x=float(T[0, 3]), y=float(T[1, 3]),
                                                    z=float(T[2, 3])),
        rotation=_T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))
    return _T["geometry_msgs/msg/TransformStamped"](header=_header(stamp_ns, parent),
                                                    child_frame_id=child, transform=tf)
