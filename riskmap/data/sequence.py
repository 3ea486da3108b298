"""Reader of a rendered sequence (``tools/render_dataset.py --sequence``): frame times, robot
and camera poses, intrinsics and the walking people's ground truth per frame.

Frames: world = Blender's (metres, z up, floor z = 0); ``world_from_camera`` is
camera-to-world (4x4: a point in camera coordinates, OpenCV axes x right, y down, z forward,
maps to world coordinates); yaw in radians about +z (0 = +x, counter-clockwise); times in
seconds, t_k = k / fps; frame numbers k and person pass indices as in the files (0-based
frames); path arc length in metres from the path's start. Format: docs/dataset.md, section
Sequences.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from riskmap.data.schemas import CameraFile, SceneFile, SequenceFile, validate

# How to mend a file the schema refuses.
_FIX = "render the sequence again, or mend the file (its format: docs/schemas.md)"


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

    Optional (None or empty for renders made before they were recorded): ``scenario``, the
    drive's scenario name (``--scenario``); ``distances`` (N,) m, the robot's arc length along
    its path per frame; ``path_xy`` (M, 2) m and ``path_s`` (M,) m, the robot's path sampled
    densely (beyond the last frame too) with the arc length of each sample.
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
    scenario: str | None = None
    distances: np.ndarray | None = None
    path_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    path_s: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def point_ahead(self, k: int, distance_m: float) -> np.ndarray:
        """World (x, y) m of the path point ``distance_m`` m ahead of frame ``k``'s robot,
        measured along the path (linear between the samples). Raises SequenceError where
        the render has no path samples and ValueError beyond the path's end."""
        if len(self.path_s) < 2 or self.distances is None:
            raise SequenceError(f"{self.raw / 'sequence.json'}: no path samples "
                                "('path.samples_xy'); render the sequence again")
        s = float(self.distances[k]) + float(distance_m)
        if not self.path_s[0] - 1e-9 <= s <= self.path_s[-1] + 1e-9:
            raise ValueError(f"{distance_m} m ahead of frame {k} is {s:.2f} m along the path, "
                             f"outside its {self.path_s[-1]:.2f} m")
        return np.array([np.interp(s, self.path_s, self.path_xy[:, 0]),
                         np.interp(s, self.path_s, self.path_xy[:, 1])])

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


def find_sequences(raw_dir: str | os.PathLike) -> list[Path]:
    """Every drive of a render: the ``layout_*`` folders of ``raw_dir`` holding
    ``sequence.json``, sorted by name (``raw_dir`` itself when it is one)."""
    raw = Path(raw_dir)
    if (raw / "sequence.json").is_file():
        return [raw]
    found = sorted(d for d in raw.glob("layout_*") if (d / "sequence.json").is_file())
    if not found:
        raise SequenceError(f"{raw}: no layout_*/sequence.json here; pass the --out folder "
                            "of a tools/render_dataset.py --sequence render")
    return found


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
    validate(SequenceFile, seq, seq_path, SequenceError, _FIX)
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
        validate(CameraFile, cam, cam_path, SequenceError, _FIX)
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
    path_xy, path_s = _path_samples(seq_path, seq.get("path"))
    scenario = seq.get("scenario")
    return Sequence(raw, fps, stems, times, np.stack(poses), robot, K, size[0], size[1],
                    _people(raw / "scene.json", stems),
                    scenario=str(scenario) if scenario is not None else None,
                    distances=_distances(frames, seq.get("robot_speed_mps"), times),
                    path_xy=path_xy, path_s=path_s)


def _distances(frames: list, speed, times: np.ndarray) -> np.ndarray | None:
    """Per-frame arc length (m): the frames' ``distance_m``, else speed * t, else None."""
    try:
        return np.array([float(f["distance_m"]) for f in frames])
    except (KeyError, TypeError, ValueError):
        return None if speed is None else float(speed) * times


def _path_samples(path: Path, rec) -> tuple[np.ndarray, np.ndarray]:
    """``path.samples_xy`` (M, 2) m and their arc lengths k * ``path.spacing_m`` (the last
    sample at ``path.length_m``); empty arrays for renders without samples."""
    if not isinstance(rec, dict) or "samples_xy" not in rec:
        return np.zeros((0, 2)), np.zeros(0)
    xy = np.asarray(rec["samples_xy"], dtype=np.float64)
    try:
        spacing = float(rec["spacing_m"])
    except (KeyError, TypeError, ValueError):
        spacing = float("nan")
    if xy.ndim != 2 or xy.shape[1:] != (2,) or len(xy) < 2 or not np.all(np.isfinite(xy)) \
            or not spacing > 0:
        raise SequenceError(f"{path}: 'path' needs 'samples_xy' (M >= 2 points [x, y], m) and "
                            "a positive 'spacing_m'")
    s = np.arange(len(xy)) * spacing
    if "length_m" in rec:  # the end point closes the path, less than one spacing on
        s[-1] = min(max(float(rec["length_m"]), s[-2]), s[-1])
    return xy, s


def in_view(world_from_camera: np.ndarray, K: np.ndarray, width: int, positions: np.ndarray,
            max_distance_m: float = 6.0, height_m: float = 1.0) -> np.ndarray:
    """(N,) bool per frame: some point of ``positions`` (P, N, 3) m (people's feet, world
    frame) lies in the horizontal field of view of camera ``world_from_camera`` (N, 4, 4)
    with pinhole ``K`` (pixels) over ``width`` pixels, at most ``max_distance_m`` from the
    camera on the floor. The point is taken ``height_m`` above the feet (the body, not
    the shoes); only its image column counts (u in [0, width], in front of the camera)."""
    T = np.asarray(world_from_camera, float)
    pos = np.asarray(positions, float).reshape(-1, len(T), 3)
    if not len(pos):
        return np.zeros(len(T), bool)
    body = pos + np.array([0.0, 0.0, height_m])
    d = body - T[None, :, :3, 3]
    cam = np.einsum("nji,pnj->pni", T[:, :3, :3], d)  # R^T (p - c): camera axes
    z = cam[..., 2]
    u = K[0, 0] * cam[..., 0] / np.where(z > 1e-9, z, 1.0) + K[0, 2]
    floor = np.hypot(d[..., 0], d[..., 1])
    seen = (z > 1e-9) & (u >= 0) & (u <= width) & (floor <= max_distance_m)
    return seen.any(axis=0)


def people_in_view(seq: Sequence, max_distance_m: float = 6.0) -> np.ndarray:
    """(N,) bool: whether a person of ``seq`` is in the camera's horizontal field of view
    within ``max_distance_m`` m (floor distance) at each frame (:func:`in_view`)."""
    positions = np.array([p.positions for p in seq.people.values()]).reshape(-1, len(seq), 3)
    return in_view(seq.world_from_camera, seq.K, seq.width, positions, max_distance_m)


def _people(path: Path, stems: list[str]) -> dict[int, PersonTrack]:
    scene = _load(path, "the scene of the sequence; render the sequence again")
    validate(SceneFile, scene, path, SequenceError, _FIX)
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
