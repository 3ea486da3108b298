"""Materials and the per-class object recipes of the built-in factory hall.

A bpy module (it imports bpy at its top): import it only where Blender work starts.
Every recipe builds one mesh data-block in its own local frame: metres, z up, origin at the
centre of the object's floor footprint (z = 0 is the floor) unless its docstring says
otherwise; angles are in degrees where a name ends in ``_deg``, else radians. The layout
(:mod:`riskmap.render.layout`) places the meshes; repeated objects share one data-block.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, field

import bpy
import numpy as np
from mathutils import Matrix, Vector  # importable once bpy is

from riskmap.render.mesh import MeshBuilder

# Material kinds: (hue, saturation, value, roughness, metallic) ranges, each in 0..1; hue wraps.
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
class Assets:
    """The materials of one layout and the material kinds of every mesh built from them.

    ``rng`` is the layout's generator, shared with the layout: materials, recipes with random
    shapes (humans) and the per-object material variants all draw from it in build order.
    """

    rng: np.random.Generator
    materials: dict[str, list[bpy.types.Material]] = field(default_factory=dict)
    mesh_kinds: dict[str, list[str]] = field(default_factory=dict)

    def make_materials(self) -> None:
        """``VARIANTS_PER_KIND`` Principled BSDF materials per kind of ``MATERIAL_KINDS``."""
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

    def mesh(self, builder: MeshBuilder, name: str) -> bpy.types.Mesh:
        """Finish ``builder`` into mesh ``name`` with one slot per material kind (variant 0)."""
        mesh, kinds = builder.finish(name)
        for k in kinds:
            mesh.materials.append(self.materials[k][0])
        self.mesh_kinds[mesh.name] = kinds
        return mesh

    def link_variants(self, obj) -> None:
        """Give each material slot of ``obj`` a random variant of its kind, linked to the object.

        Object-linked slots let objects that share one mesh data-block differ in colour.
        """
        for slot, kind in zip(obj.material_slots, self.mesh_kinds[obj.data.name], strict=True):
            slot.link = "OBJECT"
            slot.material = self.materials[kind][int(self.rng.integers(VARIANTS_PER_KIND))]


# -- meshes of the object classes --------------------------------------------------------------

def pallet_mesh(assets: Assets):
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
    return assets.mesh(b, "europallet")


def carton_mesh(assets: Assets, size):
    """Carton of ``size`` (x, y, z) m with a tape strip along x on its lid."""
    b = MeshBuilder()
    sx, sy, sz = size
    b.box((0, 0, sz / 2), size, "cardboard")
    b.box((0, 0, sz + 0.001), (sx * 1.001, 0.05, 0.003), "tape")
    return assets.mesh(b, "carton")


def rack_mesh(assets: Assets, bays: int, levels: list[float], height: float):
    """Pallet racking, ``bays`` x 2.7 m along x, 1.1 m deep, origin at floor centre.

    ``levels``: heights (m) of the beam tops above the floor; ``height``: the uprights (m).
    """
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
    return assets.mesh(b, "rack")


def shelf_mesh(assets: Assets, width: float, depth: float, height: float, boards: list[float]):
    """Light shelving unit, ``width`` x ``depth`` x ``height`` m, width along x, origin at
    floor centre; ``boards``: heights (m) of the board tops."""
    b = MeshBuilder()
    for x in (-width / 2 + 0.02, width / 2 - 0.02):
        for y in (-depth / 2 + 0.02, depth / 2 - 0.02):
            b.box((x, y, height / 2), (0.035, 0.035, height), "steel")
    for z in boards:
        b.box((0, 0, z - 0.01), (width, depth, 0.02), "wood" if width > 1.5 else "steel")
    b.box((0, depth / 2 - 0.01, height / 2), (width - 0.05, 0.01, 0.02), "steel")
    return assets.mesh(b, "shelf")


def _wheels(b: MeshBuilder, xs, ys, r, width=0.04):
    """Wheels of radius ``r`` m at every (x, y) of ``xs`` x ``ys``, axles along y."""
    for x in xs:
        for y in ys:
            b.cylinder((x, y, r), r, width, "dark", axis="y", segments=12)


def trolley_mesh(assets: Assets, long: bool):
    """Platform trolley (0.9 x 0.6 m) or long trolley (2.0 x 0.8 m), handle at -x.

    Returns (mesh, (length, width, deck top height) in m).
    """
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
    return assets.mesh(b, "trolley_long" if long else "trolley"), (L, W, h + 0.02)


def lift_truck_mesh(assets: Assets):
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
    return assets.mesh(b, "lift_truck")


def scooter_mesh(assets: Assets):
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
    return assets.mesh(b, "scooter")


def office_chair_mesh(assets: Assets):
    """Swivel office chair on a five-star base, backrest at -x, origin at the floor centre."""
    b = MeshBuilder()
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
    return assets.mesh(b, "office_chair")


def laptop_mesh(assets: Assets, lid_deg: float):
    """Open laptop, hinge at -x, lid opened ``lid_deg`` degrees from closed, screen facing +x."""
    b = MeshBuilder()
    b.box((0, 0, 0.01), (0.23, 0.33, 0.02), "plastic")
    rot = Matrix.Rotation(math.radians(90 - lid_deg), 3, "Y")
    base = Matrix.Translation((-0.115, 0, 0.02)) @ rot.to_4x4()
    b.box((0.0, 0, 0.11), (0.008, 0.33, 0.22), "plastic", base=base)
    b.box((0.006, 0, 0.11), (0.002, 0.3, 0.19), "screen", base=base)
    return assets.mesh(b, "laptop")


def drill_mesh(assets: Assets):
    """Cordless drill standing on its battery, chuck towards +x."""
    b = MeshBuilder()
    b.cylinder((0.0, 0, 0.2), 0.032, 0.2, "plastic", axis="x")
    b.cylinder((0.13, 0, 0.2), 0.017, 0.06, "steel", axis="x")
    b.cylinder((0.2, 0, 0.2), 0.004, 0.08, "steel", axis="x")
    b.box((-0.03, 0, 0.11), (0.045, 0.04, 0.15), "dark", rot=None)
    b.box((-0.03, 0, 0.025), (0.1, 0.07, 0.05), "plastic")
    return assets.mesh(b, "drill")


def hammer_mesh(assets: Assets):
    """Hammer lying on its side."""
    b = MeshBuilder()
    b.box((0, 0, 0.015), (0.3, 0.03, 0.03), "wood")
    b.box((0.16, 0, 0.02), (0.035, 0.11, 0.035), "steel")
    return assets.mesh(b, "hammer")


def door_meshes(assets: Assets, width: float, height: float):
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
    return (assets.mesh(fr, "door_frame"), assets.mesh(leaf, "door"),
            assets.mesh(handle, "door_handle"))


def human_mesh(assets: Assets, height: float, index: int, pose: str | None = None):
    """Articulated figure of ``height`` m with random joint angles, origin at the feet;
    ``pose`` ("stand", "walk", "reach" or "crouch") fixes the drawn pose."""
    rng = assets.rng
    h = height
    b = MeshBuilder()
    vest = rng.random() < 0.5
    top = "vest" if vest else "cloth"

    def rad(lo, hi):
        return math.radians(rng.uniform(lo, hi))

    drawn = rng.choice(["stand", "walk", "reach", "crouch"])  # drawn always: same stream
    pose = drawn if pose is None else pose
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
    return assets.mesh(b, f"human_{index:02d}")


def table_mesh(assets: Assets, L: float, W: float, H: float):
    """Four-legged table, top ``L`` (along x) x ``W`` m at height ``H`` m (background)."""
    b = MeshBuilder()
    b.box((0, 0, H - 0.02), (L, W, 0.04), "table")
    for x in (-L / 2 + 0.05, L / 2 - 0.05):
        for y in (-W / 2 + 0.05, W / 2 - 0.05):
            b.box((x, y, (H - 0.04) / 2), (0.05, 0.05, H - 0.04), "steel")
    return assets.mesh(b, "table")



class AssetLibrary:
    """The shared meshes of one layout: one data-block per variant (carton size, laptop lid).

    Sizes are metres: ``carton_sizes[k]`` (x, y, z) of ``cartons[k]``, ``trolley_size`` and
    ``trolley_long_size`` (length, width, deck height).
    """

    def __init__(self, assets: Assets):
        rng = assets.rng
        self.pallet = pallet_mesh(assets)
        sizes = [(0.6, 0.4, 0.4), (0.4, 0.3, 0.3), (0.3, 0.2, 0.2), (0.8, 0.6, 0.5)]
        jitter = rng.uniform(0.85, 1.15, size=(len(sizes), 3))
        self.carton_sizes = [tuple(float(v) for v in np.array(s) * j)
                             for s, j in zip(sizes, jitter, strict=True)]
        self.cartons = [carton_mesh(assets, s) for s in self.carton_sizes]
        self.trolley, self.trolley_size = trolley_mesh(assets, long=False)
        self.trolley_long, self.trolley_long_size = trolley_mesh(assets, long=True)
        self.lift_truck = lift_truck_mesh(assets)
        self.scooter = scooter_mesh(assets)
        self.chair = office_chair_mesh(assets)
        self.laptops = [laptop_mesh(assets, float(rng.uniform(95, 125))) for _ in range(2)]
        self.drill = drill_mesh(assets)
        self.hammer = hammer_mesh(assets)
