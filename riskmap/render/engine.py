"""Blender set-up: resetting data between layouts, Cycles settings, world lighting, and one
render of an image with its object-index and depth passes."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from riskmap.data import exr
from riskmap.render.settings import RenderError, RenderSettings

# Cycles writes about 1e10 metres where a ray hits nothing.
NO_HIT_DEPTH = 1e9


def reset_blender() -> None:
    """Drop every data-block (scenes, meshes, materials, images) and start an empty file.

    Called before each layout, so memory holds one layout at a time.
    """
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)


def _enable_gpu() -> None:
    import bpy

    prefs = bpy.context.preferences.addons["cycles"].preferences
    for kind in ("OPTIX", "CUDA", "HIP", "METAL", "ONEAPI"):
        try:
            prefs.compute_device_type = kind
        except TypeError:
            continue
        prefs.get_devices()
        devices = [d for d in prefs.devices if d.type == kind]
        if devices:
            for d in prefs.devices:
                d.use = d.type == kind
            return
    raise RenderError("--device GPU: Cycles found no OPTIX/CUDA/HIP/METAL/ONEAPI device; use CPU")


def configure_render(scene, settings: RenderSettings, builtin: bool) -> None:
    """Cycles, resolution, samples, denoising and the index/depth passes for ``scene``."""
    r = scene.render
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y = settings.width, settings.height
    r.resolution_percentage = 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.film_transparent = False
    # Keeps Cycles' scene between the images of one layout: only the camera moves.
    r.use_persistent_data = True
    if settings.threads > 0:
        r.threads_mode, r.threads = "FIXED", settings.threads
    else:
        r.threads_mode = "AUTO"
    c = scene.cycles
    if settings.device == "GPU":
        _enable_gpu()
    c.device = settings.device
    c.samples = settings.samples
    c.use_denoising = settings.denoise
    c.denoising_prefilter = settings.denoise_prefilter
    c.use_adaptive_sampling = True
    if builtin:
        # Few bounces: the hall is diffuse; indirect light beyond two bounces adds little.
        c.max_bounces, c.diffuse_bounces, c.glossy_bounces = 4, 2, 2
        c.transmission_bounces, c.transparent_max_bounces = 2, 4
        scene.view_settings.view_transform = "AgX"
        scene.view_settings.look = "None"
        scene.view_settings.exposure = 0.0
    scene.display_settings.display_device = "sRGB"
    for vl in scene.view_layers:
        vl.use_pass_object_index = True
        vl.use_pass_z = True


def set_world(scene, hdri: Path | None, strength: float, rng=None, builtin: bool = True) -> None:
    """World lighting: the HDRI when given, else (built-in scene) a procedural sky.

    A user scene without ``--hdri`` keeps its own world.
    """
    import bpy

    if hdri is None and not builtin:
        return
    world = bpy.data.worlds.new("riskmap_world")
    scene.world = world
    nt = world.node_tree
    if nt is None:  # older files create worlds without nodes
        world.use_nodes = True
        nt = world.node_tree
    bg = next(n for n in nt.nodes if n.bl_idname == "ShaderNodeBackground")
    if hdri is not None:
        try:
            img = bpy.data.images.load(str(Path(hdri).resolve()), check_existing=True)
        except RuntimeError as e:
            raise RenderError(f"--hdri {hdri}: Blender cannot read it ({e})") from None
        env = nt.nodes.new("ShaderNodeTexEnvironment")
        env.image = img
        nt.links.new(env.outputs["Color"], bg.inputs["Color"])
        bg.inputs["Strength"].default_value = strength
        return
    sky = nt.nodes.new("ShaderNodeTexSky")
    sky.sky_type = "MULTIPLE_SCATTERING"
    if rng is not None:
        sky.sun_elevation = float(np.radians(rng.uniform(15, 60)))
        sky.sun_rotation = float(np.radians(rng.uniform(0, 360)))
    nt.links.new(sky.outputs["Color"], bg.inputs["Color"])
    bg.inputs["Strength"].default_value = 0.3 * strength


def render(scene, tmp_dir: Path) -> tuple[Path, np.ndarray, np.ndarray]:
    """Render ``scene`` once.

    Returns (temporary path of the colour-managed 8-bit sRGB PNG, to be moved into place or
    deleted by the caller; object index (H, W) int64; planar depth (H, W) float32 metres,
    inf = no hit). Cycles' depth pass is already planar (distance along the optical axis).
    """
    import bpy

    bpy.ops.render.render(write_still=False)
    result = bpy.data.images["Render Result"]
    fmt = scene.render.image_settings
    tmp_dir.mkdir(parents=True, exist_ok=True)
    passes = tmp_dir / f"passes{os.getpid()}.exr"
    fmt.media_type = "MULTI_LAYER_IMAGE"
    fmt.file_format = "OPEN_EXR_MULTILAYER"
    fmt.color_depth = "32"
    fmt.exr_codec = "ZIP"
    result.save_render(str(passes), scene=scene)
    index = exr.read_index(passes)
    depth = exr.read_depth(passes)
    passes.unlink()
    fmt.media_type = "IMAGE"
    fmt.file_format = "PNG"
    fmt.color_mode = "RGB"
    fmt.color_depth = "8"
    fmt.compression = 15
    png = tmp_dir / f"image{os.getpid()}.png"
    result.save_render(str(png), scene=scene)
    depth = np.where(depth >= NO_HIT_DEPTH, np.inf, depth).astype(np.float32)
    return png, index, depth
