"""The built-in procedural factory hall: places walls, lights and the objects of every class.

A bpy module (it imports bpy at its top): import it only where Blender work starts.
Units are metres and radians, Blender world frame (z up, floor at z = 0, the hall's inner
corner at the origin, x along the rack rows, yaw about +z). Every annotated object is one
Blender object with the custom property ``category`` (its individual class of Table 1);
repeated objects share one mesh data-block (:mod:`riskmap.render.assets`) and vary by
object-linked materials. Hall, tables and lights are background. The camera mesh
(:func:`riskmap.render.cameras.camera_position_mesh`) has one vertex per 1 m floor cell at a
random robot height of 0.3 to 1.5 m, weight 1 in free floor space (aisles, open areas) and 0
inside or next to objects.

Everything draws from one random generator in a fixed order, so a seed gives the same hall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import bpy
import numpy as np
from mathutils import Euler  # importable once bpy is

from riskmap.render.assets import (
    EUR_PALLET,
    AssetLibrary,
    Assets,
    door_meshes,
    human_mesh,
    rack_mesh,
    shelf_mesh,
    table_mesh,
)
from riskmap.render.cameras import camera_position_mesh
from riskmap.render.mesh import MeshBuilder
from riskmap.render.scenarios import (
    AISLE_M,
    RACK_FOOTPRINT_M,
    DriveFloor,
    DriveRequest,
    rack_rows,
    rack_spans,
)
from riskmap.render.settings import PEOPLE, RenderError


@dataclass
class Footprint:
    """An axis-aligned floor rectangle (world x, y in metres) that an object takes up.

    Later objects keep out of it, and camera positions keep a clearance from it.
    """

    x0: float
    y0: float
    x1: float
    y1: float

    def overlaps(self, o: Footprint, margin: float = 0.0) -> bool:
        """Whether ``o`` comes closer than ``margin`` m along x and along y."""
        return not (self.x1 + margin <= o.x0 or o.x1 + margin <= self.x0
                    or self.y1 + margin <= o.y0 or o.y1 + margin <= self.y0)

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """Whether (x, y) lies in the rectangle grown by ``margin`` m on every side."""
        return (self.x0 - margin <= x <= self.x1 + margin
                and self.y0 - margin <= y <= self.y1 + margin)


def _footprint(x, y, sx, sy, yaw) -> Footprint:
    """Axis-aligned bounds of an ``sx`` x ``sy`` m rectangle at (x, y) turned by ``yaw``."""
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    hx, hy = (sx * c + sy * s) / 2, (sx * s + sy * c) / 2
    return Footprint(x - hx, y - hy, x + hx, y + hy)


def _local_to_world(x, y, yaw, lx, ly):
    """World (x, y) of the point (lx, ly) of a frame at (x, y) turned by ``yaw`` (m, rad)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * lx - s * ly, y + s * lx + c * ly


@dataclass
class HallLayout:
    """State while one hall layout is generated: the objects placed so far, their floor
    footprints and the object count per class.

    ``rng`` is the layout's generator, the same one ``assets`` draws from.
    """

    rng: np.random.Generator
    collection: bpy.types.Collection
    assets: Assets
    counters: dict[str, int] = field(default_factory=dict)  # object name -> next number
    footprints: list[Footprint] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)  # category -> objects placed
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)  # hall x, y, height (m)

    def add(self, mesh, category: str | None, loc, yaw: float = 0.0, name: str | None = None,
            rot=None) -> bpy.types.Object:
        """Link a new object using (shared) ``mesh`` at ``loc`` (m), turned by ``yaw`` (rad)
        about +z or by the Euler angles ``rot``; per-object random material variants.

        ``category`` None makes it background. Its name is ``<name or category>_NNN``.
        """
        base = name or (category or "background").replace(" ", "_")
        n = self.counters.get(base, 0)
        self.counters[base] = n + 1
        obj = bpy.data.objects.new(f"{base}_{n:03d}", mesh)
        self.collection.objects.link(obj)
        obj.location = loc
        obj.rotation_euler = Euler(rot if rot is not None else (0.0, 0.0, yaw))
        self.assets.link_variants(obj)
        if category is not None:
            obj["category"] = category
            self.counts[category] = self.counts.get(category, 0) + 1
        return obj

    def free_spot(self, region: Footprint, size, tries=40, margin=0.3, yaw=None):
        """Random (x, y, yaw) in ``region`` for an object of floor ``size`` (sx, sy) m whose
        footprint keeps ``margin`` m from every earlier one (and is then reserved), or None.

        ``yaw`` (rad) fixes the turn; None draws it.
        """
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


# -- placing objects ------------------------------------------------------------------------

def _carton_stack(hall: HallLayout, lib: AssetLibrary, x, y, z, yaw, area, max_layers, max_h=None):
    """Fill ``area`` (lx, ly) m at height ``z`` m with a grid stack of one carton size.

    The area is centred at (x, y) and turned by ``yaw``; at most ``max_layers`` layers and
    ``max_h`` m high; the top layer has gaps.
    """
    k = int(hall.rng.integers(len(lib.cartons)))
    sx, sy, sz = lib.carton_sizes[k]
    nx, ny = max(1, int(area[0] // (sx + 0.01))), max(1, int(area[1] // (sy + 0.01)))
    if sx > area[0] or sy > area[1]:
        return
    layers = int(hall.rng.integers(1, max_layers + 1))
    if max_h is not None:
        layers = min(layers, int(max_h // sz))
    for layer in range(layers):
        for i in range(nx):
            for j in range(ny):
                if layer == layers - 1 and hall.rng.random() < 0.3:
                    continue
                lx = (i - (nx - 1) / 2) * (sx + 0.01)
                ly = (j - (ny - 1) / 2) * (sy + 0.01)
                wx, wy = _local_to_world(x, y, yaw, lx, ly)
                hall.add(lib.cartons[k], "carton", (wx, wy, z + layer * sz), yaw)


def _loaded_pallet(hall: HallLayout, lib: AssetLibrary, x, y, z, yaw, load_p=0.6, max_h=1.2):
    """A pallet at (x, y, z) m, with probability ``load_p`` a carton stack up to ``max_h`` m."""
    hall.add(lib.pallet, "europallet", (x, y, z), yaw)
    if hall.rng.random() < load_p:
        _carton_stack(hall, lib, x, y, z + EUR_PALLET[2], yaw, EUR_PALLET[:2], 4, max_h)


def build_hall(hall: HallLayout, X, Y, H):
    """Floor, walls and ceiling of an ``X`` x ``Y`` x ``H`` m hall, and its ceiling lights."""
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
            if hall.rng.random() < 0.15:  # skylight: the world lights the hall through it
                continue
            cx, cy = (i + 0.5) * X / nx, (j + 0.5) * Y / ny
            b.box((cx, cy, H + 0.1), (X / nx, Y / ny, 0.2), "ceiling")
    hall.add(hall.assets.mesh(b, "hall"), None, (0, 0, 0), name="hall")
    spacing = float(hall.rng.uniform(4.5, 6.5))
    energy = float(hall.rng.uniform(150, 400)) * (H / 6.0) ** 2
    for i, x in enumerate(np.arange(spacing / 2, X, spacing)):
        for j, y in enumerate(np.arange(spacing / 2, Y, spacing)):
            light = bpy.data.lights.new(f"ceiling_light_{i:02d}_{j:02d}", "AREA")
            light.shape = "RECTANGLE"
            light.size, light.size_y = 1.6, 0.4
            light.energy = energy * float(hall.rng.uniform(0.8, 1.2))
            light.use_temperature = True
            light.temperature = float(hall.rng.uniform(3800, 6500))
            obj = bpy.data.objects.new(light.name, light)
            obj.location = (float(x), float(y), H - 0.05)
            hall.collection.objects.link(obj)


def _build_racks(hall: HallLayout, lib: AssetLibrary, X, y_start, Y, aisle_m=AISLE_M,
                 cross_at=None):
    """Rack rows along x from ``y_start`` m, loaded with pallets and cartons; ``aisle_m``:
    the range (m) the aisle between the racks' frames is drawn from, ``cross_at``: the
    range of the cross aisle's offset from the hall's middle as fractions of ``X`` (None:
    -1/6..1/6).

    Returns (the rows' centre y in m, the aisle width in m, the cross aisle's x in m, the
    racks' (x0, x1) in m, the same in every row).
    """
    rng = hall.rng
    aisle = float(rng.uniform(*aisle_m))
    rows = rack_rows(y_start, Y, aisle)
    variants = []
    for _ in range(2):
        nlev = int(rng.integers(2, 4))
        step = float(rng.uniform(1.3, 1.6))
        levels = [0.0] + [step * (i + 1) for i in range(nlev)]
        height = levels[-1] + float(rng.uniform(0.3, 0.9))
        variants.append((levels, height, rack_mesh(hall.assets, 2, levels[1:], height)))
    L = 5.4
    lo, hi = (-X / 6, X / 6) if cross_at is None else (X * cross_at[0], X * cross_at[1])
    cross = X / 2 + float(rng.uniform(lo, hi))  # cross aisle
    spans = rack_spans(X, cross)  # leaves a cross aisle of about 2.5 m or more
    for ry in rows:
        for x, _ in spans:
            levels, height, mesh = variants[int(rng.integers(2))]
            cx = x + L / 2
            hall.add(mesh, "rack", (cx, ry, 0.0))
            hall.footprints.append(Footprint(x - 0.1, ry - 0.65, x + L + 0.1, ry + 0.65))
            for bay in range(2):
                bx = cx - L / 2 + 2.7 * (bay + 0.5)
                for z in levels:
                    top = next((lv for lv in levels if lv > z + 0.1), height) - z - 0.2
                    u = rng.random()
                    if u < 0.55:
                        n = int(rng.integers(2, 4))
                        for p in range(n):
                            px = bx + (p - (n - 1) / 2) * (0.88 if n == 3 else 0.95)
                            _loaded_pallet(hall, lib, px, ry, z + 0.001, math.pi / 2, 0.75,
                                           max_h=top - EUR_PALLET[2])
                    elif u < 0.75:
                        _carton_stack(hall, lib, bx, ry, z + 0.001, 0.0, (2.4, 1.0), 3, top)
    return rows, aisle, cross, spans


def _build_doors(hall: HallLayout, X, Y):
    """Up to 4 doors (frame, leaf, handle) in the front and side walls, 1.2 m kept clear in
    front of each."""
    rng = hall.rng
    walls = [("front", None), ("left", None), ("right", None)]
    n = int(rng.integers(2, 5))
    meshes = {}
    for k in range(n):
        wall = walls[k % 3][0] if k < 3 else str(rng.choice(["front", "left", "right"]))
        width = float(rng.choice([0.9, 1.0, 1.2]))
        if width not in meshes:
            meshes[width] = door_meshes(hall.assets, width, 2.1)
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
        if any(fp.overlaps(o) for o in hall.footprints):
            continue
        hall.footprints.append(fp)
        hall.add(frame, "door frame", (x, y, 0.0), yaw)
        hall.add(leaf, "door", (x, y, 0.0), yaw)
        side = 1 if rng.random() < 0.5 else -1
        hx, hy = _local_to_world(x, y, yaw, side * (width / 2 - 0.08), -0.025)
        obj = hall.add(handle, "door handle", (hx, hy, 1.05), yaw)
        if side < 0:  # mirrored so that the lever points towards the leaf's middle
            obj.scale = (-1.0, 1.0, 1.0)


def _build_shelves(hall: HallLayout, lib: AssetLibrary, X, Y_front):
    """Shelving units along the side walls of the front zone."""
    rng = hall.rng
    variants = []
    for _ in range(2):
        width, depth = float(rng.choice([1.0, 1.2, 1.8])), float(rng.uniform(0.4, 0.6))
        height = float(rng.uniform(1.8, 2.2))
        boards = list(np.linspace(0.15, height - 0.05, int(rng.integers(4, 6))))
        mesh = shelf_mesh(hall.assets, width, depth, height, boards)
        variants.append((width, depth, height, boards, mesh))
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
            if any(fp.overlaps(o, 0.1) for o in hall.footprints):
                y += 0.5
                continue
            hall.footprints.append(fp)
            hall.add(mesh, "shelf", (cx, cy, 0.0), yaw)
            placed += 1
            for z in boards[:-1] + ([boards[-1]] if rng.random() < 0.5 else []):
                _fill_board(hall, lib, cx, cy, z, yaw, width, depth)
            y += width + 0.2
    return placed


def _place_tool(hall: HallLayout, lib: AssetLibrary, kind: str, x, y, z, yaw):
    """A laptop, drill or hammer (``kind``) at (x, y, z) m turned by ``yaw``."""
    if kind == "laptop":
        hall.add(lib.laptops[int(hall.rng.integers(2))], "laptop", (x, y, z), yaw)
    elif kind == "drill":
        hall.add(lib.drill, "drill", (x, y, z), yaw)
    else:
        hall.add(lib.hammer, "hammer", (x, y, z), yaw)


def _fill_board(hall: HallLayout, lib: AssetLibrary, cx, cy, z, yaw, width, depth):
    """Cartons and tools on one shelf board (local x along the board)."""
    rng = hall.rng
    lx = -width / 2 + 0.05
    while lx < width / 2 - 0.2:
        u = rng.random()
        if u < 0.4:
            k = int(rng.integers(1, 3))
            sx, sy, sz = lib.carton_sizes[k]
            if sy <= depth and lx + sx < width / 2:
                wx, wy = _local_to_world(cx, cy, yaw, lx + sx / 2, 0.0)
                hall.add(lib.cartons[k], "carton", (wx, wy, z + 0.001), yaw)
            lx += sx + 0.05
        elif u < 0.75:
            kind = str(rng.choice(["drill", "hammer", "laptop"], p=[0.4, 0.4, 0.2]))
            wx, wy = _local_to_world(cx, cy, yaw, lx + 0.15, 0.0)
            _place_tool(hall, lib, kind, wx, wy, z + 0.001,
                        yaw + math.pi / 2 + float(rng.uniform(-0.5, 0.5)))
            lx += 0.35
        else:
            lx += 0.3


def _build_front_zone(hall: HallLayout, lib: AssetLibrary, X, Y_front, rows, aisle,
                      people: tuple[int, int] = PEOPLE):
    """Work area, office corner, pallets, trolleys, lift trucks, scooters; people everywhere
    (``people``: MIN, MAX of a uniform count, where free floor remains)."""
    rng = hall.rng
    front = Footprint(1.0, 1.0, X - 1.0, Y_front - 0.5)
    aisles = [Footprint(1.5, ry + 0.65, X - 1.5, ry + 0.65 + aisle) for ry in rows[:-1]]
    if rows:
        aisles.append(Footprint(1.5, rows[-1] + 0.65, X - 1.5, rows[-1] + 0.65 + 1.2))
    tables = []
    for kind, (L, W, H) in (("desk", (1.4, 0.7, 0.75)), ("bench", (1.8, 0.8, 0.9))):
        for _ in range(int(rng.integers(1, 3))):
            spot = hall.free_spot(front, (L, W + (0.9 if kind == "desk" else 0.2)),
                                  margin=0.6, yaw=float(rng.choice([0.0, math.pi / 2, math.pi])))
            if spot is None:
                continue
            x, y, yaw = spot
            hall.add(table_mesh(hall.assets, L, W, H), None, (x, y, 0.0), yaw, name=f"{kind}")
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
            _place_tool(hall, lib, tool, wx, wy, H + 0.001,
                        yaw + turn + float(rng.uniform(-0.6, 0.6)))
        if kind == "desk":
            for i in range(int(rng.integers(1, 3))):
                lx = (i - 0.5) * 0.7
                wx, wy = _local_to_world(x, y, yaw, lx, -W / 2 - 0.35)
                hall.add(lib.chair, "office chair", (wx, wy, 0.0),
                         yaw + math.pi / 2 + float(rng.uniform(-0.8, 0.8)))
    # office chairs standing free, at least one per layout
    for _ in range(int(rng.integers(0 if hall.counts.get("office chair") else 1, 3))):
        spot = hall.free_spot(front, (0.65, 0.65))
        if spot:
            hall.add(lib.chair, "office chair", (spot[0], spot[1], 0.0), spot[2])
    zones = [front] + aisles

    def zone():
        return zones[0] if rng.random() < 0.6 or len(zones) == 1 else \
            zones[int(rng.integers(1, len(zones)))]

    # pallets, single or stacked, with and without cartons
    for _ in range(int(rng.integers(3, 9))):
        spot = hall.free_spot(front, EUR_PALLET[:2])
        if spot is None:
            continue
        x, y, yaw = spot
        if rng.random() < 0.35:
            for level in range(int(rng.integers(2, 6))):
                hall.add(lib.pallet, "europallet", (x, y, level * EUR_PALLET[2]), yaw)
        else:
            _loaded_pallet(hall, lib, x, y, 0.0, yaw, 0.7, max_h=1.4)
    for long in (False, True):
        mesh = lib.trolley_long if long else lib.trolley
        L, W, h = lib.trolley_long_size if long else lib.trolley_size
        for _ in range(int(rng.integers(1, 4))):
            spot = hall.free_spot(zone(), (L + 0.1, W))
            if spot is None:
                continue
            x, y, yaw = spot
            hall.add(mesh, "trolley long" if long else "trolley", (x, y, 0.0), yaw)
            if rng.random() < 0.5:
                _carton_stack(hall, lib, x, y, h, yaw, (L - 0.15, W - 0.05), 2,
                              0.45 if long else None)
    for _ in range(int(rng.integers(1, 3))):
        spot = hall.free_spot(zone(), (2.9, 1.2))
        if spot is None:
            continue
        x, y, yaw = spot
        hall.add(lib.lift_truck, "lift truck", (x, y, 0.0), yaw)
        if rng.random() < 0.5:
            px, py = _local_to_world(x, y, yaw, 1.2, 0.0)
            _loaded_pallet(hall, lib, px, py, 0.095, yaw + math.pi / 2, 0.8, max_h=1.0)
    for _ in range(int(rng.integers(1, 4))):
        spot = hall.free_spot(zone(), (0.9, 0.5))
        if spot:
            hall.add(lib.scooter, "scooter", (spot[0], spot[1], 0.0), spot[2])
    for i in range(int(rng.integers(people[0], people[1] + 1))):
        spot = hall.free_spot(zone(), (0.6, 0.6), margin=0.4)
        if spot:
            hall.add(human_mesh(hall.assets, float(rng.uniform(1.5, 1.95)), i), "human",
                     (spot[0], spot[1], 0.0), spot[2])


def _ensure_all(hall: HallLayout, lib: AssetLibrary, X, Y, skip=()):
    """Place one more of any class the layout still lacks, wherever there is room (classes
    in ``skip`` excepted: a scenario layout's people are the scenario's)."""
    anywhere = Footprint(1.0, 1.0, X - 1.0, Y - 1.0)
    need = {
        "trolley": lambda x, y, a: hall.add(lib.trolley, "trolley", (x, y, 0.0), a),
        "trolley long": lambda x, y, a: hall.add(lib.trolley_long, "trolley long", (x, y, 0.0), a),
        "lift truck": lambda x, y, a: hall.add(lib.lift_truck, "lift truck", (x, y, 0.0), a),
        "scooter": lambda x, y, a: hall.add(lib.scooter, "scooter", (x, y, 0.0), a),
        "office chair": lambda x, y, a: hall.add(lib.chair, "office chair", (x, y, 0.0), a),
        "human": lambda x, y, a: hall.add(human_mesh(hall.assets, 1.75, 99), "human",
                                          (x, y, 0.0), a),
        "europallet": lambda x, y, a: _loaded_pallet(hall, lib, x, y, 0.0, a, 1.0),
        "carton": lambda x, y, a: _loaded_pallet(hall, lib, x, y, 0.0, a, 1.0),
        "laptop": lambda x, y, a: _place_tool(hall, lib, "laptop", x, y, 0.0, a),
        "drill": lambda x, y, a: _place_tool(hall, lib, "drill", x, y, 0.0, a),
        "hammer": lambda x, y, a: _place_tool(hall, lib, "hammer", x, y, 0.0, a),
    }

    def shelf(x, y, a):
        mesh = shelf_mesh(hall.assets, 1.2, 0.5, 2.0, [0.15, 0.8, 1.4, 1.95])
        hall.add(mesh, "shelf", (x, y, 0.0), a)

    need["shelf"] = shelf
    size = {"lift truck": (2.9, 1.2), "trolley long": (2.1, 0.8), "shelf": (1.2, 0.5)}
    for cls, place in need.items():
        if not hall.counts.get(cls) and cls not in skip:
            spot = hall.free_spot(anywhere, size.get(cls, (1.2, 1.0)), tries=200, margin=0.1)
            if spot is not None:
                place(*spot)


def new_hall(rng: np.random.Generator, scene_name: str):
    """The current (empty) Blender file's scene as an empty hall of random size from ``rng``.

    Returns (scene, HallLayout with the materials made, (X, Y, H) hall size in metres).
    """
    scene = bpy.context.scene
    scene.name = scene_name
    assets = Assets(rng)
    assets.make_materials()
    hall = HallLayout(rng, scene.collection, assets)
    X = float(rng.uniform(22, 34))
    Y = float(rng.uniform(18, 26))
    H = float(rng.uniform(5.5, 8.0))
    build_hall(hall, X, Y, H)
    hall.size = (X, Y, H)
    return scene, hall, hall.size


def finish_hall(hall: HallLayout, camera_group: str):
    """The camera mesh of a filled hall and its info dict (hall size, objects per class)."""
    X, Y, H = hall.size
    cam = camera_position_mesh(hall.collection, hall.rng, X, Y, hall.footprints, camera_group)
    info = {"hall_m": [round(X, 3), round(Y, 3), round(H, 3)],
            "objects_per_class": dict(sorted(hall.counts.items()))}
    return cam, info


def build_factory(rng: np.random.Generator, camera_group: str = "camera",
                  people: tuple[int, int] = PEOPLE, drive: DriveRequest | None = None):
    """Build a new factory hall from ``rng`` into the current (empty) Blender file, with
    ``people`` = (MIN, MAX) people drawn uniformly (fewer where the floor is full).

    ``drive`` makes a scenario layout (:mod:`riskmap.render.scenarios`): its rack aisle
    range and cross aisle, the robot's aisle (drawn from ``drive.rng``) and the cross aisle
    kept clear of other objects, no random people (``people`` is ignored) but one figure per
    ``drive.poses``, which reserves no floor (the figures move; the renderer places them).

    Returns (scene, camera mesh object whose vertex group ``camera_group`` weights the camera
    positions, info dict with the hall size ``hall_m`` (x, y, height in metres) and the
    object count per class; a scenario layout's also holds ``drive_floor``, its
    :class:`~riskmap.render.scenarios.DriveFloor`, and ``drive_people``, the figures' object
    names, neither of them for ``scene.json``).
    """
    scene, hall, (X, Y, _) = new_hall(rng, "factory")
    lib = AssetLibrary(hall.assets)
    y_front = float(rng.uniform(7.0, 9.0))
    _build_doors(hall, X, Y)
    if drive is None:
        rows, aisle, _, _ = _build_racks(hall, lib, X, y_front, Y)
        _build_shelves(hall, lib, X, y_front)
        _build_front_zone(hall, lib, X, y_front, rows, aisle, people)
        _ensure_all(hall, lib, X, Y)
        return (scene, *finish_hall(hall, camera_group))
    rows, aisle, cross, spans = _build_racks(hall, lib, X, y_front, Y, drive.aisle_m,
                                             drive.cross)
    if len(rows) < 2:
        raise RenderError(f"--scenario {drive.scenario}: this hall has one rack row and no "
                          "aisle between racks to drive along; try another --seed")
    k = int(drive.rng.integers(len(rows) - 1))
    floor = DriveFloor((X, Y), np.zeros((0, 4)), rows, aisle, spans, cross, k)
    # Keep the robot's aisle and the cross aisle clear while the other objects are placed,
    # then free them again: the camera mesh and the people's free floor see real objects.
    c = floor.corridor()
    g0, g1 = floor.cross_gap()
    keep = [Footprint(*c), Footprint(g0, rows[0] - RACK_FOOTPRINT_M, g1,
                                     rows[-1] + RACK_FOOTPRINT_M)]
    hall.footprints += keep
    _build_shelves(hall, lib, X, y_front)
    _build_front_zone(hall, lib, X, y_front, rows, aisle, (0, 0))
    _ensure_all(hall, lib, X, Y, skip=("human",))
    hall.footprints = [f for f in hall.footprints if all(f is not r for r in keep)]
    floor.footprints = np.array([[f.x0, f.y0, f.x1, f.y1] for f in hall.footprints],
                                float).reshape(-1, 4)
    names = []
    for i, pose in enumerate(drive.poses):  # out of the way until the first frame moves them
        obj = hall.add(human_mesh(hall.assets, float(rng.uniform(1.5, 1.95)), i, pose),
                       "human", (0.5, 0.5, 0.0))
        names.append(obj.name)
    cam, info = finish_hall(hall, camera_group)
    return scene, cam, {**info, "drive_floor": floor, "drive_people": names}
