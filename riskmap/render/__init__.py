"""Rendering annotated images of industrial scenes with Blender (bpy, Cycles) into the raw
dataset format: ``render_dataset`` is the entry point.

Modules: ``dataset`` (the render loop and its files), ``settings``, ``engine`` (Cycles set-up
and rendering), ``cameras`` (camera positions, poses, the camera file), ``annotations``,
``visibility``, ``user_scene``, ``sequence`` (robot path and walking people of
``--sequence``), ``scenarios`` (the scenario drives of ``--scenario``: people placed
relative to the robot's path, ``people_in_view``); the built-in scene: ``layout`` (the hall layout,
``build_factory``), ``assets`` (materials, per-class object recipes), ``mesh`` (mesh building).

Importing this package does not import bpy. ``layout``, ``assets`` and ``mesh`` import bpy at
their top and are imported only when a built-in layout is built; the other modules import
bpy inside the functions that need it.
"""

from riskmap.render.dataset import RenderSummary, render_dataset, render_settings
from riskmap.render.settings import RenderError, RenderSettings

__all__ = ["RenderError", "RenderSettings", "RenderSummary", "render_dataset", "render_settings"]
