"""Reader of a rendered sequence (``tools/render_dataset.py --sequence``): frame times, robot
and camera poses, intrinsics and the walking people's ground truth per frame.

Frames: world = Blender's (metres, z up, floor z = 0); ``world_from_camera`` is
camera-to-world (4x4: a point in camera coordinates, OpenCV axes x right, y down, z forward,
maps to world coordinates); yaw in radians about +z (0 = +x, counter-clockwise); times in
seconds, t_k = k / fps; frame numbers k and person pass indices as in the files (0-based
frames). Format: docs/dataset.md, section Sequences.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np


class SequenceError(ValueError):
    """A raw folder that is not a complete, consistent sequence render."""


@dataclass(frozen=True)
class PersonTrack:
    """One walking person's ground truth per frame: ``positions`` (N, 3) m (the feet, z = 0),
    ``velocities`` (N, 3) m/s (world frame, vz = 0), ``yaw`` (N,) rad (heading)."""

    index: int
    object: str
    positions: np.ndarray
    velocities: np.ndarray
    yaw: np.ndarray


@dataclass(frozen=True)
class Sequence:
    """A rendered sequence of N frames in the layout folder ``raw``.

    ``times`` (N,) s, strictly increasing; ``world_from_camera`` (N, 4, 4) camera-to-world,
    OpenCV camera axes, metres; ``robot`` (N, 3) = x m, y m, yaw rad of the robot; ``K`` 3x3
    (pixels) and ``width`` x ``height`` (pixels), the same for every frame; ``people`` by pass
    index.
    """

    raw: Path
    fps: float
    stems: list[str]
    times: np.ndarray
    world_from_camera: np.ndarray
    robot: np.ndarray
    K: np.ndarray
    width: int
    height: int
    people: dict[int, PersonTrack]

    def __len__(self) -> int:
        return len(self.stems)

    def paths(self, k: int) -> dict[str, Path]:
        """Files of frame ``k`` (0-based): ``images`` (PNG), ``index``, ``depth`` (EXR) and
        ``cameras`` (JSON)."""
        stem = self.stems[k]
        return {"images": self.raw / "images" / f"{stem}.png",
                "index": self.raw / "index" / f"{stem}.exr",
                "depth": self.raw / "depth" / f"{stem}.exr",
                "cameras": self.raw / "cameras" / f"{stem}.json"}


def _load(path: Path, what: str) -> dict:
    if not path.is_file():
        raise SequenceError(f"{path} not found: {what}")
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise SequenceError(f"{path}: not readable JSON ({e}); render the sequence again") from None
    if not isinstance(data, dict):
        raise SequenceError(f"{path}: expected a JSON object")
    return data


def _array(path: Path, key: str, value, shape: tuple[int, ...]) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != shape or not np.all(np.isfinite(a)):
        raise SequenceError(f"{path}: '{key}' must be {'x'.join(map(str, shape))} finite numbers")
    return a


def find_sequence(raw_dir: str | os.PathLike) -> Path:
    """The layout folder holding ``sequence.json``: ``raw_dir`` itself or its ``layout_0000``."""
    raw = Path(raw_dir)
    for d in (raw, raw / "layout_0000"):
        if (d / "sequence.json").is_file():
            return d
    raise SequenceError(f"{raw}: no sequence.json here or in {raw / 'layout_0000'}; pass the "
                        "--out folder of a tools/render_dataset.py --sequence render")


def read_sequence(raw_dir: str | os.PathLike, tol: float = 1e-6) -> Sequence:
    """Read the sequence in ``raw_dir`` (the render's ``--out`` folder or its ``layout_0000``).

    Checks, each failure a :class:`SequenceError` naming the file and key: frames in strictly
    increasing time; every frame's camera file present (its pose) and agreeing with
    ``sequence.json`` within ``tol`` (m, and unitless for rotations); one K and image size for
    all frames; every person with a record for every frame.
    """
    raw = find_sequence(raw_dir)
    seq_path = raw / "sequence.json"
    seq = _load(seq_path, "the sequence file")
    try:
        fps = float(seq["fps"])
        frames = list(seq["frames"])
        stems = [str(f["stem"]) for f in frames]
        times = np.array([float(f["t"]) for f in frames])
        robot = np.array([[float(f["robot"][c]) for c in ("x", "y", "yaw")] for f in frames])
    except (KeyError, TypeError, ValueError) as e:
        raise SequenceError(f"{seq_path}: needs 'fps' and 'frames' with 'stem', 't' and 'robot' "
                            f"{{x, y, yaw}} per frame ({type(e).__name__}: {e}); render the "
                            "sequence again") from None
    if not frames:
        raise SequenceError(f"{seq_path}: 'frames' is empty")
    if len(set(stems)) != len(stems):
        raise SequenceError(f"{seq_path}: 'frames' lists a stem twice")
    if np.any(np.diff(times) <= 0):
        k = int(np.argmax(np.diff(times) <= 0)) + 1
        raise SequenceError(f"{seq_path}: frames out of time order: frame {stems[k]} at t = "
                            f"{times[k]} s follows t = {times[k - 1]} s; list the frames by "
                            "increasing 't'")
    poses, K, size = [], None, None
    for f, stem in zip(frames, stems):
        cam_path = raw / "cameras" / f"{stem}.json"
        cam = _load(cam_path, f"the pose of frame {stem} of {seq_path}; finish the render "
                              "(rerun the same tools/render_dataset.py command)")
        T = _array(cam_path, "world_from_camera", cam.get("world_from_camera"), (4, 4))
        if "world_from_camera" in f:
            listed = _array(seq_path, f"frames[{stem}].world_from_camera",
                            f["world_from_camera"], (4, 4))
            if not np.allclose(T, listed, atol=tol, rtol=0):
                raise SequenceError(f"{cam_path}: world_from_camera differs from "
                                    f"{seq_path}'s frame {stem}; the camera file belongs to "
                                    "another render")
        k_cam = _array(cam_path, "K", cam.get("K"), (3, 3))
        try:
            wh = (int(cam["width"]), int(cam["height"]))
        except (KeyError, TypeError, ValueError):
            raise SequenceError(f"{cam_path}: needs 'width' and 'height' (pixels)") from None
        if K is None:
            K, size, first = k_cam, wh, cam_path
        elif wh != size or not np.allclose(k_cam, K, atol=tol, rtol=0):
            raise SequenceError(f"{cam_path}: camera (K {k_cam.tolist()}, {wh[0]}x{wh[1]} px) "
                                f"differs from {first} (K {K.tolist()}, {size[0]}x{size[1]} "
                                "px); a sequence has one camera")
        poses.append(T)
    return Sequence(raw, fps, stems, times, np.stack(poses), robot, K, size[0], size[1],
                    _people(raw / "scene.json", stems))


def _people(path: Path, stems: list[str]) -> dict[int, PersonTrack]:
    scene = _load(path, "the scene of the sequence; render the sequence again")
    if "people" not in scene:
        raise SequenceError(f"{path}: no 'people' key; this layout is not a --sequence render")
    out = {}
    for key, p in scene["people"].items():
        try:
            recs = [p["frames"][stem] for stem in stems]
            out[int(key)] = PersonTrack(
                int(key), str(p["object"]),
                np.array([r["position"] for r in recs], dtype=np.float64).reshape(-1, 3),
                np.array([r["velocity"] for r in recs], dtype=np.float64).reshape(-1, 3),
                np.array([float(r["yaw"]) for r in recs]))
        except (KeyError, TypeError, ValueError) as e:
            raise SequenceError(f"{path}: people['{key}'] needs 'object' and, for every frame "
                                f"of sequence.json, 'frames'[stem] with 'position', 'velocity' "
                                f"and 'yaw' ({type(e).__name__}: {e})") from None
    return out
