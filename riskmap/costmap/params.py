"""Costmap parameters: per-safety-class inflation, the robot, the height band, social costs.

Units: metres, metres per second, cost values 0..255 (costmap_2d convention). The class
names are the safety classes of the class table (``datasets/classes.csv``) plus
``default``, the margin of obstacles that have no class (e.g. laser points). Parameters
come from the dataclass defaults, a YAML file (:func:`load_params`) and
``CLASS.KEY=VALUE`` overrides (:func:`apply_overrides`), in that order.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from riskmap.classes import SAFETY, load_class_table
from riskmap.costmap.errors import CostmapError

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
# The margin of obstacles without a class and of the classic map: (inflation_radius m,
# cost_scaling_factor 1/m).
DEFAULT_MARGIN = (1.0, 3.0)


# The layers of the semantic map, in order (riskmap.costmap.layers; Nav2's ``plugins:``).
DEFAULT_PLUGINS = ("obstacle", "inflation", "social", "unknown")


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
        if not 0 <= self.track_label_radius < INF:
            raise CostmapParamError(f"social.track_label_radius must be a finite >= 0 m (0: "
                                    f"off), got {self.track_label_radius}")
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
        if self.dilate_px < 0:
            raise CostmapParamError(f"labels.dilate_px must be >= 0 pixels, got "
                                    f"{self.dilate_px}")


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
    plugin_params: dict = field(default_factory=dict)

    def __post_init__(self):
        valid = valid_class_names()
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
        if (not isinstance(self.plugins, tuple) or not self.plugins
                or not all(isinstance(n, str) and n for n in self.plugins)):
            raise CostmapParamError(f"plugins must be a non-empty list of layer names, got "
                                    f"{self.plugins!r}")
        stray = [n for n in self.plugin_params if n not in self.plugins]
        if stray:
            raise CostmapParamError(f"parameters for layer(s) {', '.join(stray)} that plugins "
                                    f"({', '.join(self.plugins)}) does not list")
        if self.inscribed_radius < 0:
            raise CostmapParamError(f"inscribed_radius must be >= 0, got {self.inscribed_radius}")
        if not (self.obstacle_max_range > 0 and self.raytrace_max_range > 0):
            raise CostmapParamError(
                f"obstacle_max_range ({self.obstacle_max_range}) and raytrace_max_range "
                f"({self.raytrace_max_range}) must be > 0 m"
            )
        if not self.min_height < self.max_height:
            raise CostmapParamError(
                f"min_height ({self.min_height}) must be below max_height ({self.max_height})"
            )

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
        return dataclasses.asdict(self)


def safety_class_names() -> tuple[str, ...]:
    """The safety classes of the class table, in id order."""
    return load_class_table().grouping(SAFETY).classes


def valid_class_names() -> tuple[str, ...]:
    return (*safety_class_names(), DEFAULT_CLASS)


def check_class_name(name: str, where: str = "") -> None:
    """Raise a clear error if ``name`` is neither a safety class nor ``default``."""
    valid = valid_class_names()
    if name not in valid:
        at = f" in {where}" if where else ""
        raise CostmapParamError(
            f"unknown class name {name!r}{at}; valid: {', '.join(valid)} "
            "(safety classes of datasets/classes.csv, and 'default' for obstacles without class)"
        )


def _build(data: dict, where: str) -> CostmapParams:
    base = CostmapParams()
    known = {f.name for f in dataclasses.fields(CostmapParams)} - {"plugin_params"}
    plugins = _plugin_names(data.get("plugins", base.plugins), where)
    sections = {k: v for k, v in data.items() if k not in known and k in plugins}
    unknown = [k for k in data if k not in known and k not in sections
               and k != "plugin_params"]
    if unknown:
        raise CostmapParamError(
            f"{where}: unknown key(s) {', '.join(unknown)}; valid: {', '.join(sorted(known))}, "
            "or the name of a layer listed in plugins (its parameters)"
        )
    kw = {"plugins": plugins}
    extra = dict(data.get("plugin_params") or {})
    for name, spec in sections.items():
        if spec is not None and not isinstance(spec, dict):
            raise CostmapParamError(f"{where}: {name}: expected a mapping of the layer's "
                                    f"parameters, got {spec!r}")
        extra[name] = dict(spec or {})
    kw["plugin_params"] = extra
    for k, v in data.items():
        if k in ("plugins", "plugin_params") or k in sections:
            continue
        try:
            if k == "classes":
                if not isinstance(v, dict):
                    raise CostmapParamError(f"{where}: 'classes' must be a mapping")
                classes = dict(base.classes)
                for name, spec in v.items():
                    check_class_name(name, where)
                    classes[name] = _replace(classes[name], spec, f"{where}: classes.{name}")
                kw[k] = classes
            elif k in ("classic", "social", "labels"):
                kw[k] = _replace(getattr(base, k), v, f"{where}: {k}")
            else:
                kw[k] = _coerce(getattr(base, k), v)
        except (TypeError, ValueError) as e:
            raise CostmapParamError(f"{where}: bad value for {k!r}: {e}") from None
    return CostmapParams(**kw)


def _plugin_names(value, where: str) -> tuple[str, ...]:
    """The ``plugins`` list from YAML (a list) or an override (``a,b,c``)."""
    if isinstance(value, str):
        value = [v.strip() for v in value.split(",") if v.strip()]
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise CostmapParamError(f"{where}: plugins must be a list of layer names, got {value!r}")
    return tuple(value)


def _coerce(default, value):
    if isinstance(default, bool):
        if isinstance(value, str):
            if value.lower() not in ("true", "false"):
                raise ValueError(f"{value!r} is not true/false")
            return value.lower() == "true"
        return bool(value)
    return type(default)(value)


def _replace(obj, spec, where: str):
    """``obj`` with the fields of mapping ``spec`` replaced, each cast to the field's type."""
    if spec is None:
        return obj
    if not isinstance(spec, dict):
        raise CostmapParamError(f"{where}: expected a mapping, got {spec!r}")
    names = [f.name for f in dataclasses.fields(obj)]
    bad = [key for key in spec if key not in names]
    if bad:
        raise CostmapParamError(f"{where}: unknown key(s) {', '.join(bad)}; valid: "
                                + ", ".join(names))
    try:
        return dataclasses.replace(obj, **{key: _coerce(getattr(obj, key), val)
                                           for key, val in spec.items()})
    except (TypeError, ValueError) as e:
        raise CostmapParamError(f"{where}: bad value ({e})") from None


def load_params(path: str | os.PathLike | None = None) -> CostmapParams:
    """Parameters from a YAML file (keys as :class:`CostmapParams`), or the defaults."""
    if path is None:
        return CostmapParams()

    path = Path(path)
    if not path.is_file():
        raise CostmapParamError(f"costmap parameter file {path} not found")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise CostmapParamError(f"{path}: not valid YAML ({e})") from None
    if not isinstance(data, dict):
        raise CostmapParamError(f"{path}: expected a mapping of parameters at the top level")
    return _build(data, str(path))


def apply_overrides(params: CostmapParams, overrides: list[str]) -> CostmapParams:
    """Apply ``CLASS.KEY=VALUE`` (e.g. ``human.inflation_radius=2.5``) and ``KEY=VALUE``.

    ``CLASS`` is a safety class, ``default``, ``classic``, ``social``, ``labels`` or a layer of
    ``plugins`` (its value is read as YAML, e.g. ``keepout.polygons=[[[0,0],[1,0],[1,1]]]``);
    ``plugins=obstacle,inflation,...`` sets the layer list.
    """
    data = params.to_dict()
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep:
            raise CostmapParamError(f"override {item!r}: expected KEY=VALUE or CLASS.KEY=VALUE")
        val = value
        head, dot, sub = key.partition(".")
        if not dot:
            data[head] = val
        elif head in ("classic", "social", "labels"):
            _set_field(data[head], sub, val, item)
        elif head in data["plugin_params"] or head in _plugin_names(data["plugins"], item):
            # a layer's own parameters: checked by the layer (riskmap.costmap.layers)
            data["plugin_params"].setdefault(head, {})[sub] = yaml.safe_load(val)
        else:
            check_class_name(head, f"override {item!r}")
            _set_field(data["classes"][head], sub, val, item)
    return _build(data, "overrides")


def _set_field(target: dict, key: str, val, item: str) -> None:
    if key not in target:
        raise CostmapParamError(
            f"override {item!r}: unknown key {key!r}; valid: {', '.join(target)}"
        )
    target[key] = val
