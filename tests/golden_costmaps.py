"""Golden costmaps: a rendered drive's inputs and the SHA-256 of every costmap the code made of
them before the layer refactor, so that a change of structure can prove the costs unchanged
cell for cell.

``tests/data/golden_drive.npz`` holds 13 frames of the demo's rendered drive (Blender, 256x192
pixels; depth rounded to float16, instance ids, their safety classes, camera and robot poses,
times). ``tests/data/golden_costmaps.json`` holds the digests. Made once with

    python tests/golden_costmaps.py runs/demo/sequence_raw/layout_0000

(at the commit before the refactor); ``tests/test_costmap_golden.py`` recomputes and compares.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from riskmap.costmap.fusion import FusedCostmap
from riskmap.costmap.geometry import Camera, GridSpec
from riskmap.costmap.labels import mask_box
from riskmap.costmap.params import CostmapParams, apply_overrides
from riskmap.costmap.pipeline.drive import RgbdFrame, fuse_sequence
from riskmap.costmap.pipeline.frame import costmap_from_frame
from riskmap.costmap.pipeline.sequence import path_grid
from riskmap.costmap.types import Detection, RobotPose

DATA = Path(__file__).parent / "data"
INPUTS = DATA / "golden_drive.npz"
DIGESTS = DATA / "golden_costmaps.json"
FRAMES = range(5, 30, 2)  # the demo drive's frames with detections, every other one

# Variants that between them use every layer: world-fixed and rolling, each label method,
# finite persistences (decay), people within marking range (tracker, proxemic costs).
# PINNED: the behaviour the digests were made with, where a default changed since (issue 29
# added the human keep-out radius and the track labels, both on by default).
PINNED = ["human.keepout_radius=0", "social.track_label_radius=0"]
VARIANTS = {
    "truth": ([*PINNED, "obstacle_max_range=8", "raytrace_max_range=10"], True, False),
    "box_depth_rolling": ([*PINNED, "obstacle_max_range=8", "raytrace_max_range=10"], False,
                          True),
    "dilated_decay": ([*PINNED, "labels.method=dilated", "obstacle_max_range=15",
                       "raytrace_max_range=16", "dynamic.persistence_s=0.5",
                       "human.persistence_s=0.5", "classic.persistence_s=3"], False, False),
}
ROLLING_M = 8.0


def digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a)
    return hashlib.sha256(str(a.shape).encode() + a.tobytes()).hexdigest()[:20]


def save_inputs(layout: Path) -> None:
    from riskmap.costmap.pipeline.sequence import ground_truth_detector, sequence_frames
    from riskmap.data.sequence import read_sequence

    seq = read_sequence(layout)
    arrays: dict[str, np.ndarray] = {}
    frames = list(sequence_frames(seq, ground_truth_detector(seq), FRAMES))
    arrays["K"] = frames[0].camera.K
    arrays["size"] = np.array([frames[0].camera.width, frames[0].camera.height])
    arrays["t_s"] = np.array([f.t_s for f in frames])
    arrays["robot"] = np.array([f.robot.as_tuple() for f in frames])
    arrays["world_from_camera"] = np.stack([f.camera.world_from_camera for f in frames])
    arrays["depth"] = np.stack([f.depth for f in frames]).astype(np.float16)
    ids = np.zeros((len(frames), *frames[0].depth.shape), np.uint8)
    safety = []
    for k, f in enumerate(frames):
        names = []
        for i, d in enumerate(f.detections, start=1):
            ids[k][d.mask] = i
            names.append(d.safety or "")
        safety.append(",".join(names))
    arrays["ids"] = ids
    arrays["safety"] = np.array(safety)
    np.savez_compressed(INPUTS, **arrays)


def load_frames() -> list[RgbdFrame]:
    z = np.load(INPUTS)
    w, h = (int(v) for v in z["size"])
    out = []
    for k in range(len(z["t_s"])):
        ids = z["ids"][k]
        dets = []
        for i, s in enumerate(str(z["safety"][k]).split(",") if str(z["safety"][k]) else [],
                              start=1):
            mask = ids == i
            if mask.any():
                dets.append(Detection(mask, s or None, 1.0, s, mask_box(mask)))
        cam = Camera(w, h, z["K"], z["world_from_camera"][k])
        out.append(RgbdFrame(float(z["t_s"][k]), dets, z["depth"][k].astype(np.float32),
                               cam, RobotPose(*(float(v) for v in z["robot"][k])), f"{k:02d}"))
    return out


def compute() -> dict[str, str]:
    """Digest of every costmap of every variant and frame: fused semantic and classic (and the
    full recompute at the end), single-frame semantic and classic."""
    frames = load_frames()
    out: dict[str, str] = {}
    for name, (overrides, truth, rolling) in VARIANTS.items():
        params = apply_overrides(CostmapParams(), overrides)
        if truth:
            params = params.for_ground_truth()
        xy = np.array([[f.robot.x, f.robot.y] for f in frames])
        grid = (GridSpec.centred(frames[0].robot.x, frames[0].robot.y, ROLLING_M, ROLLING_M,
                                 0.05) if rolling else path_grid(xy, params, 0.05))
        fusion = FusedCostmap(params, grid, rolling=rolling)
        for fr in fuse_sequence(frames, params, grid, fusion=fusion):
            out[f"{name}/fused/{fr.name}/semantic"] = digest(fr.semantic)
            out[f"{name}/fused/{fr.name}/classic"] = digest(fr.classic)
        semantic, classic = fusion.full_recompute()
        out[f"{name}/full_recompute/semantic"] = digest(semantic)
        out[f"{name}/full_recompute/classic"] = digest(classic)
        for fr in frames[::3]:
            # the 10 m map centred on the robot the digests were made with
            fc = costmap_from_frame(fr.detections, fr.depth, fr.camera, params=params,
                                    robot=fr.robot, size=(10.0, 10.0))
            out[f"{name}/frame/{fr.name}/semantic"] = digest(fc.semantic)
            out[f"{name}/frame/{fr.name}/classic"] = digest(fc.classic)
    return out


if __name__ == "__main__":
    save_inputs(Path(sys.argv[1]))
    DIGESTS.write_text(json.dumps(compute(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {INPUTS} ({INPUTS.stat().st_size // 1024} KiB) and {DIGESTS}")
