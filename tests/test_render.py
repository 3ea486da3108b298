"""The Blender renderer on real, tiny Cycles renders (96x54 pixels, 4 samples)."""

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from inprocess import load_tool, run_python, run_tool, start_python
from PIL import Image
from pycocotools.coco import COCO
from scenes import RENDER, image_files

from riskmap.classes import load_class_table
from riskmap.data import exr
from riskmap.data.coco_builder import coco_image_root
from riskmap.render import RenderError, render_dataset
from riskmap.render.dataset import layout_dir, stem_of
from riskmap.render.visibility import index_stats

W, H = 96, 54
TINY = ["--resolution", f"{W}x{H}", "--samples", "4", "--no-progress"]
BUILTIN = ["--num-images", "4", "--images-per-layout", "2", "--seed", "3",
           "--min-objects", "2", "--min-coverage", "0.1", *TINY]


@pytest.fixture(scope="module")
def builtin_raw(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("render") / "raw"
    run_python(RENDER, "--out", out, *BUILTIN, check=True)
    return out


def test_builtin_outputs(builtin_raw):
    files = image_files(builtin_raw)
    assert sorted(files) == [stem_of(k, 4) for k in range(4)]
    assert sorted(p.name for p in builtin_raw.iterdir()) == ["layout_0000", "layout_0001"]
    for stem, raw in files.items():
        mapping = json.loads((raw / "scene.json").read_text())["instances"]
        png = Image.open(raw / "images" / f"{stem}.png")
        assert png.size == (W, H) and png.mode == "RGB"
        assert np.asarray(png).std() > 1.0  # a lit image, not a flat colour
        chans = exr.read_channels(raw / "index" / f"{stem}.exr")
        assert list(chans) == ["index"] and chans["index"].dtype == np.float32
        index = exr.read_index(raw / "index" / f"{stem}.exr")
        assert index.shape == (H, W)
        assert set(np.unique(index)) - {0} <= {int(k) for k in mapping}
        depth = exr.read_depth(raw / "depth" / f"{stem}.exr")
        assert depth.shape == (H, W) and depth.dtype == np.float32
        hit = np.isfinite(depth)
        assert hit[index > 0].all() and (depth[hit] > 0).all() and (depth[hit] < 100).all()
        cam = json.loads((raw / "cameras" / f"{stem}.json").read_text())
        assert (cam["width"], cam["height"]) == (W, H)
        K = np.array(cam["K"])
        assert K.shape == (3, 3) and K[0, 2] == W / 2 and K[1, 2] == H / 2 and K[2, 2] == 1
        pose = np.array(cam["world_from_camera"])
        R = pose[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.isclose(np.linalg.det(R), 1)
        assert np.allclose(pose[3], [0, 0, 0, 1])
        assert 0.3 <= pose[2, 3] <= 1.5  # robot camera heights of the built-in scene
        # the rules hold on the written index image
        n, cov = index_stats(index)
        assert n >= 2 and cov >= 0.1


def test_builtin_output_builds_coco_for_all_groupings(builtin_raw, tmp_path):
    out = tmp_path / "coco"
    p = run_tool("tools/build_coco.py", "--src", builtin_raw, "--out", out, "--split", "2,1,1",
                 "--seed", "0", "--workers", "1", "--min-area", "1")
    assert p.returncode == 0, p.stderr[-3000:]
    table = load_class_table()
    for grouping in ("individual", "type", "safety"):
        total = 0
        for split in ("train", "val", "test"):
            ann = out / "annotations" / f"{grouping}_{split}.json"
            coco = COCO(str(ann))
            names = [c["name"] for c in sorted(coco.dataset["categories"], key=lambda c: c["id"])]
            assert names == list(table.grouping(grouping).classes)
            for img in coco.dataset["images"]:
                assert (img["width"], img["height"]) == (W, H)
                assert (coco_image_root(ann) / img["file_name"]).is_file()
            total += len(coco.dataset["annotations"])
        assert total > 0, grouping


def test_every_class_appears_over_layouts():
    import bpy

    from riskmap.render.annotations import annotate
    from riskmap.render.engine import reset_blender
    from riskmap.render.layout import build_factory

    seen = set()
    for layout in range(2):
        reset_blender()
        scene, cam, info = build_factory(np.random.default_rng([0, layout, 1]))
        instances = annotate(scene, skip={cam.name})
        seen |= {v["category"] for v in instances.values()}
        assert sorted(info["objects_per_class"]) == sorted(
            {v["category"] for v in instances.values()})
        cartons = [o for o in scene.objects if o.get("category") == "carton"]
        # repeated objects share mesh data-blocks
        assert len({o.data.name for o in cartons}) < len(cartons) / 4
        assert all(bpy.data.objects[v["object"]].pass_index == int(k)
                   for k, v in instances.items())
    assert seen == set(load_class_table().individual_classes)


def test_people_per_layout(tmp_path):
    from riskmap.render.engine import reset_blender
    from riskmap.render.layout import build_factory

    # (0, 0): only the one person that every layout gets when it lacks the class
    for people, expected in (((0, 0), 1), ((9, 9), 9)):
        reset_blender()
        _, _, info = build_factory(np.random.default_rng([0, 0, 1]), people=people)
        assert info["objects_per_class"]["human"] == expected, people
    p = run_python(RENDER, "--out", tmp_path / "raw", "--people", "5,2", *TINY)
    assert p.returncode == 2 and "--people needs 0 <= MIN <= MAX" in p.stderr
    assert not (tmp_path / "raw").exists()


def test_denoise_prefilter_reaches_cycles(tmp_path, monkeypatch):
    import bpy

    from riskmap.render.engine import configure_render, reset_blender
    from riskmap.render.settings import RenderSettings

    reset_blender()
    scene = bpy.context.scene
    for prefilter in ("FAST", "NONE", "ACCURATE"):
        s = RenderSettings(out=tmp_path, denoise=True, denoise_prefilter=prefilter)
        configure_render(scene, s, builtin=True)
        assert scene.cycles.use_denoising and scene.cycles.denoising_prefilter == prefilter
    with pytest.raises(RenderError, match="--denoise-prefilter must be one of"):
        RenderSettings(out=tmp_path, denoise_prefilter="fast")
    # the CLI option reaches the settings (its render stopped before Blender starts)
    tool = load_tool(RENDER)
    seen = []

    def stop(settings):
        seen.append(settings.denoise_prefilter)
        raise RenderError("stopped by the test")

    monkeypatch.setattr(tool, "render_settings", stop)
    for argv, want in (([], "ACCURATE"), (["--denoise-prefilter", "FAST"], "FAST")):
        assert tool.main(["--out", str(tmp_path / "cli"), "--denoise", *argv]) == 2
        assert seen.pop() == want
    p = run_python(RENDER, "--out", tmp_path / "cli", "--denoise-prefilter", "fast")
    assert p.returncode == 2 and "invalid choice: 'fast'" in p.stderr


def test_unsatisfiable_rules_fail_clearly(tmp_path):
    with pytest.raises(RenderError, match=r"built-in factory scene.*--min-objects"):
        render_dataset(tmp_path / "a", num_images=1, resolution=(W, H), samples=4,
                       min_objects=100000, max_attempts=3, progress=False)
    assert not list((tmp_path / "a").rglob("*.png"))
    p = run_python(RENDER, "--out", tmp_path / "b", "--num-images", "1", "--min-coverage", "1.0",
                   "--max-attempts", "3", *TINY)
    assert p.returncode != 0 and "--min-coverage" in p.stderr and "factory" in p.stderr


# -- a user scene made with bpy --------------------------------------------------------------

CORNER = {(-2.0, -1.0), (-1.5, -1.0), (-2.0, -0.5), (-1.5, -0.5)}
WALL_X = 6.0


def make_user_scene(path: Path, crate_category: str = "carton") -> dict:
    """A room: floor and wall (background), categorised objects, a 'human' collection, a
    camera mesh whose vertices of weight >= 0.5 all lie in one corner. Returns the expected
    mapping object -> category."""
    import bpy  # noqa: I001  (bpy first: it makes bmesh importable)
    import bmesh

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene

    def box(name, loc, size, coll=None):
        me = bpy.data.meshes.new(name)
        bm = bmesh.new()
        bmesh.ops.create_cube(bm, size=1.0)
        bm.to_mesh(me)
        bm.free()
        ob = bpy.data.objects.new(name, me)
        (coll or scene.collection).objects.link(ob)
        ob.location, ob.scale = loc, size
        return ob

    box("floor", (2, 0, -0.05), (20, 20, 0.1))
    box("wall", (WALL_X + 0.05, 0, 2), (0.1, 20, 4))
    crate = box("crate", (4.5, -1.0, 0.5), (1, 1, 1))
    crate["category"] = crate_category
    lid = box("crate_lid", (0, 0, 0.55), (1.05, 1.05, 0.1))
    lid.parent = crate  # a part: no category of its own, takes the crate's index
    pallet = box("pallet", (4.0, 0.5, 0.07), (1.2, 0.8, 0.144))
    pallet["category"] = "europallet"
    people = bpy.data.collections.new("human")
    scene.collection.children.link(people)
    box("worker_a", (5.0, -2.5, 0.9), (0.4, 0.3, 1.8), people)
    box("worker_b", (5.2, 1.8, 0.85), (0.4, 0.3, 1.7), people)
    box("pillar", (5.5, 3.5, 2), (0.3, 0.3, 4))  # background
    sun = bpy.data.lights.new("sun", "SUN")
    sun.energy = 3.0
    sun_ob = bpy.data.objects.new("sun", sun)
    scene.collection.objects.link(sun_ob)
    sun_ob.rotation_euler = (0.6, 0.3, 0.0)
    world = bpy.data.worlds.new("world")
    scene.world = world
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.5
    verts = [(x, y, 1.0) for x in np.arange(-2.0, 0.01, 0.5) for y in np.arange(-1.0, 1.01, 0.5)]
    me = bpy.data.meshes.new("robot_paths")
    me.from_pydata(verts, [], [])
    paths = bpy.data.objects.new("robot_paths", me)
    scene.collection.objects.link(paths)
    vg = paths.vertex_groups.new(name="camera")
    for i, (x, y, _) in enumerate(verts):
        vg.add([i], 0.8 if (x, y) in CORNER else 0.3, "REPLACE")
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return {"crate": crate_category, "pallet": "europallet", "worker_a": "human",
            "worker_b": "human"}


@pytest.fixture(scope="module")
def user_blend(tmp_path_factory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("scene") / "room.blend"
    return path, make_user_scene(path)


def test_user_scene_mapping_positions_and_planar_depth(user_blend, tmp_path):
    blend, expected = user_blend
    out = tmp_path / "raw"
    run_python(RENDER, "--out", out, "--scene", blend, "--num-images", "3", "--yaw", "0,0",
               "--pitch", "0,0", "--roll", "0,0", "--min-objects", "2", "--min-coverage", "0.05",
               *TINY, check=True)
    raw = layout_dir(out, 0)
    record = json.loads((raw / "scene.json").read_text())
    assert record["camera_mesh"] == "robot_paths" and record["camera_positions"] == 4
    got = {v["object"]: v["category"] for v in record["instances"].values()}
    assert got == expected
    crate_index = next(int(k) for k, v in record["instances"].items() if v["object"] == "crate")
    for k in range(3):
        stem = stem_of(k, 3)
        cam = json.loads((raw / "cameras" / f"{stem}.json").read_text())
        pose = np.array(cam["world_from_camera"])
        x, y, z = pose[:3, 3]
        assert (round(x, 3), round(y, 3)) in CORNER and np.isclose(z, 1.0)
        assert np.allclose(pose[:3, 2], [1, 0, 0], atol=1e-9)  # optical axis along +x
        index = exr.read_index(raw / "index" / f"{stem}.exr")
        depth = exr.read_depth(raw / "depth" / f"{stem}.exr")
        assert set(np.unique(index)) - {0} <= {int(i) for i in record["instances"]}
        assert crate_index in index  # the crate and its lid
        # planar depth: the wall facing the camera has one depth over the whole image
        upper = slice(0, H // 2)  # above the camera's horizon: no floor
        wall = (index[upper] == 0) & np.isfinite(depth[upper])
        wall &= depth[upper] > WALL_X - x - 0.05
        assert wall[:, 0].any() and wall[:, -1].any()
        assert np.allclose(depth[upper][wall], WALL_X - x, atol=2e-3)


def test_hdri_world_and_no_hit_depth(user_blend, tmp_path):
    hdri = tmp_path / "red_sky.exr"
    sky = np.ones((16, 32), np.float32)
    exr.write_exr(hdri, {"R": sky, "G": 0.05 * sky, "B": 0.05 * sky})
    out = tmp_path / "raw"
    run_python(RENDER, "--out", out, "--scene", user_blend[0], "--hdri", hdri, "--num-images", "1",
               "--yaw", "0,0", "--pitch", "15,15", "--roll", "0,0", "--min-objects", "1",
               "--min-coverage", "0.01", *TINY, check=True)
    raw = layout_dir(out, 0)
    depth = exr.read_depth(raw / "depth" / f"{stem_of(0, 1)}.exr")
    rgb = np.asarray(Image.open(raw / "images" / f"{stem_of(0, 1)}.png"), np.float32)
    sky_px = np.isinf(depth)
    assert sky_px[0].all() and not sky_px[-1].any()  # above the wall: no hit, depth inf
    top = rgb[:2].reshape(-1, 3)  # sky only (edge pixels mix in the wall)
    assert (top[:, 0] > 1.5 * top[:, 2] + 20).all()  # the red HDRI shows


def test_camera_positions_threshold_and_parts(user_blend):
    import bpy

    from riskmap.render.annotations import annotate
    from riskmap.render.cameras import camera_positions

    bpy.ops.wm.open_mainfile(filepath=str(user_blend[0]))
    annotate(bpy.context.scene, skip={"robot_paths"})
    objs = bpy.data.objects
    assert objs["crate_lid"].pass_index == objs["crate"].pass_index > 0
    assert objs["pillar"].pass_index == objs["wall"].pass_index == 0
    obj = objs["robot_paths"]
    pos = camera_positions(obj, "camera", 0.5)
    assert {(round(x, 3), round(y, 3)) for x, y, _ in pos} == CORNER and len(pos) == 4
    assert len(camera_positions(obj, "camera", 0.25)) == 25
    with pytest.raises(RenderError, match="no vertex of group 'camera' has weight >= 0.9"):
        camera_positions(obj, "camera", 0.9)


def test_user_scene_errors(tmp_path):
    bad = tmp_path / "bad.blend"
    make_user_scene(bad, crate_category="forklift")
    with pytest.raises(RenderError, match=r"'forklift'.*object 'crate'.*lift truck"):
        render_dataset(tmp_path / "a", num_images=1, resolution=(W, H), samples=4, scene=bad,
                       progress=False)
    with pytest.raises(RenderError, match="no object named 'nope'"):
        render_dataset(tmp_path / "b", num_images=1, resolution=(W, H), samples=4, scene=bad,
                       camera_mesh="nope", progress=False)
    good = tmp_path / "good.blend"
    make_user_scene(good)
    with pytest.raises(RenderError, match=r"scene .*good\.blend.*--min-coverage"):
        render_dataset(tmp_path / "c", num_images=1, resolution=(W, H), samples=4, scene=good,
                       min_coverage=1.0, max_attempts=2, progress=False)
    assert not list((tmp_path / "c").rglob("*.png"))


# -- determinism, resuming, shards -------------------------------------------------------------

def assert_same_images(a: Path, b: Path, stems) -> None:
    for stem in stems:
        ra, rb = image_files(a)[stem], image_files(b)[stem]
        assert ra.name == rb.name
        assert json.loads((ra / "scene.json").read_text()) == json.loads(
            (rb / "scene.json").read_text())
        assert json.loads((ra / "cameras" / f"{stem}.json").read_text()) == json.loads(
            (rb / "cameras" / f"{stem}.json").read_text())
        assert np.array_equal(exr.read_index(ra / "index" / f"{stem}.exr"),
                              exr.read_index(rb / "index" / f"{stem}.exr"))


def test_interrupted_render_resumes_and_is_deterministic(builtin_raw, tmp_path):
    out = tmp_path / "raw"
    proc = start_python(RENDER, "--out", out, *BUILTIN, stdout=subprocess.DEVNULL,
                        stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.time() + 300
    while not image_files(out) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = image_files(out)
    assert 1 <= len(done) < 4, "the render was not interrupted in the middle"
    stamps = {}
    for stem, raw in done.items():
        for sub, ext in (("images", "png"), ("index", "exr"), ("depth", "exr"),
                         ("cameras", "json")):
            st = (raw / sub / f"{stem}.{ext}").stat()
            stamps[(stem, sub)] = (st.st_ino, st.st_mtime_ns)
    p = run_python(RENDER, "--out", out, *BUILTIN, check=True)
    assert f"({len(done)} already complete)" in p.stdout
    for (stem, sub), stamp in stamps.items():
        ext = "json" if sub == "cameras" else "png" if sub == "images" else "exr"
        st = (done[stem] / sub / f"{stem}.{ext}").stat()
        assert (st.st_ino, st.st_mtime_ns) == stamp, f"{stem} {sub} was rewritten"
    assert sorted(image_files(out)) == sorted(image_files(builtin_raw))
    assert_same_images(builtin_raw, out, sorted(image_files(builtin_raw)))


def test_shards_split_without_overlap(builtin_raw, tmp_path):
    got = []
    for i in range(2):
        run_python(RENDER, "--out", tmp_path / f"shard{i}", *BUILTIN, "--shard", f"{i}/2",
                   check=True)
        got.append(set(image_files(tmp_path / f"shard{i}")))
    assert got[0].isdisjoint(got[1])
    assert got[0] | got[1] == set(image_files(builtin_raw))
    assert got[0] == {stem_of(0, 4), stem_of(2, 4)}
    for i in range(2):
        assert_same_images(builtin_raw, tmp_path / f"shard{i}", sorted(got[i]))
