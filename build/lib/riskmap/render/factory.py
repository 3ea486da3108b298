"""The built-in procedural factory hall, generated from a random generator.

Units are metres, Blender world frame (z up, floor at z = 0, the hall's inner corner at the
origin, x along the rack rows). Every annotated object is one Blender object with the custom
property ``category`` (its individual class of Table 1); repeated objects share one mesh
data-block and vary by object-linked materials. Hall, tables and lights are background.
The camera mesh has one vertex per 1 m floor cell at a random robot height of 0.3 to 1.5 m,
weight 1 in free floor space (aisles, open areas) and 0 inside or next to objects.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, field

import numpy as np

# Material kinds: (hue range, saturation range, value range, roughness range, metallic range).
MATERIAL_KINDS: dict[str, tuple] = {
    "floor": ((0.05, 0.12), (0.0, 0.12), (0.25, 0.5), (0.6, 0.9), (0.0, 0.0)),
    "wall": ((0.05, 0.15), (0.0, 0.15), (0.55, 0.85), (0.7, 0.95), (0.0, 0.0)),
    "ceiling": ((0.0, 1.0), (0.0, 0.05), (0.5, 0.8), (0.7, 0.9), (0.0, 0.2)),
    "steel": ((0.55, 0.65), (0.0, 0.08), (0.45, 0.75), (0.2, 0.5), (0.8, 1.0)),
    "paint": ((0.0, 1.0), (0.55, 0.95), (0.45, 0.9), (0.3, 0.6), (0.0, 0.3)),
    "rack_paint": ((0.02, 0.12), (0.7, 0.95), (0.6, 0.95), (0.3, 0.5), (0.1, 0.4)),
    "rack_frame": ((0.55, 0.65), (0.5, 0.9), (0.3, 0.6), (0.3, 0.5), (0.1, 0.4)),
    "wood": ((0.07, 0.1), (0.3, 0.5), (0.5, 0.8), (0.7, 0.9), (0.0, 0.0)),
    "cardboard": ((0.07, 0.09), (0.4, 0.6), (0.45, 0.7), (0.75, 0.95), (0.0, 0.0)),
    "tape": ((0.0, 1.0), (0.0, 0.6), (0.3, 0.9), (0.3, 0.5), (0.0, 0.0)),
    "plastic": ((0.0, 1.0), (0.3, 0.9), (0.3, 0.9), (0.3, 0.6), (0.0, 0.0)),
    "dark": ((0.0, 1.0), (0.0, 0.2), (0.03, 0.12), (0.4, 0.8), (0.0, 0.2)),
    "screen": ((0.55, 0.7), (0.2, 0.5), (0.02, 0.08), (0.05, 0.15), (0.0, 0.0)),
    "skin": ((0.03, 0.08), (0.3, 0.6), (0.3, 0.9), (0.4, 0.6), (0.0, 0.0)),
    "cloth": ((0.0, 1.0), (0.1, 0.7), (0.15, 0.8), (0.8, 1.0), (0.0, 0.0)),
    "vest": ((0.1, 0.16), (0.9, 1.0), (0.85, 1.0), (0.5, 0.7), (0.0, 0.0)),
    "door": ((0.0, 1.0), (0.0, 0.5), (0.3, 0.85), (0.3, 0.6), (0.0, 0.5)),
    "table": ((0.06, 0.1), (0.2, 0.5), (0.35, 0.8), (0.4, 0.8), (0.0, 0.1)),
}
VARIANTS_PER_KIND = 4

EUR_PALLET = (1.2, 0.8, 0.144)  # length x width x height, metres


@dataclass
class Footprint:
    """An axis-aligned floor rectangle (metres) that the camera must keep out of."""

    x0: float
    y0: float
    x1: float
    y1: float

    def overlaps(self, o: Footprint, margin: float = 0.0) -> bool:
        return not (self.x1 + margin <= o.x0 or o.x1 + margin <= self.x0
                    or self.y1 + margin <= o.y0 or o.y1 + margin <= self.y0)

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        return (self.x0 - margin <= x <= self.x1 + margin
                and self.y0 - margin <= y <= self.y1 + margin)


def _footprint(x, y, sx, sy, yaw) -> Footprint:
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    hx, hy = (sx * c + sy * s) / 2, (sx * s + sy * c) / 2
    return Footprint(x - hx, y - hy, x + hx, y + hy)


class MeshBuilder:
    """Collects boxes, cylinders and spheres (each with a material kind) into one mesh."""

    def __init__(self):
        import bpy  # noqa: F401, I001  (bpy first: it makes bmesh importable)
        import bmesh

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
    def _matrix(center, size, rot=None, base=None):
        from mathutils import Matrix

        m = Matrix.Translation(center)
        if rot is not None:
            m = m @ (rot if len(rot) == 4 else rot.to_4x4())
        m = m @ Matrix.Diagonal((*size, 1.0))
        return m if base is None else base @ m

    def box(self, center, size, kind, rot=None, base=None) -> None:
        """Axis-aligned (or ``rot``-rotated) box of full ``size`` (x, y, z) at ``center``."""
        import bmesh

        ret = bmesh.ops.create_cube(self.bm, size=1.0,
                                    matrix=self._matrix(center, size, rot, base))
        self._tag(ret["verts"], kind)

    def cylinder(self, center, radius, length, kind, axis="z", segments=12, rot=None,
                 base=None) -> None:
        """Capped cylinder along ``axis`` (x, y or z) of ``length`` centred at ``center``."""
        import bmesh
        from mathutils import Matrix

        turn = {"z": Matrix.Identity(4), "x": Matrix.Rotation(math.pi / 2, 4, "Y"),
                "y": Matrix.Rotation(math.pi / 2, 4, "X")}[axis]
        m = self._matrix(center, (1.0, 1.0, 1.0), rot, base) @ turn
        ret = bmesh.ops.create_cone(self.bm, cap_ends=True, segments=segments, radius1=radius,
                                    radius2=radius, depth=length, matrix=m)
        self._tag(ret["verts"], kind)

    def sphere(self, center, radius, kind, base=None) -> None:
        import bmesh

        m = self._matrix(center, (1.0, 1.0, 1.0), None, base)
        ret = bmesh.ops.create_uvsphere(self.bm, u_segments=12, v_segments=8, radius=radius,
                                        matrix=m)
        self._tag(ret["verts"], kind)

    def segment(self, a, b, radius, kind, segments=10) -> None:
        """Cylinder from point ``a`` to point ``b`` (limbs)."""
        from mathutils import Vector

        a, b = Vector(a), Vector(b)
        d = b - a
        rot = Vector((0, 0, 1)).rotation_difference(d.normalized()).to_matrix()
        self.cylinder((a + b) / 2, radius, d.length, kind, "z", segments, rot=rot)

    def ground(self) -> None:
        """Shift the geometry so its lowest point rests on z = 0."""
        import bmesh

        zmin = min(v.co.z for v in self.bm.verts)
        bmesh.ops.translate(self.bm, vec=(0.0, 0.0, -zmin), verts=self.bm.verts)

    def finish(self, name: str):
        import bpy

        mesh = bpy.data.meshes.new(name)
        self.bm.normal_update()
        self.bm.to_mesh(mesh)
        self.bm.free()
        return mesh, list(self.kinds)


@dataclass
class Factory:
    """State while one layout is generated."""

    rng: np.random.Generator
    scene: object
    collection: object
    materials: dict = field(default_factory=dict)
    mesh_kinds: dict = field(default_factory=dict)
    counters: dict = field(default_factory=dict)
    footprints: list = field(default_factory=list)
    counts: dict = field(default_factory=dict)

    # -- materials and objects -------------------------------------------------------------
    def make_materials(self) -> None:
        import bpy

        for kind, (h, s, v, r, m) in MATERIAL_KINDS.items():
            mats = []
            for i in range(VARIANTS_PER_KIND):
                mat = bpy.data.materials.new(f"{kind}_{i}")
                if mat.node_tree is None:
                    mat.use_nodes = True
                bsdf = mat.node_tree.nodes["Principled BSDF"]
                rgb = colorsys.hsv_to_rgb(self.rng.uniform(*h) % 1.0, self.rng.uniform(*s),
                                          self.rng.uniform(*v))
                # sRGB-looking values -> linear reflectance
                lin = [c ** 2.2 for c in rgb]
                bsdf.inputs["Base Color"].default_value = (*lin, 1.0)
                bsdf.inputs["Roughness"].default_value = float(self.rng.uniform(*r))
                bsdf.inputs["Metallic"].default_value = float(self.rng.uniform(*m))
                mat.diffuse_color = (*lin, 1.0)
                mats.append(mat)
            self.materials[kind] = mats

    def mesh(self, builder: MeshBuilder, name: str):
        mesh, kinds = builder.finish(name)
        for k in kinds:
            mesh.materials.append(self.materials[k][0])
        self.mesh_kinds[mesh.name] = kinds
        return mesh

    def add(self, mesh, category: str | None, loc, yaw: float = 0.0, name: str | None = None,
            rot=None):
        """Link a new object using (shared) ``mesh``; per-object random material variants."""
        import bpy
        from mathutils import Euler

        base = name or (category or "background").replace(" ", "_")
        n = self.counters.get(base, 0)
        self.counters[base] = n + 1
        obj = bpy.data.objects.new(f"{base}_{n:03d}", mesh)
        self.collection.objects.link(obj)
        obj.location = loc
        obj.rotation_euler = Euler(rot if rot is not None else (0.0, 0.0, yaw))
        for slot, kind in zip(obj.material_slots, self.mesh_kinds[mesh.name], strict=True):
            slot.link = "OBJECT"
            slot.material = self.materials[kind][int(self.rng.integers(VARIANTS_PER_KIND))]
        if category is not None:
            obj["category"] = category
            self.counts[category] = self.counts.get(category, 0) + 1
        return obj

    def free_spot(self, region: Footprint, size, tries=40, margin=0.3, yaw=None):
        """Random (x, y, yaw) in ``region`` whose footprint overlaps no earlier one, or None."""
        for _ in range(tries):
            a = float(self.rng.uniform(0, 2 * math.pi)) if yaw is None else yaw
            fp0 = _footprint(0, 0, size[0], size[1], a)
            hx, hy = fp0.x1, fp0.y1
            if region.x1 - region.x0 < 2 * hx or region.y1 - region.y0 < 2 * hy:
                return None
            x = float(self.rng.uniform(region.x0 + hx, region.x1 - hx))
            y = float(self.rng.uniform(region.y0 + hy, region.y1 - hy))
            fp = _footprint(x, y, size[0], size[1], a)
            if not any(fp.overlaps(o, margin) for o in self.footprints):
                self.footprints.append(fp)
                return x, y, a
        return None


# -- meshes of the object classes --------------------------------------------------------------

def pallet_mesh(f: Factory):
    """EUR pallet 1200 x 800 x 144 mm, long side along x, origin at the floor centre."""
    b = MeshBuilder()
    L, W, _ = EUR_PALLET
    for y in np.linspace(-W / 2 + 0.05, W / 2 - 0.05, 3):  # bottom boards
        b.box((0, y, 0.011), (L, 0.1, 0.022), "wood")
    for x in (-L / 2 + 0.0725, 0.0, L / 2 - 0.0725):
        for y in np.linspace(-W / 2 + 0.05, W / 2 - 0.05, 3):  # blocks
            b.box((x, y, 0.061), (0.145, 0.1, 0.078), "wood")
        b.box((x, 0, 0.111), (0.145, W, 0.022), "wood")  # stringer boards
    for y in np.linspace(-W / 2 + 0.05, W / 2 - 0.05, 5):  # top deck
        b.box((0, y, 0.133), (L, 0.1 if abs(y) > 0.01 else 0.145, 0.022), "wood")
    return f.mesh(b, "europallet")


def carton_mesh(f: Factory, size):
    b = MeshBuilder()
    sx, sy, sz = size
    b.box((0, 0, sz / 2), size, "cardboard")
    b.box((0, 0, sz + 0.001), (sx * 1.001, 0.05, 0.003), "tape")
    return f.mesh(b, "carton")


def rack_mesh(f: Factory, bays: int, levels: list[float], height: float):
    """Pallet racking, ``bays`` x 2.7 m along x, 1.1 m deep, origin at floor centre."""
    b = MeshBuilder()
    bay, depth = 2.7, 1.1
    L = bays * bay
    for i in range(bays + 1):
        x = -L / 2 + i * bay
        for y in (-depth / 2, depth / 2):
            b.box((x, y, height / 2), (0.09, 0.07, height), "rack_frame")
        for z in np.arange(0.3, height - 0.3, 0.9):  # side-frame bracing
            b.box((x, 0, z), (0.04, depth, 0.03), "rack_frame")
    for z in levels:
        for y in (-depth / 2, depth / 2):
            b.box((0, y, z - 0.06), (L, 0.05, 0.12), "rack_paint")
    return f.mesh(b, "rack")


def shelf_mesh(f: Factory, width: float, depth: float, height: float, boards: list[float]):
    """Light shelving unit, ``width`` along x, origin at floor centre."""
    b = MeshBuilder()
    for x in (-width / 2 + 0.02, width / 2 - 0.02):
        for y in (-depth / 2 + 0.02, depth / 2 - 0.02):
            b.box((x, y, height / 2), (0.035, 0.035, height), "steel")
    for z in boards:
        b.box((0, 0, z - 0.01), (width, depth, 0.02), "wood" if width > 1.5 else "steel")
    b.box((0, depth / 2 - 0.01, height / 2), (width - 0.05, 0.01, 0.02), "steel")
    return f.mesh(b, "shelf")


def _wheels(b: MeshBuilder, xs, ys, r, width=0.04):
    for x in xs:
        for y in ys:
            b.cylinder((x, y, r), r, width, "dark", axis="y", segments=12)


def trolley_mesh(f: Factory, long: bool):
    """Platform trolley (0.9 x 0.6 m) or long trolley (2.0 x 0.8 m), handle at -x."""
    b = MeshBuilder()
    L, W, h, r = (2.0, 0.8, 0.38, 0.1) if long else (0.9, 0.6, 0.22, 0.06)
    b.box((0, 0, h), (L, W, 0.04), "paint")
    b.box((0, 0, h - 0.04), (L - 0.1, W - 0.1, 0.04), "steel")
    _wheels(b, (-L / 2 + 0.12, L / 2 - 0.12), (-W / 2 + 0.08, W / 2 - 0.08), r)
    hx = -L / 2 + 0.02
    top = h + (0.75 if long else 0.8)
    for y in (-W / 2 + 0.03, W / 2 - 0.03):
        b.box((hx, y, (h + top) / 2), (0.03, 0.03, top - h), "steel")
    b.cylinder((hx, 0, top), 0.018, W, "dark", axis="y")
    if long:  # second deck and front frame of a long shelf trolley
        b.box((0, 0, h + 0.5), (L, W, 0.03), "paint")
        for x in (L / 2 - 0.02,):
            for y in (-W / 2 + 0.03, W / 2 - 0.03):
                b.box((x, y, h + 0.25), (0.03, 0.03, 0.5), "steel")
        for y in (-W / 2 + 0.03, W / 2 - 0.03):
            b.box((0, y, h + 0.25), (0.03, 0.03, 0.5), "steel")
    return f.mesh(b, "trolley_long" if long else "trolley"), (L, W, h + 0.02)


def lift_truck_mesh(f: Factory):
    """Counterbalanced fork-lift truck, forks towards +x, origin at the floor centre."""
    b = MeshBuilder()
    b.box((-0.35, 0, 0.55), (1.5, 1.05, 0.7), "paint")  # body
    b.box((-1.0, 0, 0.75), (0.35, 1.05, 0.9), "paint")  # counterweight
    b.box((-0.45, 0, 1.05), (0.45, 0.5, 0.12), "dark")  # seat
    b.box((-0.6, 0, 1.3), (0.08, 0.5, 0.45), "dark")  # seat back
    b.cylinder((0.05, 0, 1.25), 0.16, 0.03, "dark", rot=None)  # steering wheel
    for x in (-1.05, 0.35):  # overhead guard posts
        for y in (-0.47, 0.47):
            b.box((x, y, 1.5), (0.06, 0.06, 1.3), "dark")
    b.box((-0.35, 0, 2.17), (1.5, 1.0, 0.05), "dark")
    _wheels(b, (-0.85,), (-0.5, 0.5), 0.23, 0.2)
    _wheels(b, (0.3,), (-0.5, 0.5), 0.3, 0.22)
    for y in (-0.38, 0.38):  # mast
        b.box((0.5, y, 1.25), (0.1, 0.12, 2.4), "steel")
    b.box((0.5, 0, 2.4), (0.1, 0.85, 0.1), "steel")
    b.box((0.58, 0, 0.45), (0.05, 0.9, 0.5), "steel")  # fork carriage
    for y in (-0.3, 0.3):
        b.box((1.15, y, 0.07), (1.15, 0.12, 0.045), "steel")  # forks
        b.box((0.6, y, 0.4), (0.05, 0.12, 0.7), "steel")
    return f.mesh(b, "lift_truck")


def scooter_mesh(f: Factory):
    """Kick scooter, deck along x, handlebar at +x."""
    b = MeshBuilder()
    b.box((0, 0, 0.09), (0.55, 0.13, 0.03), "plastic")
    b.cylinder((-0.33, 0, 0.1), 0.1, 0.035, "dark", axis="y")
    b.cylinder((0.36, 0, 0.1), 0.1, 0.035, "dark", axis="y")
    b.segment((0.36, 0, 0.1), (0.3, 0, 0.98), 0.018, "steel")
    b.segment((0.27, 0, 0.09), (0.35, 0, 0.3), 0.02, "plastic")
    b.cylinder((0.3, 0, 0.98), 0.016, 0.46, "steel", axis="y")
    for y in (-0.21, 0.21):
        b.cylinder((0.3, y, 0.98), 0.02, 0.08, "dark", axis="y")
    return f.mesh(b, "scooter")


def office_chair_mesh(f: Factory):
    b = MeshBuilder()
    from mathutils import Matrix

    for i in range(5):
        a = 2 * math.pi * i / 5
        rot = Matrix.Rotation(a, 3, "Z")
        b.box((0.15 * math.cos(a), 0.15 * math.sin(a), 0.08), (0.3, 0.04, 0.03), "dark",
              rot=rot)
        b.sphere((0.29 * math.cos(a), 0.29 * math.sin(a), 0.03), 0.03, "dark")
    b.cylinder((0, 0, 0.27), 0.025, 0.38, "steel")
    b.box((0, 0, 0.48), (0.48, 0.48, 0.08), "cloth")
    b.box((-0.25, 0, 0.8), (0.06, 0.46, 0.55), "cloth")
    b.box((-0.2, 0, 0.55), (0.05, 0.06, 0.12), "dark")
    for y in (-0.23, 0.23):
        b.box((0, y, 0.64), (0.3, 0.05, 0.03), "dark")
        b.box((0.02, y, 0.58), (0.03, 0.03, 0.12), "dark")
    return f.mesh(b, "office_chair")


def laptop_mesh(f: Factory, lid_deg: float):
    b = MeshBuilder()
    from mathutils import Matrix

    b.box((0, 0, 0.01), (0.23, 0.33, 0.02), "plastic")
    rot = Matrix.Rotation(math.radians(90 - lid_deg), 3, "Y")
    base = Matrix.Translation((-0.115, 0, 0.02)) @ rot.to_4x4()
    b.box((0.0, 0, 0.11), (0.008, 0.33, 0.22), "plastic", base=base)
    b.box((0.006, 0, 0.11), (0.002, 0.3, 0.19), "screen", base=base)
    return f.mesh(b, "laptop")


def drill_mesh(f: Factory):
    b = MeshBuilder()
    b.cylinder((0.0, 0, 0.2), 0.032, 0.2, "plastic", axis="x")
    b.cylinder((0.13, 0, 0.2), 0.017, 0.06, "steel", axis="x")
    b.cylinder((0.2, 0, 0.2), 0.004, 0.08, "steel", axis="x")
    b.box((-0.03, 0, 0.11), (0.045, 0.04, 0.15), "dark", rot=None)
    b.box((-0.03, 0, 0.025), (0.1, 0.07, 0.05), "plastic")
    return f.mesh(b, "drill")


def hammer_mesh(f: Factory):
    """Hammer lying on its side."""
    b = MeshBuilder()
    b.box((0, 0, 0.015), (0.3, 0.03, 0.03), "wood")
    b.box((0.16, 0, 0.02), (0.035, 0.11, 0.035), "steel")
    return f.mesh(b, "hammer")


def door_meshes(f: Factory, width: float, height: float):
    """(frame, leaf, handle) meshes; the door faces -y (into the hall from a y = const wall)."""
    fr = MeshBuilder()
    t, d = 0.08, 0.12
    fr.box((-width / 2 - t / 2, 0, height / 2), (t, d, height + t), "steel")
    fr.box((width / 2 + t / 2, 0, height / 2), (t, d, height + t), "steel")
    fr.box((0, 0, height + t / 2), (width + 2 * t, d, t), "steel")
    leaf = MeshBuilder()
    leaf.box((0, 0, height / 2), (width, 0.05, height), "door")
    leaf.box((0, -0.026, height * 0.7), (width * 0.4, 0.004, height * 0.25), "screen")
    handle = MeshBuilder()
    handle.box((0, -0.01, 0), (0.05, 0.02, 0.15), "steel")
    handle.cylinder((0, -0.04, 0.03), 0.01, 0.06, "steel", axis="y")
    handle.cylinder((-0.06, -0.07, 0.03), 0.011, 0.14, "steel", axis="x")
    return (f.mesh(fr, "door_frame"), f.mesh(leaf, "door"), f.mesh(handle, "door_handle"))


def human_mesh(f: Factory, height: float, index: int):
    """Articulated figure of ``height`` m with random joint angles, origin at the feet."""
    from mathutils import Matrix, Vector

    rng = f.rng
    h = height
    b = MeshBuilder()
    vest = rng.random() < 0.5
    top = "vest" if vest else "cloth"

    def rad(lo, hi):
        return math.radians(rng.uniform(lo, hi))

    pose = rng.choice(["stand", "walk", "reach", "crouch"])
    lean = rad(-8, 15) + (rad(20, 45) if pose == "crouch" else 0.0)
    hip = Vector((0, 0, 0.53 * h))
    torso = Matrix.Rotation(lean, 3, "Y") @ Matrix.Rotation(rad(-25, 25), 3, "Z")
    up = torso @ Vector((0, 0, 1))
    neck = hip + up * 0.30 * h
    b.segment(hip, neck, 0.09 * h, top)
    head_c = neck + up * 0.085 * h
    b.segment(neck, neck + up * 0.03 * h, 0.025 * h, "skin")
    b.sphere(head_c, 0.06 * h, "skin")
    side = torso @ Vector((0, 1, 0))
    fwd = torso @ Vector((1, 0, 0))
    for s in (-1, 1):
        sh = neck - up * 0.03 * h + side * s * 0.125 * h
        if pose == "reach":
            flex, abd, elbow = rad(40, 110), rad(0, 30), rad(0, 60)
        elif pose == "walk":
            flex, abd, elbow = s * rad(10, 35), rad(5, 15), rad(10, 50)
        else:
            flex, abd, elbow = rad(-20, 40), rad(5, 35), rad(0, 110)
        arm = Matrix.Rotation(s * abd, 3, fwd) @ Matrix.Rotation(-flex, 3, side)
        upper = arm @ (-up)
        elbow_p = sh + upper * 0.17 * h
        fore = Matrix.Rotation(-elbow, 3, arm @ side) @ upper
        wrist = elbow_p + fore * 0.15 * h
        b.segment(sh, elbow_p, 0.028 * h, top)
        b.segment(elbow_p, wrist, 0.022 * h, "skin" if rng.random() < 0.5 else top)
        b.sphere(wrist + fore * 0.03 * h, 0.025 * h, "skin")
        hp = hip + side * s * 0.06 * h
        if pose == "walk":
            thigh_a, knee_a = s * rad(10, 30), rad(5, 40)
        elif pose == "crouch":
            thigh_a, knee_a = rad(50, 80), rad(70, 110)
        else:
            thigh_a, knee_a = rad(-5, 15), rad(0, 15)
        leg = Matrix.Rotation(-thigh_a, 3, Vector((0, 1, 0)))
        knee = hp + (leg @ Vector((0, 0, -1))) * 0.25 * h
        shin_dir = Matrix.Rotation(knee_a, 3, Vector((0, 1, 0))) @ (leg @ Vector((0, 0, -1)))
        ankle = knee + shin_dir * 0.25 * h
        b.segment(hp, knee, 0.045 * h, "cloth")
        b.segment(knee, ankle, 0.035 * h, "cloth")
        b.box(ankle + Vector((0.04 * h, 0, -0.02 * h)), (0.15 * h, 0.055 * h, 0.04 * h), "dark")
    b.ground()
    return f.mesh(b, f"human_{index:02d}")


def table_mesh(f: Factory, L: float, W: float, H: float):
    b = MeshBuilder()
    b.box((0, 0, H - 0.02), (L, W, 0.04), "table")
    for x in (-L / 2 + 0.05, L / 2 - 0.05):
        for y in (-W / 2 + 0.05, W / 2 - 0.05):
            b.box((x, y, (H - 0.04) / 2), (0.05, 0.05, H - 0.04), "steel")
    return f.mesh(b, "table")


# -- the layout ------------------------------------------------------------------------------

def _local_to_world(x, y, yaw, lx, ly):
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * lx - s * ly, y + s * lx + c * ly


class _Library:
    """Shared meshes of one layout (one data-block per variant)."""

    def __init__(self, f: Factory):
        rng = f.rng
        self.pallet = pallet_mesh(f)
        sizes = [(0.6, 0.4, 0.4), (0.4, 0.3, 0.3), (0.3, 0.2, 0.2), (0.8, 0.6, 0.5)]
        jitter = rng.uniform(0.85, 1.15, size=(len(sizes), 3))
        self.carton_sizes = [tuple(float(v) for v in np.array(s) * j)
                             for s, j in zip(sizes, jitter, strict=True)]
        self.cartons = [carton_mesh(f, s) for s in self.carton_sizes]
        self.trolley, self.trolley_size = trolley_mesh(f, long=False)
        self.trolley_long, self.trolley_long_size = trolley_mesh(f, long=True)
        self.lift_truck = lift_truck_mesh(f)
        self.scooter = scooter_mesh(f)
        self.chair = office_chair_mesh(f)
        self.laptops = [laptop_mesh(f, float(rng.uniform(95, 125))) for _ in range(2)]
        self.drill = drill_mesh(f)
        self.hammer = hammer_mesh(f)


def _carton_stack(f: Factory, lib: _Library, x, y, z, yaw, area, max_layers, max_h=None):
    """Fill ``area`` (lx, ly) at height ``z`` with a grid stack of one carton size."""
    k = int(f.rng.integers(len(lib.cartons)))
    sx, sy, sz = lib.carton_sizes[k]
    nx, ny = max(1, int(area[0] // (sx + 0.01))), max(1, int(area[1] // (sy + 0.01)))
    if sx > area[0] or sy > area[1]:
        return
    layers = int(f.rng.integers(1, max_layers + 1))
    if max_h is not None:
        layers = min(layers, int(max_h // sz))
    for layer in range(layers):
        for i in range(nx):
            for j in range(ny):
                if layer == layers - 1 and f.rng.random() < 0.3:
                    continue
                lx = (i - (nx - 1) / 2) * (sx + 0.01)
                ly = (j - (ny - 1) / 2) * (sy + 0.01)
                wx, wy = _local_to_world(x, y, yaw, lx, ly)
                f.add(lib.cartons[k], "carton", (wx, wy, z + layer * sz), yaw)


def _loaded_pallet(f: Factory, lib: _Library, x, y, z, yaw, load_p=0.6, max_h=1.2):
    f.add(lib.pallet, "europallet", (x, y, z), yaw)
    if f.rng.random() < load_p:
        _carton_stack(f, lib, x, y, z + EUR_PALLET[2], yaw, EUR_PALLET[:2], 4, max_h)


def _build_hall(f: Factory, X, Y, H):
    import bpy

    b = MeshBuilder()
    t = 0.25
    b.box((X / 2, Y / 2, -0.05), (X + 2 * t, Y + 2 * t, 0.1), "floor")
    b.box((X / 2, -t / 2, H / 2), (X + 2 * t, t, H), "wall")
    b.box((X / 2, Y + t / 2, H / 2), (X + 2 * t, t, H), "wall")
    b.box((-t / 2, Y / 2, H / 2), (t, Y, H), "wall")
    b.box((X + t / 2, Y / 2, H / 2), (t, Y, H), "wall")
    b.box((X / 2, 0.005, 0.075), (X, 0.01, 0.15), "dark")  # skirting
    nx, ny = int(math.ceil(X / 4)), int(math.ceil(Y / 4))
    for i in range(nx):
        for j in range(ny):
            if f.rng.random() < 0.15:  # skylight: the world lights the hall through it
                continue
            cx, cy = (i + 0.5) * X / nx, (j + 0.5) * Y / ny
            b.box((cx, cy, H + 0.1), (X / nx, Y / ny, 0.2), "ceiling")
    f.add(f.mesh(b, "hall"), None, (0, 0, 0), name="hall")
    spacing = float(f.rng.uniform(4.5, 6.5))
    energy = float(f.rng.uniform(150, 400)) * (H / 6.0) ** 2
    for i, x in enumerate(np.arange(spacing / 2, X, spacing)):
        for j, y in enumerate(np.arange(spacing / 2, Y, spacing)):
            light = bpy.data.lights.new(f"ceiling_light_{i:02d}_{j:02d}", "AREA")
            light.shape = "RECTANGLE"
            light.size, light.size_y = 1.6, 0.4
            light.energy = energy * float(f.rng.uniform(0.8, 1.2))
            light.use_temperature = True
            light.temperature = float(f.rng.uniform(3800, 6500))
            obj = bpy.data.objects.new(light.name, light)
            obj.location = (float(x), float(y), H - 0.05)
            f.collection.objects.link(obj)


def _build_racks(f: Factory, lib: _Library, X, y_start, Y):
    """Rack rows along x from ``y_start``; returns the aisle y intervals."""
    rng = f.rng
    depth = 1.1
    aisle = float(rng.uniform(2.8, 3.6))
    rows = []
    y = y_start
    while y + depth + 1.5 <= Y:
        rows.append(y + depth / 2)
        y += depth + aisle
    variants = []
    for _ in range(2):
        nlev = int(rng.integers(2, 4))
        step = float(rng.uniform(1.3, 1.6))
        levels = [0.0] + [step * (i + 1) for i in range(nlev)]
        height = levels[-1] + float(rng.uniform(0.3, 0.9))
        variants.append((levels, height, rack_mesh(f, 2, levels[1:], height)))
    L = 5.4
    cross = X / 2 + float(rng.uniform(-X / 6, X / 6))  # cross aisle
    for ry in rows:
        x = 1.5
        while x + L <= X - 1.5:
            if x < cross < x + L + 1.0:  # leave a cross aisle of about 2.5 m
                x = cross + 1.25
                continue
            levels, height, mesh = variants[int(rng.integers(2))]
            cx = x + L / 2
            f.add(mesh, "rack", (cx, ry, 0.0))
            f.footprints.append(Footprint(x - 0.1, ry - 0.65, x + L + 0.1, ry + 0.65))
            for bay in range(2):
                bx = cx - L / 2 + 2.7 * (bay + 0.5)
                for z in levels:
                    top = next((lv for lv in levels if lv > z + 0.1), height) - z - 0.2
                    u = rng.random()
                    if u < 0.55:
                        n = int(rng.integers(2, 4))
                        for p in range(n):
                            px = bx + (p - (n - 1) / 2) * (0.88 if n == 3 else 0.95)
                            _loaded_pallet(f, lib, px, ry, z + 0.001, math.pi / 2, 0.75,
                                           max_h=top - EUR_PALLET[2])
                    elif u < 0.75:
                        _carton_stack(f, lib, bx, ry, z + 0.001, 0.0, (2.4, 1.0), 3, top)
            x += L + 0.1
    return rows, aisle


def _build_doors(f: Factory, X, Y):
    rng = f.rng
    walls = [("front", None), ("left", None), ("right", None)]
    n = int(rng.integers(2, 5))
    meshes = {}
    for k in range(n):
        wall = walls[k % 3][0] if k < 3 else str(rng.choice(["front", "left", "right"]))
        width = float(rng.choice([0.9, 1.0, 1.2]))
        if width not in meshes:
            meshes[width] = door_meshes(f, width, 2.1)
        frame, leaf, handle = meshes[width]
        if wall == "front":
            x, y, yaw = float(rng.uniform(2, X - 2)), 0.06, math.pi
            fp = Footprint(x - width / 2 - 0.6, 0, x + width / 2 + 0.6, 1.2)
        elif wall == "left":
            x, y, yaw = 0.06, float(rng.uniform(2, Y - 2)), math.pi / 2
            fp = Footprint(0, y - width / 2 - 0.6, 1.2, y + width / 2 + 0.6)
        else:
            x, y, yaw = X - 0.06, float(rng.uniform(2, Y - 2)), -math.pi / 2
            fp = Footprint(X - 1.2, y - width / 2 - 0.6, X, y + width / 2 + 0.6)
        if any(fp.overlaps(o) for o in f.footprints):
            continue
        f.footprints.append(fp)
        f.add(frame, "door frame", (x, y, 0.0), yaw)
        f.add(leaf, "door", (x, y, 0.0), yaw)
        side = 1 if rng.random() < 0.5 else -1
        hx, hy = _local_to_world(x, y, yaw, side * (width / 2 - 0.08), -0.025)
        obj = f.add(handle, "door handle", (hx, hy, 1.05), yaw)
        if side < 0:  # mirrored so that the lever points towards the leaf's middle
            obj.scale = (-1.0, 1.0, 1.0)


def _build_shelves(f: Factory, lib: _Library, X, Y_front):
    """Shelving units along the side walls of the front zone."""
    rng = f.rng
    variants = []
    for _ in range(2):
        width, depth = float(rng.choice([1.0, 1.2, 1.8])), float(rng.uniform(0.4, 0.6))
        height = float(rng.uniform(1.8, 2.2))
        boards = list(np.linspace(0.15, height - 0.05, int(rng.integers(4, 6))))
        variants.append((width, depth, height, boards, shelf_mesh(f, width, depth, height, boards)))
    placed = 0
    for wall_x, yaw in ((0.0, math.pi / 2), (X, -math.pi / 2)):
        y = 1.5
        while y < Y_front - 1.5 and placed < 6:
            width, depth, height, boards, mesh = variants[int(rng.integers(2))]
            if rng.random() < 0.3:
                y += width
                continue
            cx = wall_x + (depth / 2 + 0.05 if wall_x == 0 else -depth / 2 - 0.05)
            cy = y + width / 2
            fp = Footprint(cx - depth / 2, cy - width / 2, cx + depth / 2, cy + width / 2)
            if any(fp.overlaps(o, 0.1) for o in f.footprints):
                y += 0.5
                continue
            f.footprints.append(fp)
            f.add(mesh, "shelf", (cx, cy, 0.0), yaw)
            placed += 1
            for z in boards[:-1] + ([boards[-1]] if rng.random() < 0.5 else []):
                _fill_board(f, lib, cx, cy, z, yaw, width, depth)
            y += width + 0.2
    return placed


def _place_tool(f: Factory, lib: _Library, kind: str, x, y, z, yaw):
    if kind == "laptop":
        f.add(lib.laptops[int(f.rng.integers(2))], "laptop", (x, y, z), yaw)
    elif kind == "drill":
        f.add(lib.drill, "drill", (x, y, z), yaw)
    else:
        f.add(lib.hammer, "hammer", (x, y, z), yaw)


def _fill_board(f: Factory, lib: _Library, cx, cy, z, yaw, width, depth):
    """Cartons and tools on one shelf board (local x along the board)."""
    rng = f.rng
    lx = -width / 2 + 0.05
    while lx < width / 2 - 0.2:
        u = rng.random()
        if u < 0.4:
            k = int(rng.integers(1, 3))
            sx, sy, sz = lib.carton_sizes[k]
            if sy <= depth and lx + sx < width / 2:
                wx, wy = _local_to_world(cx, cy, yaw, lx + sx / 2, 0.0)
                f.add(lib.cartons[k], "carton", (wx, wy, z + 0.001), yaw)
            lx += sx + 0.05
        elif u < 0.75:
            kind = str(rng.choice(["drill", "hammer", "laptop"], p=[0.4, 0.4, 0.2]))
            wx, wy = _local_to_world(cx, cy, yaw, lx + 0.15, 0.0)
            _place_tool(f, lib, kind, wx, wy, z + 0.001,
                        yaw + math.pi / 2 + float(rng.uniform(-0.5, 0.5)))
            lx += 0.35
        else:
            lx += 0.3


def _build_front_zone(f: Factory, lib: _Library, X, Y_front, rows, aisle):
    """Work area, office corner, pallets, trolleys, lift trucks, scooters; people everywhere."""
    rng = f.rng
    front = Footprint(1.0, 1.0, X - 1.0, Y_front - 0.5)
    aisles = [Footprint(1.5, ry + 0.65, X - 1.5, ry + 0.65 + aisle) for ry in rows[:-1]]
    if rows:
        aisles.append(Footprint(1.5, rows[-1] + 0.65, X - 1.5, rows[-1] + 0.65 + 1.2))
    tables = []
    for kind, (L, W, H) in (("desk", (1.4, 0.7, 0.75)), ("bench", (1.8, 0.8, 0.9))):
        for _ in range(int(rng.integers(1, 3))):
            spot = f.free_spot(front, (L, W + (0.9 if kind == "desk" else 0.2)), margin=0.6,
                               yaw=float(rng.choice([0.0, math.pi / 2, math.pi])))
            if spot is None:
                continue
            x, y, yaw = spot
            f.add(table_mesh(f, L, W, H), None, (x, y, 0.0), yaw, name=f"{kind}")
            tables.append((kind, x, y, yaw, L, W, H))
    for kind, x, y, yaw, L, W, H in tables:
        n = int(rng.integers(1, 4))
        for i in range(n):
            lx = (i - (n - 1) / 2) * L / max(n, 1)
            wx, wy = _local_to_world(x, y, yaw, lx, float(rng.uniform(-0.1, 0.1)))
            if kind == "desk":
                tool = "laptop" if i == 0 or rng.random() < 0.5 else "hammer"
            else:
                tool = str(rng.choice(["drill", "hammer", "laptop"], p=[0.45, 0.45, 0.1]))
            # laptops on desks open towards the chair side (the desk's local -y)
            turn = -math.pi / 2 if kind == "desk" else 0.0
            _place_tool(f, lib, tool, wx, wy, H + 0.001, yaw + turn + float(rng.uniform(-0.6, 0.6)))
        if kind == "desk":
            for i in range(int(rng.integers(1, 3))):
                lx = (i - 0.5) * 0.7
                wx, wy = _local_to_world(x, y, yaw, lx, -W / 2 - 0.35)
                f.add(lib.chair, "office chair", (wx, wy, 0.0),
                      yaw + math.pi / 2 + float(rng.uniform(-0.8, 0.8)))
    # office chairs standing free, at least one per layout
    for _ in range(int(rng.integers(0 if f.counts.get("office chair") else 1, 3))):
        spot = f.free_spot(front, (0.65, 0.65))
        if spot:
            f.add(lib.chair, "office chair", (spot[0], spot[1], 0.0), spot[2])
    zones = [front] + aisles

    def zone():
        return zones[0] if rng.random() < 0.6 or len(zones) == 1 else \
            zones[int(rng.integers(1, len(zones)))]

    # pallets, single or stacked, with and without cartons
    for _ in range(int(rng.integers(3, 9))):
        spot = f.free_spot(front, EUR_PALLET[:2])
        if spot is None:
            continue
        x, y, yaw = spot
        if rng.random() < 0.35:
            for level in range(int(rng.integers(2, 6))):
                f.add(lib.pallet, "europallet", (x, y, level * EUR_PALLET[2]), yaw)
        else:
            _loaded_pallet(f, lib, x, y, 0.0, yaw, 0.7, max_h=1.4)
    for long in (False, True):
        mesh = lib.trolley_long if long else lib.trolley
        L, W, h = lib.trolley_long_size if long else lib.trolley_size
        for _ in range(int(rng.integers(1, 4))):
            spot = f.free_spot(zone(), (L + 0.1, W))
            if spot is None:
                continue
            x, y, yaw = spot
            f.add(mesh, "trolley long" if long else "trolley", (x, y, 0.0), yaw)
            if rng.random() < 0.5:
                _carton_stack(f, lib, x, y, h, yaw, (L - 0.15, W - 0.05), 2,
                              0.45 if long else None)
    for _ in range(int(rng.integers(1, 3))):
        spot = f.free_spot(zone(), (2.9, 1.2))
        if spot is None:
            continue
        x, y, yaw = spot
        f.add(lib.lift_truck, "lift truck", (x, y, 0.0), yaw)
        if rng.random() < 0.5:
            px, py = _local_to_world(x, y, yaw, 1.2, 0.0)
            _loaded_pallet(f, lib, px, py, 0.095, yaw + math.pi / 2, 0.8, max_h=1.0)
    for _ in range(int(rng.integers(1, 4))):
        spot = f.free_spot(zone(), (0.9, 0.5))
        if spot:
            f.add(lib.scooter, "scooter", (spot[0], spot[1], 0.0), spot[2])
    for i in range(int(rng.integers(2, 7))):
        spot = f.free_spot(zone(), (0.6, 0.6), margin=0.4)
        if spot:
            f.add(human_mesh(f, float(rng.uniform(1.5, 1.95)), i), "human",
                  (spot[0], spot[1], 0.0), spot[2])


def _ensure_all(f: Factory, lib: _Library, X, Y):
    """Place one more of any class the layout still lacks, wherever there is room."""
    anywhere = Footprint(1.0, 1.0, X - 1.0, Y - 1.0)
    need = {
        "trolley": lambda x, y, a: f.add(lib.trolley, "trolley", (x, y, 0.0), a),
        "trolley long": lambda x, y, a: f.add(lib.trolley_long, "trolley long", (x, y, 0.0), a),
        "lift truck": lambda x, y, a: f.add(lib.lift_truck, "lift truck", (x, y, 0.0), a),
        "scooter": lambda x, y, a: f.add(lib.scooter, "scooter", (x, y, 0.0), a),
        "office chair": lambda x, y, a: f.add(lib.chair, "office chair", (x, y, 0.0), a),
        "human": lambda x, y, a: f.add(human_mesh(f, 1.75, 99), "human", (x, y, 0.0), a),
        "europallet": lambda x, y, a: _loaded_pallet(f, lib, x, y, 0.0, a, 1.0),
        "carton": lambda x, y, a: _loaded_pallet(f, lib, x, y, 0.0, a, 1.0),
        "laptop": lambda x, y, a: _place_tool(f, lib, "laptop", x, y, 0.0, a),
        "drill": lambda x, y, a: _place_tool(f, lib, "drill", x, y, 0.0, a),
        "hammer": lambda x, y, a: _place_tool(f, lib, "hammer", x, y, 0.0, a),
    }

    def shelf(x, y, a):
        f.add(shelf_mesh(f, 1.2, 0.5, 2.0, [0.15, 0.8, 1.4, 1.95]), "shelf", (x, y, 0.0), a)

    need["shelf"] = shelf
    size = {"lift truck": (2.9, 1.2), "trolley long": (2.1, 0.8), "shelf": (1.2, 0.5)}
    for cls, place in need.items():
        if not f.counts.get(cls):
            spot = f.free_spot(anywhere, size.get(cls, (1.2, 1.0)), tries=200, margin=0.1)
            if spot is not None:
                place(*spot)


def _camera_mesh(f: Factory, X, Y, group: str):
    """Vertices every 1 m over the floor at 0.3-1.5 m; weight 1 where free, 0 elsewhere."""
    import bpy

    xs = np.arange(1.0, X - 0.9, 1.0)
    ys = np.arange(1.0, Y - 0.9, 1.0)
    verts, weights = [], []
    for x in xs:
        for y in ys:
            verts.append((float(x), float(y), float(f.rng.uniform(0.3, 1.5))))
            free = not any(fp.contains(x, y, 0.45) for fp in f.footprints)
            weights.append(1.0 if free else 0.0)
    mesh = bpy.data.meshes.new("camera_positions")
    mesh.from_pydata(verts, [], [])
    obj = bpy.data.objects.new("camera_positions", mesh)
    f.collection.objects.link(obj)
    vg = obj.vertex_groups.new(name=group)
    for i, w in enumerate(weights):
        vg.add([i], w, "REPLACE")
    obj.hide_render = True
    return obj


def build_factory(rng: np.random.Generator, camera_group: str = "camera"):
    """Build a new factory hall into the current (empty) Blender file.

    Returns (scene, camera mesh object, info dict with the hall size in metres and the
    object count per class).
    """
    import bpy

    scene = bpy.context.scene
    scene.name = "factory"
    f = Factory(rng, scene, scene.collection)
    f.make_materials()
    X = float(rng.uniform(22, 34))
    Y = float(rng.uniform(18, 26))
    H = float(rng.uniform(5.5, 8.0))
    _build_hall(f, X, Y, H)
    lib = _Library(f)
    y_front = float(rng.uniform(7.0, 9.0))
    _build_doors(f, X, Y)
    rows, aisle = _build_racks(f, lib, X, y_front, Y)
    _build_shelves(f, lib, X, y_front)
    _build_front_zone(f, lib, X, y_front, rows, aisle)
    _ensure_all(f, lib, X, Y)
    cam = _camera_mesh(f, X, Y, camera_group)
    info = {"hall_m": [round(X, 3), round(Y, 3), round(H, 3)],
            "objects_per_class": dict(sorted(f.counts.items()))}
    return scene, cam, info
