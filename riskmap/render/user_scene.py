"""Loading a user's .blend scene: its annotated objects and its weight-painted camera mesh."""

from __future__ import annotations

from pathlib import Path

from riskmap.render.settings import RenderError


def load_user_scene(path: Path, camera_mesh: str | None, group: str = "camera"):
    """Open ``path`` as the current file; return (scene, camera mesh object).

    The camera mesh is the object named ``camera_mesh`` or, when None, the only mesh object
    with a vertex group named ``group``. It is hidden from the render.
    """
    import bpy

    try:
        bpy.ops.wm.open_mainfile(filepath=str(Path(path).resolve()), load_ui=False)
    except RuntimeError as e:
        raise RenderError(f"--scene {path}: Blender cannot open it ({e})") from None
    scene = bpy.context.scene
    if camera_mesh is not None:
        obj = scene.objects.get(camera_mesh)
        if obj is None:
            raise RenderError(
                f"--scene {path}: no object named {camera_mesh!r} (--camera-mesh) in scene "
                f"{scene.name!r}; mesh objects: "
                + ", ".join(sorted(o.name for o in scene.objects if o.type == "MESH"))
            )
    else:
        found = [o for o in scene.objects if o.type == "MESH" and group in o.vertex_groups]
        if not found:
            raise RenderError(
                f"--scene {path}: no mesh object has a vertex group {group!r}; weight-paint the "
                "camera positions into such a group or name the mesh with --camera-mesh"
            )
        if len(found) > 1:
            raise RenderError(
                f"--scene {path}: several meshes have a vertex group {group!r} ("
                + ", ".join(sorted(o.name for o in found))
                + "); choose one with --camera-mesh"
            )
        obj = found[0]
    obj.hide_render = True
    return scene, obj
