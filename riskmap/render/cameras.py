"""Camera positions from a weight-painted mesh (and the built-in hall's camera mesh), camera
poses and the raw-format camera file.

Frames: Blender world (z up, metres). A Blender camera looks along its local -z with +y up;
the raw format stores ``world_from_camera`` in the OpenCV convention (x right, y down,
z forward), i.e. the Blender camera frame with its y and z axes flipped.
"""

from __future__ import annotations

import math

import numpy as np

from riskmap.render.settings import RenderError, RenderSettings

# Blender camera axes -> OpenCV camera axes (flip y and z).
CV_FROM_BLENDER_CAM = np.diag([1.0, -1.0, -1.0, 1.0])

# Camera positions of the built-in hall keep this distance (m) from every object footprint
# so that no camera stands inside or right against an object.
CAMERA_CLEARANCE_M = 0.45
# Spacing (m) of the built-in hall's camera positions along x and y.
CAMERA_GRID_M = 1.0


def camera_position_mesh(collection, rng: np.random.Generator, size_x: float, size_y: float,
                         footprints, group: str = "camera"):
    """A hidden mesh object ``camera_positions`` of candidate camera positions over a floor.

    One vertex per 1 m cell (``CAMERA_GRID_M``) from x, y = 1 m up to 0.9 m short of ``size_x``,
    ``size_y`` (world frame, metres) at a random height of 0.3 to 1.5 m drawn from ``rng``. Its
    weight in vertex group ``group`` is 1 where the vertex keeps ``CAMERA_CLEARANCE_M`` from
    every footprint, else 0. ``footprints``: floor rectangles with ``contains(x, y, margin)``
    (:class:`riskmap.render.layout.Footprint`). The object is linked to ``collection``.
    """
    import bpy

    xs = np.arange(1.0, size_x - 0.9, CAMERA_GRID_M)
    ys = np.arange(1.0, size_y - 0.9, CAMERA_GRID_M)
    verts, weights = [], []
    for x in xs:
        for y in ys:
            verts.append((float(x), float(y), float(rng.uniform(0.3, 1.5))))
            free = not any(fp.contains(x, y, CAMERA_CLEARANCE_M) for fp in footprints)
            weights.append(1.0 if free else 0.0)
    mesh = bpy.data.meshes.new("camera_positions")
    mesh.from_pydata(verts, [], [])
    obj = bpy.data.objects.new("camera_positions", mesh)
    collection.objects.link(obj)
    vg = obj.vertex_groups.new(name=group)
    for i, w in enumerate(weights):
        vg.add([i], w, "REPLACE")
    obj.hide_render = True
    return obj


def camera_positions(obj, group: str = "camera", threshold: float = 0.5) -> np.ndarray:
    """World positions (N, 3) in metres of ``obj``'s vertices whose ``group`` weight >= threshold.

    Positions are returned in vertex order; vertices outside the group count as weight 0.
    """
    if obj is None or obj.type != "MESH":
        raise RenderError(f"camera mesh {getattr(obj, 'name', obj)!r} is not a mesh object")
    vg = obj.vertex_groups.get(group)
    if vg is None:
        raise RenderError(
            f"camera mesh {obj.name!r} has no vertex group {group!r}; weight-paint the vertices "
            f"where the camera may stand into a vertex group named {group!r}"
        )
    mw = np.array(obj.matrix_world)
    pts = []
    for v in obj.data.vertices:
        w = 0.0
        for g in v.groups:
            if g.group == vg.index:
                w = g.weight
                break
        if w >= threshold:
            pts.append((*v.co, 1.0))
    if not pts:
        raise RenderError(
            f"camera mesh {obj.name!r}: no vertex of group {group!r} has weight >= {threshold}; "
            "paint some vertices with a higher weight or lower --camera-threshold"
        )
    return (np.array(pts) @ mw.T)[:, :3]


def rotation_from_angles(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """World-from-camera rotation (3, 3) in OpenCV axes (columns: right, down, forward).

    yaw about world +z (0 looks along +x), pitch up from the horizontal, roll about the
    optical axis (positive turns the image clockwise as seen by the camera).
    """
    y, p, r = (math.radians(a) for a in (yaw_deg, pitch_deg, roll_deg))
    fwd = np.array([math.cos(p) * math.cos(y), math.cos(p) * math.sin(y), math.sin(p)])
    right = np.array([math.sin(y), -math.cos(y), 0.0])
    down = np.cross(fwd, right)
    cr, sr = math.cos(r), math.sin(r)
    right_r = cr * right + sr * down
    down_r = -sr * right + cr * down
    return np.stack([right_r, down_r, fwd], axis=1)


def world_from_camera(position, yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """4x4 world-from-camera pose (OpenCV camera axes), translation in metres."""
    m = np.eye(4)
    m[:3, :3] = rotation_from_angles(yaw_deg, pitch_deg, roll_deg)
    m[:3, 3] = position
    return m


def intrinsics(settings: RenderSettings) -> np.ndarray:
    """Pinhole K (3, 3) in pixels for a horizontally fitted sensor and square pixels."""
    fx = settings.focal_mm / settings.sensor_mm * settings.width
    return np.array(
        [[fx, 0.0, settings.width / 2.0], [0.0, fx, settings.height / 2.0], [0.0, 0.0, 1.0]]
    )


def camera_record(settings: RenderSettings, pose_cv: np.ndarray, **extra) -> dict:
    """The raw format's ``cameras/<stem>.json`` content."""
    return {
        "width": settings.width,
        "height": settings.height,
        "K": intrinsics(settings).tolist(),
        "world_from_camera": np.asarray(pose_cv, float).tolist(),
        **extra,
    }


class PoseSampler:
    """Steps through valid positions and draws angles from the configured intervals.

    Image ``j`` of a layout starts at position ``order[j mod N]``; every ``tries_per_position``
    rejected attempts move it on to the next position. ``order`` is a permutation drawn from
    the layout's seed, so the walk is the same in every shard process.
    """

    def __init__(self, positions: np.ndarray, settings: RenderSettings, layout_rng, tries=4):
        self.positions = positions
        self.settings = settings
        self.order = layout_rng.permutation(len(positions))
        self.tries_per_position = tries

    def draw(self, image_in_layout: int, attempt: int, rng) -> tuple[int, np.ndarray, tuple]:
        """(vertex number, position (3,) m, (yaw, pitch, roll) deg) of one attempt."""
        s = self.settings
        k = (image_in_layout + attempt // self.tries_per_position) % len(self.order)
        pos = self.positions[self.order[k]]
        angles = tuple(float(rng.uniform(lo, hi)) for lo, hi in (s.yaw, s.pitch, s.roll))
        return int(self.order[k]), pos, angles


def apply_to_blender_camera(cam_obj, settings: RenderSettings, pose_cv: np.ndarray) -> None:
    """Place a Blender camera object at ``pose_cv`` (OpenCV axes) with the settings' optics."""
    from mathutils import Matrix

    cam_obj.matrix_world = Matrix((pose_cv @ CV_FROM_BLENDER_CAM).tolist())
    cam = cam_obj.data
    cam.type = "PERSP"
    cam.lens_unit = "MILLIMETERS"
    cam.lens = settings.focal_mm
    cam.sensor_fit = "HORIZONTAL"
    cam.sensor_width = settings.sensor_mm
    cam.shift_x = cam.shift_y = 0.0
    cam.clip_start = 0.05
    cam.clip_end = 1000.0
