"""Costmap parameters, and their one front door.

Units: metres, metres per second, cost values 0..255 (costmap_2d convention). The class
names are the safety classes of the class table (``datasets/classes.csv``) plus
``default``, the margin of obstacles that have no class (e.g. laser points).

:func:`load_params` is the one way in: it parses a file once (the project's YAML, or a Nav2
parameter file written by ``tools/costmap.py --nav2-params``, told apart by
``ros__parameters``) into a mapping, applies ``CLASS.KEY=VALUE`` overrides (``--set``) to that
mapping, and builds :class:`CostmapParams` once; building checks everything, the ``plugins``
lists and each listed layer's own section included (:mod:`riskmap.costmap.registry` finds the
layer classes). Every default is written once, here.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from riskmap.classes import SAFETY, load_class_table
from riskmap.costmap.errors import CostmapError
from riskmap.costmap.registry import LayerLookupError, layer_class

DEFAULT_CLASS = "default"

INF = float("inf")

# Margins of the paper's Fig. 2b: static things small, dynamic larger, humans large.
# Persistence (s) of the fused map: static things stay until a ray clears them (costmap_2d's
# obstacle layer); a pallet or lift truck that left the view may have moved, 2 s is 20 frames
# at 10 Hz and the 2 m a robot drives at 1 m/s meanwhile; a walking person (~1.4 m/s) is
# 1.4 m off after 1 s, when the tracker's prediction has long been the better estimate.
# Keyed by safety class name; a class table with other safety names gets DEFAULT_CLASS's.
# A person's cells are also inscribed (253) out to 1.0 m, so that a planner that never enters
# 253 keeps that much room (a robot at 1 m/s needs about 0.7 m to stop plus 0.2-0.35 m of
# supplements, ISO 13855 / SICK protective fields); the decaying cost runs on to 2.0 m.
# (inflation_radius, cost_scaling_factor, persistence_s, keepout_radius)
_CLASS_DEFAULTS = {
    "static": (0.5, 8.0, INF, 0.0),
    "dynamic": (1.0, 3.0, 2.0, 0.0),
    "human": (2.0, 1.5, 1.0, 1.0),
}


# Defaults written once. The single frame's map, and a drive's rolling window: metres (x, y)
# and cell size (m); a fused frame's depth rays (at most this many valid pixels, evenly spread).
MAP_SIZE_M = (10.0, 10.0)
RESOLUTION_M = 0.05
MAX_RAYS = 20000
# Size limits tied to the grid, so that a parameter file cannot ask for kernels or windows
# that exhaust memory: a margin (inflation, keep-out, inscribed or track-label radius) of at
# most MAX_RADIUS_M metres (a kernel of (2 · 50 m / resolution)² cells, 4·10^6 at 0.05 m), a
# label dilation of at most MAX_DILATE_PX pixels; a map grid has at most
# riskmap.costmap.geometry.MAX_CELLS cells (10^8).
MAX_RADIUS_M = 50.0
MAX_DILATE_PX = 255
# The margin of obstacles without a class and of the classic map: (inflation_radius m,
# cost_scaling_factor 1/m).
DEFAULT_MARGIN = (1.0, 3.0)


# The layers of the semantic and the classic map, in order (Nav2's ``plugins:``).
DEFAULT_PLUGINS = ("obstacle", "inflation", "social", "unknown")
CLASSIC_PLUGINS = ("obstacle", "inflation", "unknown")
# At most this many obstacle classes (safety classes + default) fit the uint8 label grids.
MAX_CLASSES = 8


class CostmapParamError(CostmapError):
    """A costmap parameter, class name or parameter file is invalid."""


@dataclass(frozen=True)
class Inflation:
    """costmap_2d inflation of one class: 253 within its inscribed radius, then cost
    252·exp(−k·(d − r_inscribed)) for d ≤ radius.

    ``inflation_radius`` in metres (cells whose centre is at most this far from an obstacle
    cell centre get a cost); ``cost_scaling_factor`` k in 1/m. ``persistence_s``: in the
    fused map (:mod:`riskmap.costmap.fusion`), seconds a mark of the class stays unseen
    before it decays (inf: until a ray clears it); single frames ignore it.
    ``keepout_radius`` (m): cells within it of the class's obstacle cells are inscribed
    (253, never planned through) and the decaying cost starts there; below the robot's
    ``inscribed_radius`` (0 by default) it changes nothing (:meth:`inscribed`).
    """

    inflation_radius: float
    cost_scaling_factor: float
    persistence_s: float = INF
    keepout_radius: float = 0.0

    def inscribed(self, robot_inscribed: float) -> float:
        """The radius (m) within which this class's obstacles make cells 253."""
        return max(robot_inscribed, self.keepout_radius)

    def check(self, name: str) -> None:
        if not (self.inflation_radius >= 0 and self.cost_scaling_factor >= 0):
            raise CostmapParamError(
                f"class {name!r}: inflation_radius ({self.inflation_radius}) and "
                f"cost_scaling_factor ({self.cost_scaling_factor}) must be >= 0"
            )
        if not self.inflation_radius <= MAX_RADIUS_M:
            raise CostmapParamError(
                f"class {name!r}: inflation_radius ({self.inflation_radius}) must be at most "
                f"{MAX_RADIUS_M:g} m (MAX_RADIUS_M)"
            )
        if not 0 <= self.keepout_radius <= self.inflation_radius:
            raise CostmapParamError(
                f"class {name!r}: keepout_radius ({self.keepout_radius}) must be in 0 .. "
                f"inflation_radius ({self.inflation_radius}) m"
            )
        if not self.persistence_s >= 0:
            raise CostmapParamError(
                f"class {name!r}: persistence_s ({self.persistence_s}) must be >= 0 seconds "
                "(inf: marks stay until a ray clears them)"
            )


@dataclass(frozen=True)
class SocialParams:
    """Asymmetric proxemic cost around humans (ROS social_navigation_layers style).

    cost = amplitude · exp(−a²/(2σa²) − l²/(2σl²)) with a the distance ahead of the person
    along its heading and l the lateral distance (metres); σl² = σa² = ``covariance`` (m²)
    behind, and σa² = covariance · (1 + |v| · ``velocity_factor``) ahead. Costs below
    ``cutoff`` are dropped. ``assumed_speed`` (m/s) is used for a person whose heading is
    known but not its speed. ``human_class``: the safety class whose instances are people.
    ``track_label_radius`` (m, fused map): a tracked person whom a frame's detections miss
    labels that frame's obstacle points within this floor distance of the tracker's predicted
    position with ``human_class`` (the person's depth cluster), until the track is dropped
    (unseen for the class's ``persistence_s``); 0 turns it off.
    """

    amplitude: float = 200.0
    covariance: float = 0.5
    velocity_factor: float = 1.5
    cutoff: float = 10.0
    assumed_speed: float = 1.0
    enabled: bool = True
    human_class: str = "human"
    track_label_radius: float = 0.6

    def check(self) -> None:
        if not 0 <= self.amplitude <= 252:
            raise CostmapParamError(f"social.amplitude must be in 0..252, got {self.amplitude}")
        if not 0 <= self.track_label_radius <= MAX_RADIUS_M:
            raise CostmapParamError(f"social.track_label_radius must be in 0..{MAX_RADIUS_M:g} "
                                    f"m (0: off), got {self.track_label_radius}")
        check_class_name(self.human_class, "social.human_class")
        if self.covariance <= 0 or self.velocity_factor < 0 or self.cutoff <= 0:
            raise CostmapParamError(
                "social.covariance and social.cutoff must be > 0, social.velocity_factor >= 0"
            )


LABEL_METHODS = ("mask", "dilated", "box_depth")


@dataclass(frozen=True)
class LabelParams:
    """How a detection labels depth points (:mod:`riskmap.costmap.labels`): ``method`` (one
    of :data:`LABEL_METHODS`), ``depth_tolerance`` (m, ``box_depth``), ``dilate_px``
    (pixels, ``dilated``). ``narrow_from_box``: classes with a narrower margin than
    ``default``'s (static) also label beyond their mask (``box_depth``, ``dilated``), so a
    lattice rack whose mask is empty gets its static margin; off by default, as a loose box
    may then shrink the margin of an obstacle the detector missed (docs/costmap.md)."""

    method: str = "box_depth"
    depth_tolerance: float = 0.5
    dilate_px: int = 3
    narrow_from_box: bool = False

    def check(self) -> None:
        if self.method not in LABEL_METHODS:
            raise CostmapParamError(f"labels.method: unknown method {self.method!r}; valid: "
                                    f"{', '.join(LABEL_METHODS)}")
        if not self.depth_tolerance > 0:
            raise CostmapParamError(f"labels.depth_tolerance must be > 0 m, got "
                                    f"{self.depth_tolerance}")
        if not 0 <= self.dilate_px <= MAX_DILATE_PX:
            raise CostmapParamError(f"labels.dilate_px must be in 0..{MAX_DILATE_PX} pixels, "
                                    f"got {self.dilate_px}")


def _default_classes() -> dict[str, Inflation]:
    classes = {}
    for name in safety_class_names():
        r, k, persist, keepout = _CLASS_DEFAULTS.get(name, (*DEFAULT_MARGIN, INF, 0.0))
        classes[name] = Inflation(r, k, persist, keepout)
    classes[DEFAULT_CLASS] = Inflation(*DEFAULT_MARGIN, INF)
    return classes


@dataclass(frozen=True)
class CostmapParams:
    """All costmap parameters.

    ``inscribed_radius``: the robot's inscribed radius (m); cells within it of an obstacle
    are 253. ``classes``: safety class (and ``default``) -> :class:`Inflation`.
    ``classic``: the single margin of the classic costmap (every obstacle alike).
    ``min_height``/``max_height``: band above the floor (m, world z) whose points are
    obstacles. ``track_unknown``: cells no depth ray saw are 255 (unknown).
    ``obstacle_max_range``/``raytrace_max_range``: the fused map's costmap_2d ranges (m, in
    the floor plane from the sensor): points farther than the first mark nothing, rays clear
    no farther than the second. ``labels``: which depth points a detection labels with its
    class (:mod:`riskmap.costmap.labels`); every point in the band is an obstacle regardless.
    ``plugins``: the semantic map's layers in order (:mod:`riskmap.costmap.layers`), and
    ``plugin_params`` the parameter sections of the listed layers that have no field here
    (layer name -> mapping, e.g. ``keepout``), checked by the layer.
    """

    inscribed_radius: float = 0.3
    classes: dict[str, Inflation] = field(default_factory=_default_classes)
    classic: Inflation = Inflation(*DEFAULT_MARGIN)
    social: SocialParams = SocialParams()
    min_height: float = 0.05
    max_height: float = 2.0
    track_unknown: bool = True
    obstacle_max_range: float = 2.5
    raytrace_max_range: float = 3.0
    labels: LabelParams = LabelParams()
    plugins: tuple[str, ...] = DEFAULT_PLUGINS
    classic_plugins: tuple[str, ...] = CLASSIC_PLUGINS
    plugin_params: dict = field(default_factory=dict)
    plugin_paths: dict = field(default_factory=dict)

    def __post_init__(self):
        valid = valid_class_names()
        check_class_count(valid)
        for name in self.classes:
            check_class_name(name)
        missing = [n for n in valid if n not in self.classes]
        if missing:
            raise CostmapParamError(f"costmap parameters lack the classes {', '.join(missing)}")
        for name, inf in self.classes.items():
            inf.check(name)
        self.classic.check("classic")
        if self.classes[DEFAULT_CLASS].persistence_s != INF:
            raise CostmapParamError(
                "default.persistence_s: obstacles without a label persist as the obstacle "
                "layer does (until a ray clears them); set classic.persistence_s instead")
        self.social.check()
        self.labels.check()
        self._check_plugins()
        if not 0 <= self.inscribed_radius <= MAX_RADIUS_M:
            raise CostmapParamError(f"inscribed_radius must be in 0..{MAX_RADIUS_M:g} m, got "
                                    f"{self.inscribed_radius}")
        if not (self.obstacle_max_range > 0 and self.raytrace_max_range > 0):
            raise CostmapParamError(
                f"obstacle_max_range ({self.obstacle_max_range}) and raytrace_max_range "
                f"({self.raytrace_max_range}) must be > 0 m"
            )
        if not self.min_height < self.max_height:
            raise CostmapParamError(
                f"min_height ({self.min_height}) must be below max_height ({self.max_height})"
            )

    def _check_plugins(self) -> None:
        """Both ``plugins`` lists name layers once each, in the order they declare
        (:attr:`~riskmap.costmap.layers.base.Layer.order`); every listed layer's own section is
        parsed (once) by the layer's ``Params``; no section for a layer not listed."""
        for key in ("plugins", "classic_plugins"):
            names = getattr(self, key)
            if (not isinstance(names, tuple) or not names
                    or not all(isinstance(n, str) and n for n in names)):
                raise CostmapParamError(f"{key} must be a non-empty list of layer names, got "
                                        f"{names!r}")
        listed = (*self.plugins, *self.classic_plugins)
        stray = [n for n in (*self.plugin_params, *self.plugin_paths) if n not in listed]
        if stray:
            raise CostmapParamError(f"parameters for layer(s) {', '.join(sorted(set(stray)))} "
                                    f"that plugins ({', '.join(self.plugins)}) does not list")
        sections = dict(self.plugin_params)
        for key in ("plugins", "classic_plugins"):
            names = getattr(self, key)
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise CostmapParamError(f"{key}: {', '.join(dup)} listed more than once")
            for i, n in enumerate(names):
                cls = self.layer(n)
                if cls.order == "first" and i != 0:
                    raise CostmapParamError(f"{key}: {n} must come first (every other layer "
                                            f"reads its cells), got {', '.join(names)}")
                if cls.order == "last" and i != len(names) - 1:
                    raise CostmapParamError(f"{key}: {n} must come last (it overrides the "
                                            f"layers before it), got {', '.join(names)}")
                spec = sections.get(n)
                if cls.Params is None:
                    if spec:
                        raise CostmapParamError(f"{n}: layer {n!r} takes no parameters of its "
                                                f"own, got {', '.join(spec)}")
                elif not isinstance(spec, cls.Params):
                    sections[n] = parse_section(cls.Params, spec or {}, n)
        object.__setattr__(self, "plugin_params", sections)

    def layer(self, name: str) -> type:
        """The layer class that ``name`` in a ``plugins`` list picks."""
        try:
            return layer_class(name, self.plugin_paths.get(name))
        except LayerLookupError as e:
            raise CostmapParamError(f"plugins: {e}") from None

    def section(self, name: str):
        """The parsed own section of layer ``name`` (its ``Params`` object), or None."""
        return self.plugin_params.get(name)

    def inflation(self, class_name: str | None) -> Inflation:
        """The inflation of a safety class; ``None`` (no class) gets ``default``."""
        name = DEFAULT_CLASS if class_name is None else class_name
        check_class_name(name)
        return self.classes[name]

    def for_ground_truth(self) -> CostmapParams:
        """These parameters with ``labels.method`` ``mask``: true masks label exactly."""
        return dataclasses.replace(self, labels=dataclasses.replace(self.labels, method="mask"))

    @property
    def max_radius(self) -> float:
        return max(i.inflation_radius for i in self.classes.values())

    def to_dict(self) -> dict:
        """The parameters as the project's YAML mapping (what :func:`load_params` reads back
        into equal parameters): plain values, each layer's section under its name."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
               if f.name not in ("plugin_params", "plugin_paths")}
        out = {k: _plain(v) for k, v in out.items()}
        for name, sec in self.plugin_params.items():
            out[name] = _plain(sec)
        for name, path in self.plugin_paths.items():
            out[name] = {"plugin": path, **out.get(name, {})}
        return out


def _plain(value):
    """Dataclasses, tuples and mappings as plain YAML values (lists, dicts, floats)."""
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    return value


def safety_class_names() -> tuple[str, ...]:
    """The safety classes of the class table, in id order."""
    return load_class_table().grouping(SAFETY).classes


def valid_class_names() -> tuple[str, ...]:
    return (*safety_class_names(), DEFAULT_CLASS)


def check_class_count(names) -> None:
    """CostmapParamError unless ``names`` (the obstacle classes) fit the uint8 label grids."""
    if len(names) > MAX_CLASSES:
        raise CostmapParamError(
            f"at most {MAX_CLASSES} obstacle classes (safety classes + default) fit a uint8 "
            f"label grid, got {len(names)}: {', '.join(names)}; merge safety classes in "
            "datasets/classes.csv")


def check_class_name(name: str, where: str = "") -> None:
    """Raise a clear error if ``name`` is neither a safety class nor ``default``."""
    valid = valid_class_names()
    if name not in valid:
        at = f" in {where}" if where else ""
        raise CostmapParamError(
            f"unknown class name {name!r}{at}; valid: {', '.join(valid)} "
            "(safety classes of datasets/classes.csv, and 'default' for obstacles without class)"
        )


SECTIONS = ("classes", "classic", "social", "labels")  # the nested fields of CostmapParams


def _field_default(name: str):
    """The default of CostmapParams' field ``name``, without building a CostmapParams."""
    f = next(f for f in dataclasses.fields(CostmapParams) if f.name == name)
    return f.default_factory() if f.default is dataclasses.MISSING else f.default


def build_params(data: dict, where: str) -> CostmapParams:
    """The one build: :class:`CostmapParams` from a parsed mapping (the project's YAML keys;
    a listed layer's own section under its name, with ``plugin: package.module:Class`` for a
    layer from outside). Values are cast to the fields' types; every error names ``where``
    and the key."""
    if not isinstance(data, dict):
        raise CostmapParamError(f"{where}: expected a mapping of parameters at the top level, "
                                f"got {type(data).__name__}")
    known = {f.name for f in dataclasses.fields(CostmapParams)} - {"plugin_params",
                                                                   "plugin_paths"}
    kw = {k: _plugin_names(data[k], f"{where}: {k}")
          for k in ("plugins", "classic_plugins") if k in data}
    listed = (*kw.get("plugins", DEFAULT_PLUGINS), *kw.get("classic_plugins", CLASSIC_PLUGINS))
    unknown = [k for k in data if k not in known and k not in listed]
    if unknown:
        raise CostmapParamError(
            f"{where}: unknown key(s) {', '.join(map(str, unknown))}; valid: "
            f"{', '.join(sorted(known))}, or the name of a layer listed in plugins (its "
            "parameters)")
    sections, paths = {}, {}
    for k, v in data.items():
        if k in ("plugins", "classic_plugins"):
            continue
        if k not in known:  # a listed layer's own section
            if v is not None and not isinstance(v, dict):
                raise CostmapParamError(f"{where}: {k}: expected a mapping of the layer's "
                                        f"parameters, got {v!r}")
            spec = dict(v or {})
            if "plugin" in spec:
                paths[k] = spec.pop("plugin")
            sections[k] = spec
        elif k == "classes":
            if not isinstance(v, dict):
                raise CostmapParamError(f"{where}: classes must be a mapping of class name -> "
                                        f"margin, got {v!r}")
            classes = _field_default("classes")
            for name, spec in v.items():
                check_class_name(name, where)
                classes[name] = _replace(classes[name], spec, f"{where}: classes.{name}")
            kw[k] = classes
        elif k in SECTIONS:
            kw[k] = _replace(_field_default(k), v, f"{where}: {k}")
        else:
            kw[k] = _coerce(_field_default(k), v, f"{where}: {k}")
    try:
        return CostmapParams(**kw, plugin_params=sections, plugin_paths=paths)
    except CostmapParamError as e:  # the whole's checks (ranges, layers) name no file
        if where in str(e):
            raise
        raise CostmapParamError(f"{where}: {e}") from None


def parse_section(cls: type, spec, where: str):
    """A layer's own section: ``cls.parse(spec, where)`` when the ``Params`` class defines
    one, else ``cls`` with the mapping's keys cast to its fields' types."""
    try:
        if hasattr(cls, "parse"):
            return cls.parse(spec, where)
        return _replace(cls(), spec, where)
    except CostmapParamError:
        raise
    except (TypeError, ValueError) as e:
        raise CostmapParamError(str(e)) from None


def _plugin_names(value, where: str) -> tuple[str, ...]:
    """A ``plugins`` list from YAML (a list) or an override (``a,b,c``)."""
    if isinstance(value, str):
        value = [v.strip() for v in value.split(",") if v.strip()]
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise CostmapParamError(f"{where}: expected a list of layer names, got {value!r}")
    return tuple(value)


def _coerce(default, value, where: str):
    """``value`` as the type of ``default``: a bool from true/false, a finite-or-inf float or
    an int from a number or its text; a mapping or list where a number goes is refused."""
    if isinstance(value, (dict, list, tuple)) and not isinstance(default, (dict, list, tuple)):
        raise CostmapParamError(f"{where}: expected {type(default).__name__}, got "
                                f"{type(value).__name__} {value!r}")
    if isinstance(default, bool):
        if isinstance(value, str) and value.lower() in ("true", "false"):
            return value.lower() == "true"
        if isinstance(value, bool):
            return value
        raise CostmapParamError(f"{where}: expected true or false, got {value!r}")
    try:
        if isinstance(default, float):
            out = float(value)
            if math.isnan(out):
                raise ValueError("NaN")
            return out
        if isinstance(default, int):
            if isinstance(value, float) and not value.is_integer():
                raise ValueError("not a whole number")
            return int(value)
        return type(default)(value)
    except (TypeError, ValueError) as e:
        raise CostmapParamError(f"{where}: expected {type(default).__name__}, got {value!r} "
                                f"({e})") from None


def _replace(obj, spec, where: str):
    """``obj`` with the fields of mapping ``spec`` replaced, each cast to the field's type."""
    if spec is None:
        return obj
    if not isinstance(spec, dict):
        raise CostmapParamError(f"{where}: expected a mapping, got {spec!r}")
    names = [f.name for f in dataclasses.fields(obj)]
    bad = [key for key in spec if key not in names]
    if bad:
        raise CostmapParamError(f"{where}: unknown key(s) {', '.join(map(str, bad))}; valid: "
                                + ", ".join(names))
    try:
        return dataclasses.replace(obj, **{key: _coerce(getattr(obj, key), val,
                                                        f"{where}.{key}")
                                           for key, val in spec.items()})
    except CostmapParamError:
        raise
    except (TypeError, ValueError) as e:
        raise CostmapParamError(f"{where}: bad value ({e})") from None


def read_params_file(path: str | os.PathLike) -> dict:
    """The parameter mapping of a file, parsed once: the project's YAML as it is, a Nav2
    parameter file (``ros__parameters``) through :func:`nav2_to_dict`."""
    path = Path(path)
    if not path.is_file():
        raise CostmapParamError(f"costmap parameter file {path} not found")
    try:
        data = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise CostmapParamError(f"{path}: not valid YAML ({e})") from None
    if data is None:
        return {}
    if is_nav2_file(data):
        return nav2_to_dict(data, str(path))
    if not isinstance(data, dict):
        raise CostmapParamError(f"{path}: expected a mapping of parameters at the top level")
    return data


def load_params(path: str | os.PathLike | None = None, overrides=()) -> CostmapParams:
    """The front door: parameters from a file (the project's YAML or a Nav2 file; None: the
    defaults) with ``overrides`` (``CLASS.KEY=VALUE``, see :func:`merge_overrides`) applied
    to the parsed mapping, built once."""
    data = {} if path is None else read_params_file(path)
    where = "overrides" if path is None else str(path)
    if overrides:
        data = merge_overrides(data, overrides)
        where = f"{where} with overrides" if path is not None else where
    return build_params(data, where)


def apply_overrides(params: CostmapParams, overrides: list[str]) -> CostmapParams:
    """``params`` with ``overrides`` applied (for code that holds parameters already)."""
    return build_params(merge_overrides(params.to_dict(), overrides), "overrides")


def merge_overrides(data: dict, overrides) -> dict:
    """A copy of the parameter mapping ``data`` with ``CLASS.KEY=VALUE`` (e.g.
    ``human.inflation_radius=2.5``) and ``KEY=VALUE`` set.

    ``CLASS`` is a safety class, ``default``, ``classic``, ``social``, ``labels`` or a layer of
    ``plugins`` (its value is read as YAML, e.g. ``keepout.polygons=[[[0,0],[1,0],[1,1]]]``);
    ``plugins=obstacle,inflation,...`` sets the layer list. Values stay text for the build to
    cast (a number, true/false); nothing is built here.
    """
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    fields = {f.name for f in dataclasses.fields(CostmapParams)}
    for item in overrides:
        key, sep, value = str(item).partition("=")
        if not sep or not key:
            raise CostmapParamError(f"override {item!r}: expected KEY=VALUE or CLASS.KEY=VALUE")
        head, dot, sub = key.partition(".")
        where = f"override {item!r}"
        if not dot:
            data[head] = value
        elif head in SECTIONS[1:]:
            _set_field(data, head, sub, value, dataclasses.asdict(_field_default(head)), where)
        elif head in fields:
            raise CostmapParamError(f"{where}: {head} takes no sub-key; write {head}=VALUE")
        elif head in valid_class_names():
            classes = {k: dict(v) for k, v in (data.get("classes") or {}).items()}
            _set_field(classes, head, sub, value, dataclasses.asdict(Inflation(0.0, 0.0)),
                       where)
            data["classes"] = classes
        else:  # a layer's own section: the layer checks its keys and values
            listed = (*_plugin_names(data.get("plugins", DEFAULT_PLUGINS), where),
                      *_plugin_names(data.get("classic_plugins", CLASSIC_PLUGINS), where))
            if head not in listed:
                check_class_name(head, f"{where} (nor a layer listed in plugins)")
            try:
                parsed = yaml.safe_load(value)
            except yaml.YAMLError as e:
                raise CostmapParamError(f"{where}: not valid YAML ({e})") from None
            section = dict(data.get(head) or {})
            section[sub] = parsed
            data[head] = section
    return data


def _set_field(data: dict, head: str, key: str, value: str, valid: dict, where: str) -> None:
    if key not in valid:
        raise CostmapParamError(f"{where}: unknown key {key!r}; valid: {', '.join(valid)}")
    section = data.get(head)
    section = dict(section) if isinstance(section, dict) else {}
    section[key] = value
    data[head] = section


# ---------------------------------------------------------------------------- Nav2 files
# The names tools/costmap.py --nav2-params writes (riskmap.costmap.io.nav2) and that a Nav2
# file is read back by.

NAV2_SEMANTIC_NODE, NAV2_CLASSIC_NODE = "semantic_costmap", "classic_costmap"
# A node no Nav2 process runs: the project's own parameters as one YAML string (a ROS 2
# parameter may be a string; nested lists such as keep-out polygons may not), so that what
# Nav2's layers cannot express (persistence, keep-out radius, social costs, label method,
# keep-out zones, outside layers) survives the round trip.
NAV2_PROJECT_NODE = "riskmap_costmap"
NAV2_CONTAINER_PREFIX = "semantic_"  # semantic_<class>: one container layer per class


def is_nav2_file(data) -> bool:
    """Whether a loaded YAML mapping is a Nav2 parameter file (``<node>: ros__parameters``)."""
    return isinstance(data, dict) and any(
        isinstance(v, dict) and any(isinstance(w, dict) and "ros__parameters" in w
                                    for w in v.values())
        for v in data.values())


def nav2_to_dict(data: dict, where: str = "Nav2 parameters") -> dict:
    """The parameter mapping of a Nav2 file written by ``tools/costmap.py --nav2-params``:
    the project's own mapping from the ``riskmap_costmap`` node, overlaid by what Nav2's
    nodes hold (they win where a user edited them): the robot radius, unknown tracking, the
    height band and ranges, each class's margin from its ``semantic_<class>`` container and
    the classic margin."""
    def node(name, required=True):
        try:
            return data[name][name]["ros__parameters"]
        except (KeyError, TypeError):
            if not required:
                return None
            raise CostmapParamError(f"{where}: no {name}: {name}: ros__parameters (a file of "
                                    "tools/costmap.py --nav2-params has it)") from None

    sem, cls = node(NAV2_SEMANTIC_NODE), node(NAV2_CLASSIC_NODE)
    out: dict = {}
    project = node(NAV2_PROJECT_NODE, required=False)
    if project is not None:
        try:
            out = yaml.safe_load(project["params_yaml"]) or {}
        except (KeyError, TypeError, yaml.YAMLError) as e:
            raise CostmapParamError(f"{where}: {NAV2_PROJECT_NODE}.params_yaml: expected the "
                                    f"project's parameters as one YAML string ({e})") from None
        if not isinstance(out, dict):
            raise CostmapParamError(f"{where}: {NAV2_PROJECT_NODE}.params_yaml: expected a "
                                    "mapping")
    classes = {k: dict(v) for k, v in (out.get("classes") or {}).items()
               if isinstance(v, dict)}
    try:
        for name in sem["plugins"]:
            layer = sem[name]
            cname = name.removeprefix(NAV2_CONTAINER_PREFIX)
            if (not isinstance(layer, dict) or not name.startswith(NAV2_CONTAINER_PREFIX)
                    or cname not in valid_class_names()):
                raise CostmapParamError(f"{where}: {NAV2_SEMANTIC_NODE}.{name}: expected a "
                                        f"container layer named {NAV2_CONTAINER_PREFIX}<class>"
                                        f", classes: {', '.join(valid_class_names())}")
            inf = layer[f"{cname}_inflation"]
            classes.setdefault(cname, {}).update(
                inflation_radius=inf["inflation_radius"],
                cost_scaling_factor=inf["cost_scaling_factor"])
        c = cls["inflation_layer"]
        src = cls["obstacle_layer"]["depth"]
        out.update(
            inscribed_radius=sem["robot_radius"], track_unknown=sem["track_unknown_space"],
            min_height=src["min_obstacle_height"], max_height=src["max_obstacle_height"],
            obstacle_max_range=src["obstacle_max_range"],
            raytrace_max_range=src["raytrace_max_range"], classes=classes)
        classic = dict(out.get("classic") or {})
        classic.update(inflation_radius=c["inflation_radius"],
                       cost_scaling_factor=c["cost_scaling_factor"])
        out["classic"] = classic
    except (KeyError, TypeError, AttributeError) as e:
        raise CostmapParamError(f"{where}: missing or bad Nav2 parameter {e}") from None
    return out
