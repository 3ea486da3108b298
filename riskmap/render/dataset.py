"""The render loop: layouts, camera poses, view checks, and the raw-format files per image."""

from __future__ import annotations

import json
import math
import os
import resource
import shutil
import socket
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from riskmap.data import exr
from riskmap.render import cameras, engine
from riskmap.render.annotations import annotate
from riskmap.render.scenarios import plan_scenario, scenario_request
from riskmap.render.sequence import CAMERA_PITCH_DEG, SequencePlan, plan_sequence
from riskmap.render.settings import RenderError, RenderSettings
from riskmap.render.user_scene import load_user_scene
from riskmap.render.visibility import index_stats, ray_grid_stats
from riskmap.utils.atomic import write_json

SUBDIRS = ("images", "index", "depth", "cameras")


def layout_dir(out: Path, layout: int) -> Path:
    return Path(out) / f"layout_{layout:04d}"


def stem_of(image: int, num_images: int) -> str:
    """Globally unique stem of image number ``image`` (zero-padded, at least 6 digits)."""
    return f"{image:0{max(6, len(str(num_images - 1)))}d}"


def image_paths(raw: Path, stem: str) -> dict[str, Path]:
    return {
        "images": raw / "images" / f"{stem}.png",
        "index": raw / "index" / f"{stem}.exr",
        "depth": raw / "depth" / f"{stem}.exr",
        "cameras": raw / "cameras" / f"{stem}.json",
    }


def is_complete(raw: Path, stem: str) -> bool:
    """An image is complete when all four of its files exist."""
    return all(p.is_file() for p in image_paths(raw, stem).values())


def rss_mib() -> float:
    """Current resident memory of this process in MiB (Linux /proc, else peak RSS)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


@dataclass
class RenderSummary:
    """What one call rendered: image numbers, wall and CPU (all threads) seconds per rendered
    image (layout set-up excluded), resident memory in MiB after each image."""

    rendered: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    layouts: list[int] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)
    cpu_seconds: list[float] = field(default_factory=list)
    rss_mib: list[float] = field(default_factory=list)
    attempts: list[int] = field(default_factory=list)
    # sequences: layout -> (scenario or None, share of its frames with a person in view
    # within 6 m), of the layouts this call prepared
    drives: dict[int, tuple[str | None, float]] = field(default_factory=dict)

    @property
    def seconds_per_image(self) -> float:
        return float(np.mean(self.seconds)) if self.seconds else float("nan")


@dataclass
class Layout:
    """One prepared layout in Blender: the scene, its camera and its valid positions."""

    number: int
    scene: object
    camera: object
    sampler: cameras.PoseSampler
    record: dict
    where: str
    sequence: SequencePlan | None = None


def prepare_layout(settings: RenderSettings, number: int) -> Layout:
    import bpy

    engine.reset_blender()
    layout_rng = np.random.default_rng([settings.seed, number])
    if settings.distractors:
        # bpy modules: imported here so that importing this module starts no Blender work
        from riskmap.render.distractors import build_distractor_hall

        scene, cam_mesh, info = build_distractor_hall(
            np.random.default_rng([settings.seed, number, 1]), settings.camera_group)
        where = f"built-in distractor hall (seed {settings.seed}, layout {number})"
        source = "distractors"
    elif settings.scene is None:
        from riskmap.render.layout import build_factory

        drive = (scenario_request(settings.scenarios[number], settings.seed, number)
                 if settings.scenarios else None)
        scene, cam_mesh, info = build_factory(
            np.random.default_rng([settings.seed, number, 1]), settings.camera_group,
            tuple(settings.people), drive=drive,
        )
        where = f"built-in factory scene (seed {settings.seed}, layout {number})"
        source = "factory"
    else:
        scene, cam_mesh = load_user_scene(settings.scene, settings.camera_mesh,
                                          settings.camera_group)
        where = f"scene {settings.scene}"
        source = settings.scene.name
        info = {}
    builtin = settings.scene is None
    engine.configure_render(scene, settings, builtin)
    engine.set_world(scene, settings.hdri, settings.hdri_strength,
                     np.random.default_rng([settings.seed, number, 2]), builtin)
    instances = annotate(scene, where=where, skip={cam_mesh.name})
    cam_data = bpy.data.cameras.new("riskmap_camera")
    cam = bpy.data.objects.new("riskmap_camera", cam_data)
    scene.collection.objects.link(cam)
    scene.camera = cam
    bpy.context.view_layer.update()
    positions = cameras.camera_positions(cam_mesh, settings.camera_group,
                                         settings.camera_threshold)
    # a scenario layout's floor and figures: for the plan, not for scene.json
    drive_floor, drive_people = info.pop("drive_floor", None), info.pop("drive_people", None)
    record = {
        "instances": instances,
        "layout": number,
        "seed": settings.seed,
        "source": source,
        "camera_mesh": cam_mesh.name,
        "camera_positions": len(positions),
        "camera_threshold": settings.camera_threshold,
        **info,
    }
    sampler = cameras.PoseSampler(positions, settings, layout_rng)
    plan = None
    if settings.sequence:
        plan = _plan_sequence(settings, number, positions, record, where, drive_floor,
                              drive_people)
    return Layout(number, scene, cam, sampler, record, where, plan)


def _plan_sequence(settings: RenderSettings, number: int, positions: np.ndarray,
                   record: dict, where: str, floor=None, figures=None) -> SequencePlan:
    """Plan the sequence (or scenario drive, on ``floor`` with the ``figures``' object
    names) of a built layout, put its people where they are at frame 0, facing where they
    walk, and add their per-frame records to ``record`` (``people``)."""
    import bpy

    s = settings
    if s.scenarios:
        index = {v["object"]: int(k) for k, v in record["instances"].items()}
        plan = plan_scenario(s.scenarios[number], floor, s.frames_per_drive, s.fps,
                             s.robot_speed, np.random.default_rng([s.seed, number, 4, 2]),
                             [(index[name], name) for name in figures], s.focal_mm,
                             s.sensor_mm, where=where)
    else:
        people = [(int(k), v["object"], np.array(bpy.data.objects[v["object"]].location, float))
                  for k, v in record["instances"].items() if v["category"] == "human"]
        plan = plan_sequence(s, number, positions, record["hall_m"][:2], people)
    _place_people(plan, 0.0)
    record["people"] = plan.people_record(sequence_stems(s, number))
    return plan


def _place_people(plan: SequencePlan, t: float) -> None:
    """Move and turn the people's Blender objects to their state at ``t`` s (a figure's
    forward is its local +x)."""
    import bpy

    for p in plan.people:
        position, yaw, _ = p.state(t)
        obj = bpy.data.objects[p.object]
        obj.location = [float(c) for c in position]
        obj.rotation_euler = (0.0, 0.0, yaw)


def sequence_stems(settings: RenderSettings, layout: int = 0) -> list[str]:
    """The stems of all frames of a sequence (of drive ``layout`` of a scenario render),
    frame 0 first."""
    first = layout * settings.images_per_layout if settings.scenarios else 0
    return [stem_of(k, settings.num_images)
            for k in range(first, first + settings.frames_per_drive)]


def _read_json(path: Path):
    """The JSON content of ``path``, or None when it is missing or not JSON."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _write_scene_json(raw: Path, record: dict) -> None:
    path = raw / "scene.json"
    old = _read_json(path) if path.is_file() else None
    if old == json.loads(json.dumps(record)):
        return
    if old is not None and (old.get("instances") != record["instances"]
                            or old.get("people") != record.get("people")):
        raise RenderError(
            f"{path} holds a different layout (another seed, scene or class table?)"
            + (" or sequence (other --sequence, --scenario, --fps, --speed or --num-images?)"
               if "people" in old or "people" in record else "")
            + "; render into a new --out folder or delete this one"
        )
    write_json(path, record, indent=1, sort_keys=True)


# Keys sequence.json gained after its first version: a file without them (an older render
# of the same sequence) is brought up to date, not refused.
_ADDED_KEYS = ("people_in_view_6m",)
_ADDED_PATH_KEYS = ("samples_xy", "spacing_m")


def _without_added(record: dict) -> dict:
    out = {k: v for k, v in record.items() if k not in _ADDED_KEYS}
    if isinstance(out.get("path"), dict):
        out["path"] = {k: v for k, v in out["path"].items() if k not in _ADDED_PATH_KEYS}
    return out


def _write_sequence_json(raw: Path, record: dict) -> None:
    """``sequence.json`` of a sequence; shards write the same content, so an equal file stays."""
    path = raw / "sequence.json"
    old = _read_json(path) if path.is_file() else None
    new = json.loads(json.dumps(record))
    if old == new:
        return
    if old is not None and (not isinstance(old, dict)
                            or _without_added(old) != _without_added(new)):
        raise RenderError(f"{path} holds another sequence (other --scenario, --fps, --speed "
                          "or --num-images?); render into a new --out folder or delete this "
                          "one")
    write_json(path, record, indent=1, sort_keys=True)


def _write_image(raw: Path, stem: str, png: Path, index: np.ndarray, depth: np.ndarray,
                 camera: dict) -> None:
    """Write the four files of one rendered image (the PNG is moved from its temp path)."""
    paths = image_paths(raw, stem)
    for p in paths.values():
        p.parent.mkdir(parents=True, exist_ok=True)
    exr.write_exr(paths["index"], {"index": index.astype(np.float32)})
    exr.write_exr(paths["depth"], {"depth": depth})
    write_json(paths["cameras"], camera, indent=1, sort_keys=True)
    # Blender wrote the PNG into a temp folder inside the output (same file system), so a
    # rename puts it in place atomically; a temp name inside images/ would look like a render.
    os.replace(png, paths["images"])


def render_image(settings: RenderSettings, lay: Layout, image: int, raw: Path,
                  tmp_dir: Path, index_check: bool = True) -> int:
    """Render and write one image; return the number of attempts it took.

    ``index_check=False`` keeps the first pose that passes the ray-grid check without
    checking the rendered index against the rules (renders of a crop of the frame, whose
    index shows only part of it, keep the pose of the full frame that way).
    """
    import bpy

    s = settings
    j = image - lay.number * s.images_per_layout
    rng = np.random.default_rng([s.seed, lay.number, image])
    K = cameras.intrinsics(s)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    best = (-1, -1.0)
    stem = stem_of(image, s.num_images)
    for attempt in range(s.max_attempts):
        vertex, pos, (yaw, pitch, roll) = lay.sampler.draw(j, attempt, rng)
        pose = cameras.world_from_camera(pos, yaw, pitch, roll)
        n, cov = ray_grid_stats(lay.scene, depsgraph, pose, K, s.width, s.height, s.check_grid)
        best = max(best, (n, cov))
        if n < s.min_objects or cov < s.min_coverage:
            continue
        cameras.apply_to_blender_camera(lay.camera, s, pose)
        png, index, depth = engine.render(lay.scene, tmp_dir)
        n, cov = index_stats(index)
        if index_check and (n < s.min_objects or cov < s.min_coverage):
            png.unlink()
            continue
        camera = cameras.camera_record(
            s, pose, layout=lay.number, vertex=vertex, position=[float(v) for v in pos],
            yaw_deg=yaw, pitch_deg=pitch, roll_deg=roll, attempts=attempt + 1,
            visible_objects=n, coverage=cov)
        _write_image(raw, stem, png, index, depth, camera)
        return attempt + 1
    raise RenderError(
        f"{lay.where}: image {stem}: none of {s.max_attempts} camera poses shows >= "
        f"{s.min_objects} annotated objects (--min-objects) covering >= {s.min_coverage:.0%} "
        f"of the image (--min-coverage); the best had {max(best[0], 0)} objects and "
        f"{max(best[1], 0):.1%}. Lower the rules, paint camera positions that face annotated "
        "objects, widen the angle intervals or raise --max-attempts"
    )


def render_frame(settings: RenderSettings, lay: Layout, image: int, raw: Path,
                 tmp_dir: Path) -> int:
    """Render and write image ``image`` of a sequence, frame k of its drive; return 1 (one
    attempt).

    People stand (and face) where their walks put them at t = k / fps and the camera rides
    on the robot, whatever frame was rendered before, so frames may be rendered in any
    order. The view rules (--min-objects, --min-coverage) do not apply: the path fixes the
    pose.
    """
    plan = lay.sequence
    # frame within the drive: scenario drives start a layout each, a plain sequence is one
    frame = image - (lay.number * settings.images_per_layout if settings.scenarios else 0)
    t = plan.time(frame)
    _place_people(plan, t)
    pose = plan.camera_pose(frame)
    cameras.apply_to_blender_camera(lay.camera, settings, pose)
    png, index, depth = engine.render(lay.scene, tmp_dir)
    n, cov = index_stats(index)
    x, y, yaw = plan.robot(frame)
    _, _, z = pose[:3, 3]
    camera = cameras.camera_record(
        settings, pose, layout=lay.number, frame=frame, t=t, position=[x, y, float(z)],
        yaw_deg=math.degrees(yaw), pitch_deg=CAMERA_PITCH_DEG, roll_deg=0.0,
        robot={"x": x, "y": y, "yaw": yaw}, visible_objects=n, coverage=cov)
    _write_image(raw, stem_of(image, settings.num_images), png, index, depth, camera)
    return 1


def _tmp_prefix() -> str:
    return f".render_tmp_{socket.gethostname()}_"


def _remove_stale_tmp_dirs(out: Path) -> None:
    """Delete temp folders that killed renders on this host left behind (their pid is gone)."""
    for d in out.glob(f"{_tmp_prefix()}*_*"):
        try:
            pid = int(d.name[len(_tmp_prefix()):].split("_")[0])
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(d, ignore_errors=True)
        except (ValueError, PermissionError):
            continue


def render_settings(settings: RenderSettings,
                    on_image: Callable[[str, int, float], None] | None = None) -> RenderSummary:
    """Render this shard's images of the dataset described by ``settings``; resumable.

    ``on_image(stem, layout, seconds)`` is called after each image is written (a job's log).
    """
    s = settings
    summary = RenderSummary()
    mine = s.shard_images()
    by_layout: dict[int, list[int]] = {}
    for k in mine:
        by_layout.setdefault(s.layout_of(k), []).append(k)
    s.out.mkdir(parents=True, exist_ok=True)
    _remove_stale_tmp_dirs(s.out)
    tmp_dir = Path(tempfile.mkdtemp(prefix=f"{_tmp_prefix()}{os.getpid()}_", dir=s.out))
    bar = tqdm(total=len(mine), unit="img", disable=not s.progress, desc="render",
               dynamic_ncols=True)
    try:
        for number, images in by_layout.items():
            raw = layout_dir(s.out, number)
            todo = [k for k in images if not is_complete(raw, stem_of(k, s.num_images))]
            summary.skipped += [k for k in images if k not in todo]
            bar.update(len(images) - len(todo))
            if not todo:
                continue
            lay = prepare_layout(s, number)
            _write_scene_json(raw, lay.record)
            if lay.sequence is not None:
                record = lay.sequence.sequence_record(sequence_stems(s, number), number, s.seed)
                _write_sequence_json(raw, record)
                summary.drives[number] = (lay.sequence.scenario, record["people_in_view_6m"])
            render = render_frame if s.sequence else render_image
            summary.layouts.append(number)
            for k in todo:
                t0, c0 = time.perf_counter(), time.process_time()
                summary.attempts.append(render(s, lay, k, raw, tmp_dir))
                summary.seconds.append(time.perf_counter() - t0)
                summary.cpu_seconds.append(time.process_time() - c0)
                summary.rendered.append(k)
                summary.rss_mib.append(rss_mib())
                if on_image is not None:
                    on_image(stem_of(k, s.num_images), number, summary.seconds[-1])
                bar.set_postfix(s_per_img=f"{summary.seconds[-1]:.2f}",
                                layout=number, rss_mib=f"{summary.rss_mib[-1]:.0f}")
                bar.update(1)
    finally:
        bar.close()
        shutil.rmtree(tmp_dir, ignore_errors=True)
    return summary


def render_dataset(out, num_images: int = 100, resolution: tuple[int, int] = (1280, 720),
                   samples: int = 600, denoise: bool = False, seed: int = 0,
                   **options) -> RenderSummary:
    """Render ``num_images`` annotated images into ``out/layout_NNNN/`` (the raw format).

    ``resolution`` is (width, height) in pixels; ``options`` are further
    :class:`RenderSettings` fields (``scene``, ``images_per_layout``, ``min_objects``,
    ``shard`` ...). Complete images already in ``out`` are skipped. Scenario drives
    (``sequence=True, scenarios=(...)``): ``num_images`` counts the frames of all drives,
    frames per drive times the number of scenarios.
    """
    w, h = resolution
    settings = RenderSettings(out=Path(out), num_images=num_images, width=w, height=h,
                              samples=samples, denoise=denoise, seed=seed, **options)
    return render_settings(settings)
