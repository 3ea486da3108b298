"""Which class a name in a ``plugins`` list picks (Nav2's ``plugin:`` key and pluginlib).

A layer is found in one of three ways, first match wins:

1. its section names the class, ``plugin: package.module:Class`` (or ``package.module.Class``),
   as Nav2's ``plugin: "nav2_costmap_2d::InflationLayer"`` does: a layer outside the project
   needs no edit to it, only the module on ``sys.path``;
2. a module of :mod:`riskmap.costmap.layers` defines it: every module there is imported once
   and its classes that :func:`register_layer` marked are the built-in layers;
3. an installed distribution declares it under the entry-point group
   ``riskmap.costmap.layers`` (``name = "package.module:Class"``; read once per process).

Plain Python (importlib only), so that :mod:`riskmap.costmap.params` can check a ``plugins``
list without importing the layers; a class is checked to have the layer interface
(``from_build``, ``update_bounds``, ``update_costs``) when it is picked.
"""

from __future__ import annotations

import functools
import importlib
import importlib.metadata
import pkgutil

ENTRY_POINTS = "riskmap.costmap.layers"
BUILTIN_PACKAGE = "riskmap.costmap.layers"

_BUILTIN: dict[str, type] = {}
_SCANNED = False
_INTERFACE = ("from_build", "update_bounds", "update_costs")


class LayerLookupError(LookupError):
    """No layer has the name, or its ``plugin`` path does not name a layer class."""


def register_layer(name: str):
    """Class decorator of a built-in layer: the class ``name`` in a ``plugins`` list picks.
    (A layer outside the project needs no decorator: its ``plugin`` path or entry point names
    it.)"""
    def deco(cls):
        if name in _BUILTIN and _BUILTIN[name] is not cls:
            raise ValueError(f"a costmap layer named {name!r} is already registered")
        cls.name = name
        _BUILTIN[name] = cls
        return cls
    return deco


def builtin_layers() -> dict[str, type]:
    """The built-in layers by name: every module of :mod:`riskmap.costmap.layers`, imported
    (once: a map is built per frame, the folder is listed once per process)."""
    global _SCANNED
    if not _SCANNED:
        package = importlib.import_module(BUILTIN_PACKAGE)
        for info in pkgutil.iter_modules(package.__path__):
            importlib.import_module(f"{BUILTIN_PACKAGE}.{info.name}")
        _SCANNED = True
    return dict(_BUILTIN)


@functools.cache
def _entry_points() -> dict[str, str]:
    """Name -> class path of the layers installed distributions declare (scanning every
    distribution takes milliseconds: once)."""
    return {ep.name: ep.value for ep in importlib.metadata.entry_points(group=ENTRY_POINTS)}


def _import_path(path: str, name: str) -> type:
    module, sep, attr = path.partition(":")
    if not sep:
        module, _, attr = path.rpartition(".")
    if not module or not attr:
        raise LayerLookupError(f"{name}.plugin: {path!r} is not a class path; write "
                               "package.module:Class")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except ImportError as e:
        raise LayerLookupError(f"{name}.plugin: cannot import {module!r} ({e}); put the "
                               "module on sys.path (PYTHONPATH) or install it") from None
    except AttributeError:
        raise LayerLookupError(f"{name}.plugin: module {module!r} has no {attr!r}") from None
    return cls


def layer_class(name: str, plugin: str | None = None) -> type:
    """The layer class that ``name`` picks (``plugin``: its section's class path, if any);
    :class:`LayerLookupError` naming the valid names otherwise."""
    if plugin is not None:
        if not isinstance(plugin, str):
            raise LayerLookupError(f"{name}.plugin: expected a class path such as "
                                   f"package.module:Class, got {plugin!r}")
        cls = _import_path(plugin, name)
    elif name in (builtin := builtin_layers()):
        cls = builtin[name]
    elif name in _entry_points():
        cls = _import_path(_entry_points()[name], name)
    else:
        raise LayerLookupError(
            f"unknown layer {name!r}; valid: {', '.join(sorted(builtin))}, or any layer "
            f"class named by a `{name}: {{plugin: package.module:Class}}` section")
    missing = [m for m in _INTERFACE if not callable(getattr(cls, m, None))]
    if not isinstance(cls, type) or missing:
        raise LayerLookupError(f"{name}: {plugin or cls!r} is not a costmap layer class (it "
                               f"lacks {', '.join(missing) or 'a class'}; subclass "
                               "riskmap.costmap.layers.base.Layer)")
    return cls
