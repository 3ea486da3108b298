"""Rendering annotated images of industrial scenes with Blender (bpy, Cycles) into the raw
dataset format: ``render_dataset`` is the entry point; ``factory`` builds the built-in scene.

Importing this package does not import bpy; the functions that need it import it.
"""

from .dataset import RenderSummary, render_dataset, render_settings
from .settings import RenderError, RenderSettings

__all__ = ["RenderError", "RenderSettings", "RenderSummary", "render_dataset", "render_settings"]
