"""Mesh building primitives: boxes, cylinders and spheres collected into one bmesh.

A bpy module (it imports bpy at its top): import it only where Blender work starts.
Units are metres and radians; coordinates are the mesh's local frame (z up), which becomes the
Blender world frame once the object is placed.
"""

from __future__ import annotations

import math

import bpy

# isort: split
# bmesh and mathutils become importable only once bpy is imported
import bmesh
from mathutils import Matrix, Vector


class MeshBuilder:
    """Collects boxes, cylinders and spheres, each tagged with a material kind, into one mesh.

    The material kinds become the mesh's material slots in first-use order.
    """

    def __init__(self):
        self.bm = bmesh.new()
        self.kinds: list[str] = []

    def _slot(self, kind: str) -> int:
        if kind not in self.kinds:
            self.kinds.append(kind)
        return self.kinds.index(kind)

    def _tag(self, verts, kind: str) -> None:
        slot = self._slot(kind)
        for f in {f for v in verts for f in v.link_faces}:
            f.material_index = slot

    @staticmethod
    def _matrix(center, size, rot=None, base=None) -> Matrix:
        """base @ translate(center) @ rot @ scale(size); ``rot`` is a 3x3 or 4x4 Matrix."""
        m = Matrix.Translation(center)
        if rot is not None:
            m = m @ (rot if len(rot) == 4 else rot.to_4x4())
        m = m @ Matrix.Diagonal((*size, 1.0))
        return m if base is None else base @ m

    def box(self, center, size, kind, rot=None, base=None) -> None:
        """Axis-aligned (or ``rot``-rotated) box of full ``size`` (x, y, z) m at ``center``.

        ``base`` (a 4x4 Matrix) moves the box into another frame, e.g. a laptop's lid.
        """
        ret = bmesh.ops.create_cube(self.bm, size=1.0,
                                    matrix=self._matrix(center, size, rot, base))
        self._tag(ret["verts"], kind)

    def cylinder(self, center, radius, length, kind, axis="z", segments=12, rot=None,
                 base=None) -> None:
        """Capped cylinder along ``axis`` (x, y or z) of ``length`` m centred at ``center``."""
        turn = {"z": Matrix.Identity(4), "x": Matrix.Rotation(math.pi / 2, 4, "Y"),
                "y": Matrix.Rotation(math.pi / 2, 4, "X")}[axis]
        m = self._matrix(center, (1.0, 1.0, 1.0), rot, base) @ turn
        ret = bmesh.ops.create_cone(self.bm, cap_ends=True, segments=segments, radius1=radius,
                                    radius2=radius, depth=length, matrix=m)
        self._tag(ret["verts"], kind)

    def sphere(self, center, radius, kind, base=None) -> None:
        """UV sphere (12 x 8 segments) of ``radius`` m at ``center``."""
        m = self._matrix(center, (1.0, 1.0, 1.0), None, base)
        ret = bmesh.ops.create_uvsphere(self.bm, u_segments=12, v_segments=8, radius=radius,
                                        matrix=m)
        self._tag(ret["verts"], kind)

    def segment(self, a, b, radius, kind, segments=10) -> None:
        """Cylinder from point ``a`` to point ``b`` (limbs)."""
        a, b = Vector(a), Vector(b)
        d = b - a
        rot = Vector((0, 0, 1)).rotation_difference(d.normalized()).to_matrix()
        self.cylinder((a + b) / 2, radius, d.length, kind, "z", segments, rot=rot)

    def ground(self) -> None:
        """Shift the geometry so its lowest point rests on z = 0."""
        zmin = min(v.co.z for v in self.bm.verts)
        bmesh.ops.translate(self.bm, vec=(0.0, 0.0, -zmin), verts=self.bm.verts)

    def finish(self, name: str) -> tuple[bpy.types.Mesh, list[str]]:
        """A new mesh data-block ``name`` and its material kinds (one per slot); frees the bmesh."""
        mesh = bpy.data.meshes.new(name)
        self.bm.normal_update()
        self.bm.to_mesh(mesh)
        self.bm.free()
        return mesh, list(self.kinds)
