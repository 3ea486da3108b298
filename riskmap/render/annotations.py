"""Which objects are annotated, their unique pass indices and the ``scene.json`` mapping.

An object's category is its custom property ``category`` or, failing that, the name of a
collection it is in that is an individual class of Table 1 (or, for the procedural
distractors of :mod:`riskmap.render.distractors`, :data:`riskmap.classes.DISTRACTOR`).
Objects without either whose parent chain holds a categorised object are parts of that
nearest ancestor and share its pass index (one instance); all other objects are background
(pass index 0).
"""

from __future__ import annotations

from riskmap.classes import DISTRACTOR, load_class_table
from riskmap.render.settings import RenderError

# Object.pass_index is a signed 16-bit RNA int in Blender.
MAX_PASS_INDEX = 32767
CATEGORY_PROPERTY = "category"


def _own_category(obj, class_names: set[str], table, where: str) -> str | None:
    if CATEGORY_PROPERTY in obj.keys():
        value = obj[CATEGORY_PROPERTY]
        if not isinstance(value, str):
            raise RenderError(
                f"{where}: object {obj.name!r} has a non-text 'category' property {value!r}; "
                "set it to an individual class name"
            )
        if value.strip() == DISTRACTOR:
            return DISTRACTOR
        try:
            table.check_individual(value.strip(), where=f"{where}, object {obj.name!r}")
        except ValueError as e:
            raise RenderError(str(e)) from None
        return value.strip()
    for coll in obj.users_collection:
        if coll.name in class_names:
            return coll.name
    return None


def annotate(scene, where: str = "scene", skip=()) -> dict[str, dict]:
    """Assign pass indices to ``scene``'s objects; return ``{"<index>": {object, category}}``.

    Indices run from 1 in the order of object names (deterministic for a given scene);
    parts get their instance's index, background objects 0. ``skip`` names objects to treat
    as background (e.g. the camera mesh).
    """
    table = load_class_table()
    class_names = set(table.individual_classes)
    objects = sorted(scene.objects, key=lambda o: o.name)
    own = {o.name: _own_category(o, class_names, table, where) for o in objects
           if o.name not in skip and o.type in ("MESH", "CURVE", "SURFACE", "META", "FONT")}
    instances: dict[str, dict] = {}
    index_of: dict[str, int] = {}
    for o in objects:
        cat = own.get(o.name)
        if cat is None:
            continue
        idx = len(index_of) + 1
        if idx > MAX_PASS_INDEX:
            raise RenderError(
                f"{where}: more than {MAX_PASS_INDEX} annotated objects, the limit of Blender's "
                "pass_index; split the scene"
            )
        index_of[o.name] = idx
        instances[str(idx)] = {"object": o.name, "category": cat}
    for o in objects:
        if o.name in index_of:
            o.pass_index = index_of[o.name]
            continue
        o.pass_index = 0
        if o.name in own:  # a renderable object without its own category: maybe a part
            p = o.parent
            while p is not None and p.name not in index_of:
                p = p.parent
            if p is not None:
                o.pass_index = index_of[p.name]
    return instances
