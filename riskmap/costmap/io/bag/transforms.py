"""Rotation maths and the tf buffer of a bag (numpy only).

Rotations are 3x3 matrices or (x, y, z, w) quaternions as in ``geometry_msgs``; transforms
are 4x4 ``parent_from_child`` matrices in metres; stamps are integer nanoseconds.
"""

from __future__ import annotations

import math

import numpy as np

from riskmap.costmap.io.bag.conventions import TF_STATIC_TOPIC, TF_TOPIC, BagError

# link_from_optical (4x4): its columns are the optical frame's axes in camera_link.
LINK_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0, 0.0],
                            [-1.0, 0.0, 0.0, 0.0],
                            [0.0, -1.0, 0.0, 0.0],
                            [0.0, 0.0, 0.0, 1.0]])


def quaternion_from_matrix(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) unit quaternion of a 3x3 rotation, w >= 0."""
    m = np.asarray(R, np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 1e-300))
        v = [0.0, 0.0, 0.0]
        v[i] = s / 4
        v[j] = (m[j, i] + m[i, j]) / s
        v[k] = (m[k, i] + m[i, k]) / s
        q = (v[0], v[1], v[2], (m[k, j] - m[j, k]) / s)
    q = np.array(q) / np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return tuple(float(c) for c in q)


def matrix_from_quaternion(x: float, y: float, z: float, w: float) -> np.ndarray:
    """3x3 rotation of a quaternion (x, y, z, w); normalised first."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n < 1e-12:
        raise BagError("a quaternion of length 0 is no rotation")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def pose_matrix(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    """4x4 of a floor pose: (x, y, z) m, rotation ``yaw`` rad about +z."""
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = (x, y, z)
    return T


def _slerp(T0: np.ndarray, T1: np.ndarray, f: float) -> np.ndarray:
    """Transform between two 4x4s: translation linear, rotation by slerp, ``f`` in [0, 1]."""
    q0 = np.array(quaternion_from_matrix(T0[:3, :3]))
    q1 = np.array(quaternion_from_matrix(T1[:3, :3]))
    d = float(q0 @ q1)
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + f * (q1 - q0)
    else:
        a = math.acos(d)
        q = (math.sin((1 - f) * a) * q0 + math.sin(f * a) * q1) / math.sin(a)
    T = np.eye(4)
    T[:3, :3] = matrix_from_quaternion(*q)
    T[:3, 3] = (1 - f) * T0[:3, 3] + f * T1[:3, 3]
    return T


def _stamp_ns(stamp) -> int:
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


def _matrix_of(translation, rotation) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = matrix_from_quaternion(rotation.x, rotation.y, rotation.z, rotation.w)
    T[:3, 3] = (translation.x, translation.y, translation.z)
    return T


class TfBuffer:
    """The transforms of a bag's ``/tf`` (interpolated in time) and ``/tf_static``.

    ``lookup(target, source, stamp_ns)`` is target_from_source (4x4), walking from
    ``source`` up its parents to ``target``, as tf2 does for a frame below another.
    """

    def __init__(self, bag: str, tolerance_ns: int):
        self.bag = bag
        self.tolerance_ns = tolerance_ns
        self.static: dict[str, tuple[str, np.ndarray]] = {}
        self.dynamic: dict[str, tuple[str, list[int], list[np.ndarray]]] = {}

    def add(self, msg, static: bool) -> None:
        for t in msg.transforms:
            child, parent = t.child_frame_id.lstrip("/"), t.header.frame_id.lstrip("/")
            T = _matrix_of(t.transform.translation, t.transform.rotation)
            if static:
                self.static[child] = (parent, T)
            else:
                entry = self.dynamic.setdefault(child, (parent, [], []))
                entry[1].append(_stamp_ns(t.header.stamp))
                entry[2].append(T)

    def finish(self) -> None:
        """Sort each frame's transforms by stamp (messages may arrive out of order)."""
        for child, (parent, stamps, mats) in list(self.dynamic.items()):
            order = np.argsort(stamps, kind="stable")
            self.dynamic[child] = (parent, [stamps[i] for i in order], [mats[i] for i in order])

    def has_path(self, target: str, source: str) -> bool:
        f = source
        for _ in range(64):
            if f == target:
                return True
            if f in self.static:
                f = self.static[f][0]
            elif f in self.dynamic:
                f = self.dynamic[f][0]
            else:
                return False
        return False

    def _at(self, child: str, stamp_ns: int) -> tuple[str, np.ndarray]:
        parent, stamps, mats = self.dynamic[child]
        i = int(np.searchsorted(stamps, stamp_ns))
        if i < len(stamps) and stamps[i] == stamp_ns:
            return parent, mats[i]
        if 0 < i < len(stamps):
            f = (stamp_ns - stamps[i - 1]) / (stamps[i] - stamps[i - 1])
            return parent, _slerp(mats[i - 1], mats[i], f)
        near = 0 if i == 0 else len(stamps) - 1
        if abs(stamps[near] - stamp_ns) <= self.tolerance_ns:
            return parent, mats[near]
        raise BagError(
            f"{self.bag}: no transform {parent} -> {child} in {TF_TOPIC} at t = "
            f"{stamp_ns * 1e-9:.3f} s (it covers {stamps[0] * 1e-9:.3f} .. "
            f"{stamps[-1] * 1e-9:.3f} s); record tf over the whole camera stream")

    def lookup(self, target: str, source: str, stamp_ns: int) -> np.ndarray:
        T, f, chain = np.eye(4), source, [source]
        while f != target:
            if f in self.static:
                parent, Tp = self.static[f]
            elif f in self.dynamic:
                parent, Tp = self._at(f, stamp_ns)
            else:
                raise BagError(
                    f"{self.bag}: no transform from frame {source!r} to {target!r} in "
                    f"{TF_TOPIC} or {TF_STATIC_TOPIC} (followed {' -> '.join(chain)}); record "
                    "tf, name the world frame with --world-frame, or give a pose topic "
                    "(--pose-topic)")
            T, f = Tp @ T, parent
            chain.append(f)
            if len(chain) > 64:
                raise BagError(f"{self.bag}: tf has a loop through {' -> '.join(chain[:8])}")
        return T
