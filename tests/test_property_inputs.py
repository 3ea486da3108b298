"""Property tests of bad input: documents generated from each raw-file schema
(riskmap.data.schemas) with one field broken, malformed costmap parameters, and corrupted
frames. The contract: the loader's own error naming the file and the field; at the command
line one ``error:`` line, exit 2, no traceback and nothing written."""

from __future__ import annotations

import copy
import json
import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from inprocess import run_tool
from scenes import H, W, camera_json, down_camera, write_frame, write_sequence

from riskmap.costmap.geometry import Camera, GeometryError, GridSpec, load_camera
from riskmap.costmap.labels import observe
from riskmap.costmap.params import CostmapParams
from riskmap.costmap.pipeline.frame import costmap_from_frame, detections_from_ground_truth
from riskmap.costmap.types import FrameError
from riskmap.data.schemas import field_path
from riskmap.data.sequence import SequenceError, read_sequence

COSTMAP = "tools/costmap.py"
# Reproducible and quiet: a fixed derandomized search, no example database written.
FAST = dict(derandomize=True, database=None, deadline=None, print_blob=False,
            suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
LIBRARY_EXAMPLES = 150
CLI_EXAMPLES = 30
FRAME_EXAMPLES = 60

NONFINITE = (math.nan, math.inf, -math.inf)
EXTRA_KEYS = ("bogus", "Width", "kk")


# ---------------------------------------------------------------------------- documents

def _get(doc, path):
    for p in path:
        doc = doc[p]
    return doc


def _set(doc, path, value):
    _get(doc, path[:-1])[path[-1]] = value


def _paths(doc, skip=(), at=()):
    """Every (path, value) below ``doc`` (not the root), none under a key of ``skip``."""
    items = (doc.items() if isinstance(doc, dict) else enumerate(doc)
             if isinstance(doc, list) else ())
    for k, v in items:
        if k in skip:
            continue
        yield at + (k,), v
        yield from _paths(v, skip, at + (k,))


def _wrong_types(value):
    """Values of another JSON kind than ``value``: a list for a mapping and the reverse, text
    for a number, a number for a name, true for a number."""
    if isinstance(value, dict):
        return [list(value.values()), "text", 3.5]
    if isinstance(value, list):
        return [{str(i): v for i, v in enumerate(value)}, "text", 3.5]
    if isinstance(value, str):
        return [7, [value], {"name": value}, True]
    return [str(value), [value], {"value": value}, True]


@st.composite
def broken(draw, doc, *, required, closed, ranges=(), skip=()):
    """``(document, field path)``: ``doc`` with one field broken (wrong type, NaN or inf,
    out of range, a required key missing, an unknown key) and the path the error must name."""
    doc = copy.deepcopy(doc)
    paths = list(_paths(doc, skip))
    numbers = [p for p, v in paths if isinstance(v, float)]
    kinds = (["type", "missing", "extra"] + (["nonfinite"] if numbers else [])
             + (["range"] if ranges else []))
    kind = draw(st.sampled_from(kinds))
    if kind == "type":
        path, old = draw(st.sampled_from(paths))
        _set(doc, path, draw(st.sampled_from(_wrong_types(old))))
    elif kind == "nonfinite":
        path = draw(st.sampled_from(numbers))
        _set(doc, path, draw(st.sampled_from(NONFINITE)))
    elif kind == "missing":
        path = draw(st.sampled_from(required))
        del _get(doc, path[:-1])[path[-1]]
    elif kind == "extra":
        path = draw(st.sampled_from(closed)) + (draw(st.sampled_from(EXTRA_KEYS)),)
        _set(doc, path, draw(st.sampled_from([1, "x", [1.0], {"a": 1}])))
    else:
        path, value, named = draw(st.sampled_from(ranges))
        _set(doc, path, value)
        path = named
    return doc, field_path(path)


def _write(path: Path, doc) -> None:
    path.write_text(json.dumps(doc))  # NaN and Infinity as Python's json writes them


# -- the camera file

CAMERA = {**camera_json(down_camera()), "layout": 0, "vertex": 3, "position": [0.0, 0.0, 4.0],
          "yaw_deg": 10.0, "pitch_deg": -90.0, "roll_deg": 0.0, "attempts": 1,
          "visible_objects": 4, "coverage": 0.25}
CAMERA_REQUIRED = [("width",), ("height",), ("K",), ("world_from_camera",)]
_K_SINGULAR = [[80.0, 0.0, 80.0], [160.0, 0.0, 120.0], [0.0, 0.0, 1.0]]
CAMERA_RANGES = [
    (("width",), 0, ("width",)), (("height",), -4, ("height",)),
    (("width",), 10**7, ("width",)),  # an image that would exhaust memory
    (("K", 0, 0), -80.0, ("K",)), (("K", 1, 1), 0.0, ("K",)), (("K",), _K_SINGULAR, ("K",)),
    (("K", 2), [0.0, 0.0, 0.0], ("K",)), (("K", 0), [80.0, 0.0], ("K", 0)),
    (("world_from_camera", 3), [0.0, 0.0, 1.0, 1.0], ("world_from_camera",)),
    (("world_from_camera", 0, 0), 2.0, ("world_from_camera",)),  # not a rotation
    (("world_from_camera", 0, 3), 1e7, ("world_from_camera",)),  # 10 000 km away
    (("coverage",), 1.5, ("coverage",)), (("attempts",), -1, ("attempts",)),
]


@settings(max_examples=LIBRARY_EXAMPLES, **FAST)
@given(case=broken(CAMERA, required=CAMERA_REQUIRED, closed=[()], ranges=CAMERA_RANGES))
def test_broken_camera_file_names_the_field(tmp_path, case):
    doc, where = case
    path = tmp_path / "cam.json"
    _write(path, doc)
    with pytest.raises(GeometryError) as e:
        load_camera(path)
    msg = str(e.value)
    assert f"camera file {path}: {where}:" in msg and "docs/schemas.md" in msg, msg
    assert "\n" not in msg


# -- sequence.json and scene.json's people

@pytest.fixture(scope="module")
def sequence_raw(tmp_path_factory):
    return write_sequence(tmp_path_factory.mktemp("seq") / "layout_0000")


def _sequence_docs(raw: Path) -> tuple[dict, dict]:
    return (json.loads((raw / "sequence.json").read_text()),
            json.loads((raw / "scene.json").read_text()))


def _sequence_cases(raw: Path):
    seq, _ = _sequence_docs(raw)
    required = [("fps",), ("frames",)] + [
        ("frames", k, key) for k in (0, 5) for key in ("stem", "t", "robot")] + [
        ("frames", 3, "robot", key) for key in ("x", "y", "yaw")]
    closed = [(), ("frames", 0), ("frames", 7), ("frames", 2, "robot")]
    ranges = [(("fps",), 0.0, ("fps",)), (("fps",), -10.0, ("fps",)),
              (("frames", 4, "t"), -0.1, ("frames", 4, "t")),
              (("frames", 2, "robot", "x"), 2e4, ("frames", 2, "robot", "x")),
              (("num_frames",), 99, ("num_frames",)),
              (("frames", 1, "world_from_camera", 3, 3), 0.0, ("frames", 1, "world_from_camera")),
              (("frames", 1, "stem"), "", ("frames", 1, "stem"))]
    return broken(seq, required=required, closed=closed, ranges=ranges)


def _scene_cases(raw: Path):
    _, scene = _sequence_docs(raw)
    stem = "000004"
    required = [("instances",), ("instances", "2", "category"), ("people", "3", "object"),
                ("people", "3", "frames")] + [
        ("people", "3", "frames", stem, key) for key in ("position", "velocity", "yaw")]
    closed = [("instances", "1"), ("people", "3"), ("people", "3", "frames", stem)]
    ranges = [(("people", "3", "frames", stem, "position"), [1.0, 2.0],
               ("people", "3", "frames", stem, "position")),
              (("people", "3", "frames", stem, "position", 0), 1e9,
               ("people", "3", "frames", stem, "position", 0)),
              (("instances", "abc"), {"object": "o", "category": "rack"}, ("instances", "abc"))]
    return broken(scene, required=required, closed=closed, ranges=ranges)


@settings(max_examples=LIBRARY_EXAMPLES, **FAST)
@given(data=st.data())
def test_broken_sequence_file_names_the_field(sequence_raw, tmp_path, data):
    doc, where = data.draw(_sequence_cases(sequence_raw))
    raw = tmp_path / "layout_0000"
    if not raw.exists():
        shutil.copytree(sequence_raw, raw)
    _write(raw / "sequence.json", doc)
    with pytest.raises(SequenceError) as e:
        read_sequence(raw)
    msg = str(e.value)
    assert f"sequence.json: {where}:" in msg and "docs/schemas.md" in msg, msg


@settings(max_examples=LIBRARY_EXAMPLES, **FAST)
@given(data=st.data())
def test_broken_scene_file_names_the_field(sequence_raw, tmp_path, data):
    doc, where = data.draw(_scene_cases(sequence_raw))
    raw = tmp_path / "layout_0000"
    if not raw.exists():
        shutil.copytree(sequence_raw, raw)
    _write(raw / "scene.json", doc)
    with pytest.raises(SequenceError) as e:
        read_sequence(raw)
    assert f"scene.json: {where}:" in str(e.value), str(e.value)
    if where.startswith("instances"):  # the single frame's reader of the same file
        with pytest.raises(FrameError, match=f"scene.json: {where.replace('.', '[.]')}:"):
            detections_from_ground_truth(raw / "index" / "000000.exr", raw / "scene.json")


def test_the_unbroken_documents_load(sequence_raw, tmp_path):
    """The generators' starting points are valid: every failure above is the broken field's."""
    _write(tmp_path / "cam.json", CAMERA)
    assert load_camera(tmp_path / "cam.json").width == W
    seq = read_sequence(sequence_raw)
    assert len(seq) == 12 and set(seq.people) == {3}


# ---------------------------------------------------------------------------- command line

@pytest.fixture(scope="module")
def frame_raw(tmp_path_factory):
    raw = tmp_path_factory.mktemp("frame") / "layout_0000"
    write_frame(raw, "000000")
    return raw


def _one_error_line(r, out: Path) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert not out.exists() or not any(out.rglob("*")), sorted(out.rglob("*"))
    return lines[0]


def _scene_of(raw: Path) -> dict:
    return json.loads((raw / "scene.json").read_text())


@settings(max_examples=CLI_EXAMPLES, **FAST)
@given(data=st.data())
def test_cli_broken_camera_or_scene_file_is_one_error_line(frame_raw, data):
    scene = _scene_of(frame_raw)
    which = data.draw(st.sampled_from(["camera", "scene"]))
    if which == "camera":
        name = "cameras/000000.json"
        doc, where = data.draw(broken(camera_json(down_camera()), required=CAMERA_REQUIRED,
                                      closed=[()], ranges=CAMERA_RANGES[:11]))
    else:
        name = "scene.json"
        doc, where = data.draw(broken(scene, required=[("instances",), ("instances", "3",
                                                                      "category")],
                                      closed=[("instances", "1")]))
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "layout_0000"
        shutil.copytree(frame_raw, raw)
        _write(raw / name, doc)
        out = Path(tmp) / "out"
        r = run_tool(COSTMAP, "--ground-truth", raw, "--stem", "000000", "--out", out)
        line = _one_error_line(r, out)
    assert f"{name}: {where}:" in line, line


def _param_paths(d: dict, at=()):
    for k, v in d.items():
        yield at + (k,), v
        if isinstance(v, dict):
            yield from _param_paths(v, at + (k,))


PARAMS = CostmapParams().to_dict()
# Numbers far beyond what a map can hold: each refused by the parameters' size limits.
HUGE = [(("inscribed_radius",), 1e300), (("classes", "human", "inflation_radius"), 1e6),
        (("classic", "inflation_radius"), 1e9), (("social", "track_label_radius"), 1e12),
        (("labels", "dilate_px"), 10**12), (("social", "amplitude"), 1e300)]


@st.composite
def broken_params(draw):
    """The default costmap parameters with one fault: a list for a mapping (or the reverse),
    text for a boolean, a number for a name, NaN, a huge number, an unknown key."""
    doc = copy.deepcopy(PARAMS)
    paths = list(_param_paths(doc))
    kind = draw(st.sampled_from(["list_for_mapping", "mapping_for_list", "text_for_bool",
                                 "number_for_name", "nan", "huge", "unknown_key"]))
    if kind == "list_for_mapping":
        path, value = draw(st.sampled_from([(p, v) for p, v in paths if isinstance(v, dict)]))
        _set(doc, path, list(value.values()))
    elif kind == "mapping_for_list":
        path = draw(st.sampled_from([("plugins",), ("classic_plugins",)]))
        _set(doc, path, {n: 1 for n in _get(doc, path)})
    elif kind == "text_for_bool":
        path = draw(st.sampled_from([p for p, v in paths if isinstance(v, bool)]))
        _set(doc, path, draw(st.sampled_from(["yes", "on", "1", "nope", ""])))
    elif kind == "number_for_name":
        path = draw(st.sampled_from([("social", "human_class"), ("labels", "method"),
                                     ("plugins", 0), ("classic_plugins", 1)]))
        _set(doc, path, draw(st.sampled_from([3, 2.5])))
    elif kind == "nan":
        path = draw(st.sampled_from([p for p, v in paths if isinstance(v, float)]))
        _set(doc, path, math.nan)
    elif kind == "huge":
        path, value = draw(st.sampled_from(HUGE))
        _set(doc, path, value)
    else:
        parent = draw(st.sampled_from([(), ("classes", "static"), ("social",), ("labels",)]))
        _set(doc, parent + ("bogus_key",), 1.0)
    return doc


@settings(max_examples=CLI_EXAMPLES, **FAST)
@given(doc=broken_params())
def test_cli_malformed_params_file_is_one_error_line(frame_raw, doc):
    with tempfile.TemporaryDirectory() as tmp:
        params = Path(tmp) / "params.yaml"
        params.write_text(yaml.safe_dump(doc))
        out = Path(tmp) / "out"
        r = run_tool(COSTMAP, "--ground-truth", frame_raw, "--stem", "000000", "--out", out,
                     "--params", params)
        _one_error_line(r, out)


SET_VALUES = st.sampled_from([
    "inscribed_radius=nan", "inscribed_radius=1e300", "classes.static.inflation_radius=inf",
    "social.enabled=yes", "track_unknown=2", "labels.dilate_px=1.5", "labels.dilate_px=1e12",
    "social.human_class=[1, 2]", "classes=[]", "labels={}", "bogus=1", "labels.method=7",
    "social.amplitude=-1", "min_height=abc", "obstacle_max_range=nan"])


@settings(max_examples=CLI_EXAMPLES, **FAST)
@given(value=SET_VALUES)
def test_cli_bad_set_value_is_one_error_line(frame_raw, tmp_path, value):
    out = tmp_path / "out"
    shutil.rmtree(out, ignore_errors=True)
    r = run_tool(COSTMAP, "--ground-truth", frame_raw, "--stem", "000000", "--out", out,
                 "--set", value)
    _one_error_line(r, out)


@pytest.mark.parametrize("size", [("1e6", "1e6"), ("inf", "5"), ("nan", "5"), ("0", "5")])
def test_cli_map_beyond_the_cell_limit_is_one_error_line(frame_raw, tmp_path, size):
    out = tmp_path / "out"
    r = run_tool(COSTMAP, "--ground-truth", frame_raw, "--stem", "000000", "--out", out,
                 "--size", *size)
    _one_error_line(r, out)


def test_keepout_zone_beyond_the_world_limit_is_refused(frame_raw, tmp_path):
    doc = copy.deepcopy(PARAMS)
    doc["plugins"] = ["obstacle", "inflation", "social", "keepout", "unknown"]
    doc["keepout"] = {"polygons": [[[0, 0], [1e6, 0], [1e6, 1e6]]]}
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    r = run_tool(COSTMAP, "--ground-truth", frame_raw, "--stem", "000000", "--out", out,
                 "--params", params)
    assert "polygons[0]" in _one_error_line(r, out)


# ---------------------------------------------------------------------------- frames

CAM = down_camera()


@st.composite
def corrupt_depth(draw):
    """A depth image without a single reading, of another size than the camera's, not 2D,
    or not real numbers."""
    kind = draw(st.sampled_from(["no_reading", "size", "ndim", "dtype"]))
    if kind == "no_reading":
        bad = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0, -1e30])
        cells = draw(st.lists(bad, min_size=1, max_size=6))
        return np.resize(np.array(cells, np.float32), (H, W))
    if kind == "size":
        dh, dw = draw(st.sampled_from([(1, 0), (0, -1), (-H + 1, 0), (H, W), (0, 3)]))
        return np.full((H + dh, W + dw), 2.0, np.float32)
    if kind == "ndim":
        shape = draw(st.sampled_from([(H, W, 1), (H * W,), (2, H, W), ()]))
        return np.full(shape, 2.0, np.float32)
    dtype = draw(st.sampled_from([np.complex64, np.bool_, object, "U3"]))
    return np.full((H, W), 1, dtype=dtype)


@settings(max_examples=FRAME_EXAMPLES, **FAST)
@given(depth=corrupt_depth())
def test_corrupt_depth_is_a_geometry_error_never_a_crash_or_a_map(depth):
    params = CostmapParams()
    with pytest.raises(GeometryError):
        observe([], depth, CAM, params)
    grid = GridSpec.centred(0.0, 0.0, 4.0, 4.0, 0.1)
    with pytest.raises(GeometryError):
        costmap_from_frame([], depth, CAM, params=params, grid=grid)


@st.composite
def corrupt_camera(draw):
    """(K, world_from_camera, width, height) of a camera that cannot project: a singular or
    non-finite K, fx or fy <= 0, a non-finite or ill-shaped pose, a size that is not pixels."""
    K = CAM.K.copy()
    T = CAM.world_from_camera.copy()
    w, h = W, H
    kind = draw(st.sampled_from(["K_value", "K_singular", "K_shape", "T_value", "T_shape",
                                 "size"]))
    if kind == "K_value":
        i, j = draw(st.sampled_from([(0, 0), (1, 1), (0, 2), (1, 2), (2, 2)]))
        K[i, j] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    elif kind == "K_singular":
        K = draw(st.sampled_from([np.zeros((3, 3)), np.diag([80.0, 0.0, 1.0]),
                                  np.diag([-80.0, 80.0, 1.0]),
                                  np.array([[80.0, 0, 80], [80.0, 0, 60], [0, 0, 1.0]])]))
    elif kind == "K_shape":
        K = draw(st.sampled_from([K[:2], np.eye(4), K.ravel()]))
    elif kind == "T_value":
        i, j = draw(st.tuples(st.integers(0, 3), st.integers(0, 3)))
        T[i, j] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    elif kind == "T_shape":
        T = draw(st.sampled_from([T[:3], np.eye(3), T.ravel()]))
    else:
        w, h = draw(st.sampled_from([(0, H), (W, -1), (10**6, H), (float(W), H), (True, H)]))
    return K, T, w, h


@settings(max_examples=FRAME_EXAMPLES, **FAST)
@given(cam=corrupt_camera())
def test_a_camera_that_cannot_project_is_a_geometry_error(cam):
    K, T, w, h = cam
    with pytest.raises(GeometryError):
        Camera(w, h, K, T)


@settings(max_examples=FRAME_EXAMPLES, **FAST)
@given(data=st.data())
def test_partly_invalid_depth_skips_the_invalid_pixels(data):
    """Holes (NaN, inf, <= 0) in an otherwise good image are "no reading": the points are
    finite and come from the valid pixels only."""
    rng = np.random.default_rng(data.draw(st.integers(0, 2**16)))
    depth = np.full((H, W), 3.0, np.float32)
    holes = rng.random((H, W)) < data.draw(st.floats(0.0, 0.99))
    holes[H // 2, W // 2] = False  # one reading at least
    fill = data.draw(st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -2.0]))
    depth[holes] = fill
    obs = observe([], depth, CAM, CostmapParams(), max_rays=500)
    assert np.isfinite(obs.obstacles).all() and np.isfinite(obs.ray_ends_xy).all()
    assert 1 <= len(obs.obstacles) <= int((~holes).sum())
