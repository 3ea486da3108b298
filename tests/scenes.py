"""Synthetic scenes of the costmap tests, and the renderer's output read back.

Cameras: :func:`down_camera` (CAM_Z m above the floor looking straight down, W x H px of focal
F; its camera file: :func:`camera_json`) and :func:`forward_camera` (level, LEVEL_W x LEVEL_H
px). Files in the raw dataset's format (docs/dataset.md): one frame of boxes seen from above
(:func:`write_frame`), a sequence driving past a rack, a lift truck that moves and a walking
person (:func:`write_sequence`). :func:`random_sequence` drives a FusedCostmap through random
updates.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from riskmap.costmap.geometry import Camera
from riskmap.data.exr import write_exr
from riskmap.render.dataset import is_complete

# ---------------------------------------------------------------------------- cameras

W, H, F, CAM_Z = 160, 120, 80.0, 4.0  # the down-looking camera: px, px, focal px, height m
LEVEL_W, LEVEL_H, LEVEL_F = 96, 72, 60.0  # the level camera: px, px, focal px


def down_camera(x=0.0, y=0.0, z=CAM_Z, w=W, h=H, focal=F) -> Camera:
    """A camera z m above (x, y) looking straight down: image x = world x, image y = -y."""
    K = np.array([[focal, 0.0, w / 2], [0.0, focal, h / 2], [0.0, 0.0, 1.0]])
    T = np.array([[1.0, 0.0, 0.0, x], [0.0, -1.0, 0.0, y], [0.0, 0.0, -1.0, z],
                  [0, 0, 0, 1.0]])
    return Camera(w, h, K, T)


def camera_json(camera: Camera) -> dict:
    """The camera file (``cameras/<stem>.json``) of ``camera``."""
    return {"width": camera.width, "height": camera.height, "K": camera.K.tolist(),
            "world_from_camera": camera.world_from_camera.tolist()}


def forward_camera(x=0.0, y=0.0, z=1.0, yaw=0.0) -> Camera:
    """A level camera at height z looking along world +x rotated by yaw (OpenCV axes)."""
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[s, 0.0, c], [-c, 0.0, s], [0.0, -1.0, 0.0]])  # columns: x_cam, y_cam, z_cam
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, (x, y, z)
    K = np.array([[LEVEL_F, 0, LEVEL_W / 2], [0, LEVEL_F, LEVEL_H / 2], [0, 0, 1.0]])
    return Camera(LEVEL_W, LEVEL_H, K, T)


# ---------------------------------------------------------------------------- one frame

# pass index: (category, pixel box u0, u1, v0, v1 inclusive, top height m)
OBJECTS = {
    1: ("rack", 10, 29, 10, 109, 1.0),
    2: ("lift truck", 100, 129, 20, 49, 0.8),
    3: ("human", 80, 85, 80, 85, 1.7),
    4: ("hammer", 55, 60, 50, 55, 0.3),
}


def write_frame(raw: Path, stem: str, objects=OBJECTS, shift_human_px=0) -> None:
    """Frame ``stem`` of the raw folder ``raw`` (depth, index, camera, image, scene.json): the
    boxes of ``objects`` seen by :func:`down_camera` at (0, 0), the person shifted by
    ``shift_human_px`` px; the top image row sees nothing (depth inf)."""
    depth = np.full((H, W), CAM_Z, np.float32)
    index = np.zeros((H, W), np.float32)
    for idx, (cat, u0, u1, v0, v1, top) in objects.items():
        if cat == "human":
            u0, u1 = u0 + shift_human_px, u1 + shift_human_px
        depth[v0:v1 + 1, u0:u1 + 1] = CAM_Z - top
        index[v0:v1 + 1, u0:u1 + 1] = idx
    depth[0, :] = np.inf  # no-hit pixels
    write_exr(raw / "depth" / f"{stem}.exr", {"depth": depth})
    write_exr(raw / "index" / f"{stem}.exr", {"index": index})
    (raw / "cameras").mkdir(parents=True, exist_ok=True)
    (raw / "cameras" / f"{stem}.json").write_text(json.dumps(camera_json(down_camera())))
    (raw / "images").mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(raw / "images" / f"{stem}.png"), np.zeros((H, W, 3), np.uint8))
    scene = {"instances": {str(i): {"object": f"obj{i}", "category": o[0]}
                           for i, o in objects.items()}}
    (raw / "scene.json").write_text(json.dumps(scene))


# ---------------------------------------------------------------------------- a sequence

FPS, FRAMES, ROBOT_V = 10.0, 12, 0.5  # the camera drives +x at 0.5 m/s
RACK = (1.5, -1.0)
TRUCK_BEFORE, TRUCK_AFTER, TRUCK_MOVES = (0.0, -1.5), (-1.0, -1.5), 6
PERSON_START, PERSON_V = np.array([-1.0, 1.0]), np.array([1.0, 0.0])


def render_boxes(cx, objects):
    """Depth (m) and index of boxes (pass index, centre (x, y) m, half side m, top m) seen
    from above at (cx, 0); the floor at CAM_Z; taller boxes hide lower ones."""
    depth = np.full((H, W), CAM_Z, np.float32)
    index = np.zeros((H, W), np.float32)
    u, v = np.arange(W), np.arange(H)
    for idx, (ox, oy), half, top in sorted(objects, key=lambda o: o[3]):
        z = CAM_Z - top
        inside = ((np.abs(-(v - H / 2) * z / F - oy) <= half)[:, None]
                  & (np.abs(cx + (u - W / 2) * z / F - ox) <= half)[None, :])
        depth[inside], index[inside] = z, idx
    return depth, index


def write_sequence(raw: Path) -> Path:
    """The raw layout folder of the synthetic sequence (docs/dataset.md, Sequences): FRAMES
    frames at FPS of :func:`down_camera` driving +x at ROBOT_V m/s past the rack (pass index
    1), the lift truck (2) that moves at frame TRUCK_MOVES and the person (3) walking at
    PERSON_V; each image's blue channel holds 60 x the pass index."""
    for sub in ("depth", "index", "cameras", "images"):
        (raw / sub).mkdir(parents=True, exist_ok=True)
    stems = [f"{k:06d}" for k in range(FRAMES)]
    frames, person = [], {}
    for k, stem in enumerate(stems):
        t = k / FPS
        x = ROBOT_V * t
        walker = PERSON_START + PERSON_V * t
        truck = TRUCK_BEFORE if k < TRUCK_MOVES else TRUCK_AFTER
        depth, index = render_boxes(x, [(1, RACK, 0.2, 1.0), (2, truck, 0.3, 0.8),
                                        (3, tuple(walker), 0.15, 1.7)])
        write_exr(raw / "depth" / f"{stem}.exr", {"depth": depth})
        write_exr(raw / "index" / f"{stem}.exr", {"index": index})
        # The image carries the index for a stand-in predictor: blue = 60 x pass index.
        image = np.zeros((H, W, 3), np.uint8)
        image[..., 0] = (index * 60).astype(np.uint8)
        cv2.imwrite(str(raw / "images" / f"{stem}.png"), image)
        cam = camera_json(down_camera(x))
        (raw / "cameras" / f"{stem}.json").write_text(json.dumps(cam))
        frames.append({"stem": stem, "frame": k, "t": t, "robot": {"x": x, "y": 0.0, "yaw": 0.0},
                       "camera_file": f"cameras/{stem}.json",
                       "world_from_camera": cam["world_from_camera"]})
        person[stem] = {"t": t, "position": [*walker.tolist(), 0.0], "yaw": 0.0,
                        "velocity": [*PERSON_V.tolist(), 0.0]}
    (raw / "sequence.json").write_text(json.dumps({"fps": FPS, "num_frames": FRAMES,
                                                   "frames": frames}))
    scene = {"instances": {"1": {"object": "rack1", "category": "rack"},
                           "2": {"object": "truck1", "category": "lift truck"},
                           "3": {"object": "person1", "category": "human"}},
             "people": {"3": {"object": "person1", "speed_mps": 1.0, "heading_rad": 0.0,
                              "frames": person}}}
    (raw / "scene.json").write_text(json.dumps(scene))
    return raw


# ---------------------------------------------------------------------------- random drives

# Short persistences and ranges: random drives decay, clear and move windows within 40 frames.
FAST_DECAY = ["dynamic.persistence_s=0.4", "human.persistence_s=0.3", "obstacle_max_range=2.0",
              "raytrace_max_range=2.5"]


def random_sequence(f, rng, frames, step=0.15):
    """Drive ``f`` through random frames: moves, marks of every class, rays, people seen now
    and then, occasional jumps; yields each update."""
    robot = np.zeros(2)
    people = rng.uniform(-3, 3, (4, 2))
    vel = rng.uniform(-1.2, 1.2, (4, 2))
    t = 0.0
    for i in range(frames):
        dt = float(rng.choice([0.05, 0.1, 0.3, 1.0]))
        t += dt
        robot += rng.uniform(-step, step, 2) * (12 if i % 17 == 16 else 1)
        people += vel * dt
        pts = {n: robot + rng.normal(0, 1.2, (int(rng.integers(0, 40)), 2))
               for n in ("static", "dynamic", "human", None)}
        ang = rng.uniform(0, 2 * np.pi, 150)
        dist = rng.uniform(0.2, 4.0, 150)
        ends = np.concatenate([robot + np.column_stack([np.cos(ang), np.sin(ang)])
                               * dist[:, None], *pts.values()])
        seen = people[rng.random(len(people)) < 0.5]
        yield f.update(pts, robot, ends, t, robot_pose=robot, humans=seen)


# ---------------------------------------------------------------------------- renders

RENDER = "tools/render_dataset.py"


def image_files(out: Path) -> dict[str, Path]:
    """stem -> layout folder of every complete image under ``out``."""
    found = {}
    for raw in sorted(out.glob("layout_*")):
        for png in (raw / "images").glob("*.png"):
            if is_complete(raw, png.stem):
                found[png.stem] = raw
    return found
